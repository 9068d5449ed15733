"""Accuracy estimate: what a viewpoint's laser line measures, on the exact surfaces.

Prieto et al. (1999), section 4.3: for each measured point the range ``d`` and
the incidence angles ``alpha`` and ``beta`` follow from the ray-surface
geometry, and the modelled variance is ``Var(d) + Var(alpha) + Var(beta)``
(equations 3 to 8 of ``formulations/viewpoint_nlp.md``).

:func:`measure_line` casts the laser line's rays against the part's
tessellation with Embree (:mod:`scanplan.visibility.rays`), then refines every hit by Newton's
method on the exact NURBS surface of the face that was hit, seeded from the
triangle's parameter coordinates. :func:`best_accuracy` gives, for sample
points of a face and a set of viewpoints, the best modelled variance and the
viewpoint that achieves it.

The tessellation is any object with the interface of ``scanplan.mesh.PartMesh``:
``mesh`` (a ``trimesh.Trimesh``), ``face_ids`` (t,) and ``triangle_uv`` (t, 3, 2).
Faces are objects with ``id``, ``surface`` (NurbsSurface) and ``domain``
(TrimmedDomain), such as ``scanplan.cad.part.Face``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

from scanplan.errors import GeometryError, SensorError
from scanplan.frames import viewpoint_frames
from scanplan.geometry.nurbs import NurbsSurface, surface_normals
from scanplan.geometry.tangents import surface_tangents
from scanplan.sensor import PLANE_TOL_MM, Sensor, measure
from scanplan.visibility.rays import barycentric_uv, first_hits, intersector

__all__ = [
    "LineMeasurement",
    "BestAccuracy",
    "laser_rays",
    "refine_ray_hits",
    "ray_newton",
    "measure_line",
    "best_accuracy",
]


@dataclass(frozen=True, eq=False)
class LineMeasurement:
    """The points one laser line measures, one row per ray that hits the part.

    Attributes
    ----------
    points_mm : (k, 3) float, mm
        Hit points on the exact surface (on the mesh where ``exact`` is False).
    normals : (k, 3) float
        Unit surface normals there, turned to face the sensor.
    uv : (k, 2) float
        Parameters on the face's surface.
    face_ids : (k,) int
    ray_index : (k,) int
        Which of the line's rays (0 .. n_rays - 1).
    sweep_deg, d_mm, alpha_deg, beta_deg : (k,) float
        Fan angle of the ray and the measurement geometry (equations 3 to 6).
    variance_mm2, sigma_mm : (k,) float
        Modelled variance along the beam (equation 8) and its square root.
    in_range : (k,) bool
        Inside the depth of field, facing the sensor and within the incidence limits.
    exact : (k,) bool
        Whether the Newton refinement converged inside the face's trimmed domain.
    """

    points_mm: np.ndarray
    normals: np.ndarray
    uv: np.ndarray
    face_ids: np.ndarray
    ray_index: np.ndarray
    sweep_deg: np.ndarray
    d_mm: np.ndarray
    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    variance_mm2: np.ndarray
    sigma_mm: np.ndarray
    in_range: np.ndarray
    exact: np.ndarray

    def on_face(self, face_id: int) -> LineMeasurement:
        """The rows of one face (the points of the surface of interest)."""
        keep = self.face_ids == face_id
        return LineMeasurement(**{k: v[keep] for k, v in self.__dict__.items()})


@dataclass(frozen=True, eq=False)
class BestAccuracy:
    """Per sample point, the best modelled accuracy over a set of viewpoints.

    Attributes
    ----------
    variance_mm2 : (m,) float, mm^2
        Least variance over the viewpoints that measure the point; ``inf`` where none does.
    sigma_mm : (m,) float, mm
    viewpoint : (m,) int
        Index of the viewpoint achieving it; -1 where none measures the point.
    d_mm, alpha_deg, beta_deg : (m,) float
        The geometry of that measurement; NaN where none.
    n_views : (m,) int
        How many viewpoints measure the point.
    """

    variance_mm2: np.ndarray
    sigma_mm: np.ndarray
    viewpoint: np.ndarray
    d_mm: np.ndarray
    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    n_views: np.ndarray

    @property
    def covered(self) -> np.ndarray:
        """(m,) bool: measured by at least one viewpoint."""
        return self.viewpoint >= 0


def _one_pose(pose: Any) -> np.ndarray:
    pose = np.asarray(pose, dtype=float)
    if pose.shape not in ((6,), (7,)) or not np.all(np.isfinite(pose)):
        raise SensorError(f"expected a finite (6,) or (7,) pose, got {pose.shape}")
    return pose


def laser_rays(sensor: Sensor, pose: np.ndarray, n_rays: int | None = None):
    """The rays of one laser line, evenly spaced in angle across the fan (equation 4).

    Parameters
    ----------
    sensor : Sensor
    pose : (6|7,) float
        The viewpoint; ``gamma`` (pose[6]) or ``sensor.fov_deg`` is the fan opening.
    n_rays : int, optional
        ``sensor.points_per_line`` by default.

    Returns
    -------
    origin : (3,) float, mm
    directions : (n, 3) float, unit
        ``cos(omega) b + sin(omega) s``.
    sweep_deg : (n,) float
    """
    pose = _one_pose(pose)
    n = sensor.points_per_line if n_rays is None else int(n_rays)
    if n < 1:
        raise SensorError(f"laser_rays: n_rays: expected >= 1, got {n_rays}")
    gamma = pose[6] if pose.shape == (7,) else sensor.fov_deg
    omega = np.linspace(-gamma / 2, gamma / 2, n) if n > 1 else np.zeros(1)
    frame = viewpoint_frames(pose[None, :6])[0]
    w = np.radians(omega)[:, None]
    return pose[:3].copy(), np.cos(w) * frame[:, 2] + np.sin(w) * frame[:, 1], omega


def refine_ray_hits(
    surface: NurbsSurface,
    origins: np.ndarray,
    directions: np.ndarray,
    t0: np.ndarray,
    uv0: np.ndarray,
    *,
    tol_mm: float = 1e-9,
    max_iter: int = 30,
):
    """Ray-surface intersection by Newton's method on ``S(u, v) - (o + t d) = 0``.

    The Jacobian is ``[S_u, S_v, -d]`` (first derivatives, The NURBS Book A4.4);
    steps that leave the parameter rectangle are shortened to stay in it.
    See :func:`ray_newton` for the iteration.

    Parameters
    ----------
    surface : NurbsSurface
    origins, directions : (m, 3) float
        Ray origins (mm) and unit directions.
    t0 : (m,) float, mm
        Start ranges along the rays.
    uv0 : (m, 2) float
        Start parameters.
    tol_mm : float, mm
        Convergence: ``|S(u, v) - (o + t d)| < tol_mm``.

    Returns
    -------
    uv : (m, 2) float
    t : (m,) float, mm
    converged : (m,) bool
    """
    o = np.ascontiguousarray(np.asarray(origins, dtype=float).reshape(-1, 3).T)
    d = np.ascontiguousarray(np.asarray(directions, dtype=float).reshape(-1, 3).T)
    uv0 = np.asarray(uv0, dtype=float).reshape(-1, 2)
    u, v, t, done, _ = ray_newton(surface, o, d, t0, uv0[:, 0], uv0[:, 1], tol_mm=tol_mm, max_iter=max_iter)
    return np.column_stack([u, v]), t, done


def ray_newton(
    surface: NurbsSurface,
    origins: np.ndarray,
    directions: np.ndarray,
    t0: np.ndarray,
    u0: np.ndarray,
    v0: np.ndarray,
    *,
    tol_mm: float = 1e-9,
    max_iter: int = 30,
):
    """Newton's method for ray-surface hits, components first, with the tangents at the solution.

    Each iteration evaluates ``S, S_u, S_v`` (:func:`scanplan.geometry.tangents.surface_tangents`)
    at the rays still active; a ray stops as soon as ``|S(u, v) - (o + t d)| < tol_mm``
    there, and the derivatives of that evaluation are returned with it, so that
    its normal needs no further evaluation.  The Newton system
    ``[S_u, S_v, -d] (du, dv, dt) = -(S - o - t d)`` is solved by Cramer's rule
    (``det = -(S_u x S_v) . d``); a step is shortened to the largest fraction
    ``<= 1`` that keeps ``(u, v)`` in the parameter rectangle.  A ray whose
    system is singular stops, not converged.

    On an affine surface (``S = o_s + a u + b v``, :attr:`NurbsSurface.affine_map`,
    a plane patch with an affine parametrization) whose distance to its map,
    :attr:`~NurbsSurface.affine_tolerance_mm`, is under ``tol_mm``, that system
    is linear and is solved once, with no evaluation of the surface
    (:func:`_affine_ray_hits`): the same solution Newton's method reaches in one
    step from any start.

    Parameters
    ----------
    surface : NurbsSurface
    origins, directions : (3, m) float
        Ray origins (mm) and unit directions, components first.
    t0 : (m,) float, mm
        Start ranges.
    u0, v0 : (m,) float
        Start parameters (clipped to the parameter rectangle).
    tol_mm : float, mm
    max_iter : int
        Largest number of Newton steps.

    Returns
    -------
    u, v : (m,) float
    t : (m,) float, mm
    converged : (m,) bool
    tangents : (2, 3, m) float
        ``S_u`` and ``S_v`` at ``(u, v)`` where converged (NaN elsewhere).
    """
    affine = surface.affine_map
    if affine is not None and surface.affine_tolerance_mm < tol_mm:
        return _affine_ray_hits(surface.domain, affine, origins, directions, t0, u0, v0)
    ulo, uhi, vlo, vhi = surface.domain
    m = np.shape(t0)[0]
    u = np.clip(np.array(u0, dtype=float), ulo, uhi)
    v = np.clip(np.array(v0, dtype=float), vlo, vhi)
    t = np.array(t0, dtype=float)
    done = np.zeros(m, dtype=bool)
    tangents = np.full((2, 3, m), np.nan)
    idx = np.flatnonzero(np.isfinite(t) & np.isfinite(u) & np.isfinite(v))
    full = idx.size == m
    ua, va, ta = (u, v, t) if full else (u[idx], v[idx], t[idx])
    oa, da = (origins, directions) if full else (origins[:, idx], directions[:, idx])
    tol2 = float(tol_mm) ** 2
    for it in range(max_iter + 1):
        if idx.size == 0:
            break
        ders = surface_tangents(surface, ua, va)
        r = ders[0]  # the residual S - (o + t d), in place of the points: (3, k)
        r -= oa
        r -= ta * da
        small = np.einsum("ik,ik->k", r, r) < tol2
        n_small = int(np.count_nonzero(small))
        if n_small:
            hit = idx[small]
            u[hit], v[hit], t[hit] = ua[small], va[small], ta[small]
            done[hit] = True
            tangents[:, :, hit] = ders[1:, :, small]
            if n_small == idx.size:
                idx = idx[:0]
                break
            keep = ~small
            idx, ua, va, ta = idx[keep], ua[keep], va[keep], ta[keep]
            oa, da, ders, r = oa[:, keep], da[:, keep], ders[:, :, keep], r[:, keep]
        if it == max_iter:
            break
        su, sv = ders[1], ders[2]
        # Cramer's rule on [S_u, S_v, -d] x = -r: det = -(S_u x S_v) . d, and
        # du det = [r, S_v, d], dv det = [S_u, r, d], dt det = -(S_u x S_v) . r
        n0 = su[1] * sv[2] - su[2] * sv[1]
        n1 = su[2] * sv[0] - su[0] * sv[2]
        n2 = su[0] * sv[1] - su[1] * sv[0]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            inv = -1.0 / (n0 * da[0] + n1 * da[1] + n2 * da[2])  # 1 / det
            du = _triple(r, sv, da) * inv
            dv = _triple(su, r, da) * inv
            dt = -(n0 * r[0] + n1 * r[1] + n2 * r[2]) * inv
            ok = np.isfinite(du + dv + dt)
        if not ok.all():  # singular system: stop that ray where it is
            bad = idx[~ok]
            u[bad], v[bad], t[bad] = ua[~ok], va[~ok], ta[~ok]
            idx, ua, va, ta, oa, da = idx[ok], ua[ok], va[ok], ta[ok], oa[:, ok], da[:, ok]
            du, dv, dt = du[ok], dv[ok], dt[ok]
        un, vn = ua + du, va + dv
        out = np.flatnonzero((un < ulo) | (un > uhi) | (vn < vlo) | (vn > vhi))
        if out.size:  # shorten those steps: largest s <= 1 with uv + s step inside
            with np.errstate(divide="ignore", invalid="ignore"):
                su_, sv_ = du[out], dv[out]
                room_u = np.where(su_ > 0, (uhi - ua[out]) / su_, np.where(su_ < 0, (ulo - ua[out]) / su_, np.inf))
                room_v = np.where(sv_ > 0, (vhi - va[out]) / sv_, np.where(sv_ < 0, (vlo - va[out]) / sv_, np.inf))
            scale = np.clip(np.minimum(room_u, room_v), 0.0, 1.0)
            un[out] = ua[out] + scale * su_
            vn[out] = va[out] + scale * sv_
            dt[out] *= scale
        ua = np.clip(un, ulo, uhi, out=un)
        va = np.clip(vn, vlo, vhi, out=vn)
        ta = ta + dt
    if idx.size:
        u[idx], v[idx], t[idx] = ua, va, ta
    return u, v, t, done, tangents


def _affine_ray_hits(domain, affine: np.ndarray, origins: np.ndarray, directions: np.ndarray,
                     t0: np.ndarray, u0: np.ndarray, v0: np.ndarray):
    """:func:`ray_newton` on the affine surface ``S = o_s + a u + b v``: the linear system solved once.

    With ``x = o - o_s`` and ``n = a x b``, Cramer's rule on
    ``[a, b, -d] (u, v, t) = x`` gives ``det = -n . d``,
    ``u = -x . (b x d) / det``, ``v = -a . (x x d) / det`` and
    ``t = n . x / det``.  A ray converges where these are finite and ``(u, v)``
    lies in the parameter rectangle, as Newton's shortened steps would leave
    it; elsewhere the clipped start values are returned, as by :func:`ray_newton`.
    """
    ulo, uhi, vlo, vhi = domain
    o_s, a, b = affine[0][:, None], affine[1][:, None], affine[2][:, None]
    x = origins - o_s
    d = directions
    n = np.cross(a, b, axis=0)
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        inv = -1.0 / (n[0] * d[0] + n[1] * d[1] + n[2] * d[2])  # 1 / det
        u = -_triple(x, b, d) * inv
        v = -_triple(a, x, d) * inv
        t = (n[0] * x[0] + n[1] * x[1] + n[2] * x[2]) * inv
    done = np.isfinite(u) & np.isfinite(v) & np.isfinite(t) & (u >= ulo) & (u <= uhi) & (v >= vlo) & (v <= vhi)
    if not done.all():
        miss = ~done
        u[miss] = np.clip(np.asarray(u0, dtype=float)[miss], ulo, uhi)
        v[miss] = np.clip(np.asarray(v0, dtype=float)[miss], vlo, vhi)
        t[miss] = np.asarray(t0, dtype=float)[miss]
    tangents = np.full((2, 3, u.size), np.nan)
    tangents[0][:, done] = a
    tangents[1][:, done] = b
    return u, v, t, done, tangents


def _triple(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Determinants ``[a, b, c] = a . (b x c)`` of (3, k) columns."""
    return a[0] * (b[1] * c[2] - b[2] * c[1]) + a[1] * (b[2] * c[0] - b[0] * c[2]) + a[2] * (b[0] * c[1] - b[1] * c[0])


def measure_line(
    sensor: Sensor,
    pose: np.ndarray,
    part_mesh: Any,
    faces: Iterable[Any],
    *,
    face_id: int | None = None,
    n_rays: int | None = None,
) -> LineMeasurement:
    """The points one viewpoint's laser line measures, on the exact surfaces.

    Parameters
    ----------
    sensor : Sensor
    pose : (6|7,) float
        ``x, y, z`` (mm), ``phi, theta, psi`` (z-y-z, degrees) and optionally ``gamma``.
    part_mesh : PartMesh-like
        The tessellation, with face ids and per-corner parameters.
    faces : iterable of Face-like
        The faces whose ids appear in ``part_mesh.face_ids``.
    face_id : int, optional
        Keep only the points of this face.
    n_rays : int, optional
        Rays per line; ``sensor.points_per_line`` by default.

    Returns
    -------
    LineMeasurement
    """
    pose = _one_pose(pose)
    by_id = {int(f.id): f for f in faces}
    origin, dirs, omega = laser_rays(sensor, pose, n_rays)
    origins = np.broadcast_to(origin, dirs.shape)
    ray, tri, loc, t_mesh = first_hits(intersector(part_mesh), part_mesh, origins, dirs)
    fids = np.asarray(part_mesh.face_ids)[tri].astype(int)
    if face_id is not None:
        keep = fids == int(face_id)
        ray, tri, loc, t_mesh, fids = ray[keep], tri[keep], loc[keep], t_mesh[keep], fids[keep]
    missing = sorted(set(np.unique(fids).tolist()) - set(by_id))
    if missing:
        raise GeometryError(f"measure_line: the mesh has faces {missing[:5]} that are not among the faces given")
    k = ray.size
    uv = barycentric_uv(part_mesh, tri, loc) if k else np.zeros((0, 2))
    points = loc.copy()
    normals = np.full((k, 3), np.nan)
    exact = np.zeros(k, dtype=bool)
    for fid in np.unique(fids):
        sel = np.flatnonzero(fids == fid)
        face = by_id[int(fid)]
        uv_r, t_r, ok = refine_ray_hits(face.surface, origins[ray[sel]], dirs[ray[sel]], t_mesh[sel], uv[sel])
        ok &= (t_r > 0) & face.domain.contains(uv_r)
        pts = origins[ray[sel]] + t_r[:, None] * dirs[ray[sel]]
        points[sel] = np.where(ok[:, None], pts, points[sel])
        uv[sel] = np.where(ok[:, None], uv_r, uv[sel])
        normals[sel] = surface_normals(face.surface, uv[sel, 0], uv[sel, 1])
        exact[sel] = ok
    # the side of the surface that the laser sees
    flip = np.einsum("ij,ij->i", normals, dirs[ray]) > 0
    normals[flip] *= -1.0
    if k:
        m = measure(sensor, pose, points, np.nan_to_num(normals), plane_tol_mm=PLANE_TOL_MM)
        d, alpha, beta, var = m.d_mm, m.alpha_deg, m.beta_deg, m.variance_mm2
        in_range = (
            (d >= sensor.standoff_min_mm) & (d <= sensor.standoff_max_mm) & (m.cos_incidence > 0)
            & (np.abs(alpha) <= sensor.alpha_max_deg) & (np.abs(beta) <= sensor.beta_max_deg)
        )
    else:
        d = alpha = beta = var = np.zeros(0)
        in_range = np.zeros(0, dtype=bool)
    return LineMeasurement(
        points_mm=points, normals=normals, uv=uv, face_ids=fids, ray_index=ray, sweep_deg=omega[ray],
        d_mm=d, alpha_deg=alpha, beta_deg=beta, variance_mm2=var, sigma_mm=np.sqrt(var),
        in_range=in_range, exact=exact,
    )


def best_accuracy(
    sensor: Sensor,
    poses: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    *,
    plane_tol_mm: float = PLANE_TOL_MM,
    part_mesh: Any = None,
    occlusion_tol_mm: float = 0.1,
    chunk: int = 4096,
) -> BestAccuracy:
    """Best modelled variance per sample point over a set of viewpoints (section 4.3 of the paper).

    A viewpoint measures a point when the point is in view (equation 7: in its
    laser plane within ``plane_tol_mm``, inside the fan, facing it, in the depth
    of field), within the incidence limits, and, when a tessellation is given,
    not occluded (the first mesh hit along the ray lies no more than
    ``occlusion_tol_mm`` in front of the point).

    Parameters
    ----------
    sensor : Sensor
    poses : (v, 6|7) float
    points : (m, 3) float, mm
        Sample points of a face (on its exact surface).
    normals : (m, 3) float
        Their unit normals, on the side to be measured.
    plane_tol_mm : float, mm
        Half the spacing of the laser lines along the trajectory, so that the
        stations of a trajectory cover the strip between them.
    part_mesh : PartMesh-like, optional
        For the occlusion test (Embree rays).
    occlusion_tol_mm : float, mm
        Allowance for the tessellation's distance from the exact surface.
    chunk : int
        Points per block (memory: about 10 arrays of v x chunk floats).

    Returns
    -------
    BestAccuracy
    """
    poses = np.atleast_2d(np.asarray(poses, dtype=float))
    points = np.asarray(points, dtype=float).reshape(-1, 3)
    normals = np.asarray(normals, dtype=float).reshape(-1, 3)
    m_pts = points.shape[0]
    best = np.full(m_pts, np.inf)
    which = np.full(m_pts, -1, dtype=int)
    count = np.zeros(m_pts, dtype=int)
    geo = np.full((3, m_pts), np.nan)
    caster = intersector(part_mesh) if part_mesh is not None else None
    for start in range(0, m_pts, max(int(chunk), 1)):
        sl = slice(start, min(start + int(chunk), m_pts))
        m = measure(sensor, poses, points[sl], normals[sl], plane_tol_mm=plane_tol_mm)
        ok = (m.in_view & (np.abs(m.alpha_deg) <= sensor.alpha_max_deg)
              & (np.abs(m.beta_deg) <= sensor.beta_max_deg))
        if caster is not None and np.any(ok):
            vi, pj = np.nonzero(ok)
            origin = poses[vi, :3]
            rel = points[sl][pj] - origin
            dist = np.linalg.norm(rel, axis=1)
            ray, _, _, t_hit = first_hits(caster, part_mesh, origin, rel / dist[:, None])
            first = np.full(vi.size, np.inf)
            first[ray] = t_hit
            blocked = first < dist - occlusion_tol_mm
            ok[vi[blocked], pj[blocked]] = False
        var = np.where(ok, m.variance_mm2, np.inf)
        idx = np.argmin(var, axis=0)
        cols = np.arange(var.shape[1])
        vbest = var[idx, cols]
        hit = np.isfinite(vbest)
        best[sl] = vbest
        which[sl] = np.where(hit, idx, -1)
        count[sl] = ok.sum(axis=0)
        for row, arr in enumerate((m.d_mm, m.alpha_deg, m.beta_deg)):
            geo[row, sl] = np.where(hit, arr[idx, cols], np.nan)
    return BestAccuracy(best, np.sqrt(best), which, geo[0], geo[1], geo[2], count)
