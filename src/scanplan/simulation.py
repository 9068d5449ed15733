"""Synthesized range scans of a part along a plan's scanning moves, with the sensor's noise.

Each viewpoint of a plan holds its orientation and moves along its travel axis
``t`` from ``position + scan_start_mm t`` to ``position + scan_end_mm t``
(:mod:`scanplan.plan`). The move is cut into ``n = max(1, round(L / h))`` equal
steps, ``L`` its length and ``h`` the profile spacing (``scan_speed_mm_s /
profile_rate_hz`` of the sensor by default), and one laser profile is taken at
the centre of each step, so that consecutive viewpoints of a trajectory tile it
without repeating a profile. A profile is the sensor's fan of rays
(:func:`scanplan.accuracy.laser_rays`, equation 4 of
``formulations/viewpoint_nlp.md``) from the shifted projection centre.

Every ray is cast against the part's tessellation with Embree; the first hit is
refined by Newton's method on the exact NURBS surface of the face hit
(:func:`scanplan.accuracy.ray_newton`, the iteration of
:func:`~scanplan.accuracy.refine_ray_hits`), all the hits of a block on one
face together, and the normal comes from the derivatives of its last
evaluation. When the exact intersection falls
outside that face's trims (a ray near a shared edge, where the flat triangles
and the surfaces differ), the faces meeting at the hit triangle's corners are
tried and the nearest exact intersection inside its trims is kept; a ray with
none is dropped. A point is measured when it lies in the depth of field, faces
the sensor and its incidence angles are admissible (equations 3 to 7). Its
modelled variance ``Var(d) + Var(alpha) + Var(beta)`` (equation 8) gives the
noise: a normal deviate of that variance added along the beam. Points on faces
other than the one a viewpoint was planned for are acquired too, as a real
sensor would. The per-trajectory range images are :mod:`scanplan.range_images`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scanplan.cloud import PointCloud
from scanplan.errors import PlanningError, ScanplanError, SensorError
from scanplan.frames import viewpoint_frames
from scanplan.sensor import Sensor, incidence_angles_deg, math_namespace, ray_geometry, variance_terms
from scanplan.visibility.rays import embree_directions, embree_origins, first_triangles, intersector

__all__ = [
    "SimulationOptions",
    "ScanSimulation",
    "profile_offsets",
    "scan_time_s",
    "simulate_scans",
    "simulate_plan",
    "placed_part",
]


@dataclass(frozen=True)
class SimulationOptions:
    """How scans are simulated.

    Parameters
    ----------
    profile_spacing_mm : float, optional
        Distance between laser profiles along a move; ``scan_speed_mm_s /
        profile_rate_hz`` of the sensor when not given (0.25 mm for ``nrcc``).
    n_rays : int, optional
        Rays per profile; ``points_per_line`` of the sensor when not given.
    noise : bool
        Add the modelled noise along the beam (False: exact points).
    max_incidence_deg : float, optional
        Largest ``|alpha|`` and ``|beta|`` at which a point is measured; the
        sensor's admissible limits when not given. Larger values extrapolate the
        variance law beyond its fitted range.
    mesh_tolerance_mm : float, optional
        Chordal tolerance of the tessellation used to cast rays when none is
        given; ``1e-3`` of the part's diagonal by default. Hits are refined on
        the exact surfaces whatever it is.
    chunk_rays : int
        Rays cast and refined per block (memory: 7 words a ray, about 40 doubles a ray that hits); blocks of
        a few megabytes of hits stay in the processor's cache better than larger ones.
    threads : int
        Blocks processed at once, each in a thread of its own (Embree's queries
        and numpy's array loops release the interpreter lock). The results do
        not depend on it.
    """

    profile_spacing_mm: float | None = None
    n_rays: int | None = None
    noise: bool = True
    max_incidence_deg: float | None = None
    mesh_tolerance_mm: float | None = None
    chunk_rays: int = 1 << 18
    threads: int = 1

    def __post_init__(self) -> None:
        for name in ("profile_spacing_mm", "max_incidence_deg", "mesh_tolerance_mm"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not math.isfinite(value) or value <= 0):
                raise PlanningError(f"SimulationOptions.{name}: expected a number > 0, got {value!r}")
        if self.max_incidence_deg is not None and self.max_incidence_deg >= 90:
            raise PlanningError(f"SimulationOptions.max_incidence_deg: expected < 90, got {self.max_incidence_deg}")
        for name, low in (("n_rays", 1), ("chunk_rays", 1024), ("threads", 1)):
            value = getattr(self, name)
            if value is None and name == "n_rays":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
                raise PlanningError(f"SimulationOptions.{name}: expected an integer >= {low}, got {value!r}")
        if not isinstance(self.noise, bool):
            raise PlanningError(f"SimulationOptions.noise: expected True or False, got {self.noise!r}")


@dataclass(frozen=True, eq=False)
class ScanSimulation:
    """The points a simulated scan measured, one row per point.

    Attributes
    ----------
    cloud : PointCloud
        Noisy points with face id, trajectory id, modelled sigma and sensor position.
    exact_mm : (n, 3) float, mm
        The same points before noise, on the exact surfaces.
    normals : (n, 3) float
        Unit surface normals there, facing the sensor.
    viewpoint, profile, ray : (n,) int
        The viewpoint (plan index), the profile along its move and the ray in the fan.
    d_mm, alpha_deg, beta_deg : (n,) float
        Range and incidence angles (equations 3 to 6).
    noise_mm : (n,) float, mm
        Signed noise added along the beam (``cloud.points_mm = exact_mm + noise_mm * beam``).
    viewpoint_trajectory : (v,) int
        Trajectory id of each viewpoint.
    viewpoint_profiles : (v,) int
        Profiles taken along each viewpoint's move.
    n_rays : int
        Rays per profile.
    rays_cast, rays_hit, rays_dropped, rays_rejected : int
        Rays cast; rays whose first mesh hit was found; hits without an exact
        intersection inside the trims (dropped); exact hits outside the depth of
        field or the incidence limits, or facing away (rejected).
    seconds : float
        Wall time of the simulation (casting, refinement, noise).
    cast_seconds : float
        Of which in Embree's first-hit queries.
    stage_seconds : dict of str to float
        The wall time by stage: ``setup`` (triangle tables, fans, profile
        centres), ``rays`` (Embree's float32 rays), ``embree`` (the first-hit
        queries, ``cast_seconds``), ``mesh`` (hits grouped by face, located on
        their triangles in float64, seed parameters), ``refine`` (Newton on the
        exact surfaces, trims, neighbouring faces, normals), ``measure``
        (equations 3 to 8, depth of field and incidence limits) and ``output``
        (noise and the cloud). With several threads the times of the stages
        run in blocks are added over the threads.
    """

    cloud: PointCloud
    exact_mm: np.ndarray
    normals: np.ndarray
    viewpoint: np.ndarray
    profile: np.ndarray
    ray: np.ndarray
    d_mm: np.ndarray
    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    noise_mm: np.ndarray
    viewpoint_trajectory: np.ndarray
    viewpoint_profiles: np.ndarray
    n_rays: int
    rays_cast: int
    rays_hit: int
    rays_dropped: int
    rays_rejected: int
    seconds: float
    cast_seconds: float
    stage_seconds: dict = field(default_factory=dict)

    @property
    def points_per_second(self) -> float:
        """Measured points per second of wall time."""
        return len(self.cloud) / self.seconds if self.seconds > 0 else math.inf

    @property
    def empty_trajectories(self) -> list[int]:
        """Ids of the trajectories that measured no point: every ray missed, or met a
        surface outside the depth of field or the incidence limits."""
        planned = np.unique(self.viewpoint_trajectory)
        return [int(t) for t in planned[~np.isin(planned, self.cloud.trajectory_id)]]


def profile_offsets(scan_start_mm: float, scan_end_mm: float, spacing_mm: float) -> np.ndarray:
    """Travel offsets of the profiles along one scanning move.

    The move is cut into ``n = max(1, round(L / spacing))`` equal steps and a
    profile is taken at the centre of each (a move of length 0 gives one
    profile at its start).

    Parameters
    ----------
    scan_start_mm, scan_end_mm : float, mm
        Offsets of the move's ends along the travel axis.
    spacing_mm : float, mm

    Returns
    -------
    (n,) float, mm
        In the direction of the move.
    """
    length = float(scan_end_mm) - float(scan_start_mm)
    n = max(1, int(round(abs(length) / float(spacing_mm))))
    if length == 0.0:
        return np.array([float(scan_start_mm)])
    return float(scan_start_mm) + (np.arange(n) + 0.5) * (length / n)


def scan_time_s(plan, sensor) -> float:
    """Estimated time to carry out a plan, s.

    The sum over viewpoints, in plan order, of the scanning move's length over
    ``scan_speed_mm_s``, plus the straight moves from the end of each scanning
    move to the start of the next over ``travel_speed_mm_s``.
    """
    if not plan.viewpoints:
        return 0.0
    pos = np.array([vp.position_mm for vp in plan.viewpoints], dtype=float)
    axis = np.array([vp.travel_axis for vp in plan.viewpoints], dtype=float)
    s0 = np.array([vp.scan_start_mm for vp in plan.viewpoints], dtype=float)
    s1 = np.array([vp.scan_end_mm for vp in plan.viewpoints], dtype=float)
    start, end = pos + s0[:, None] * axis, pos + s1[:, None] * axis
    moves = np.linalg.norm(start[1:] - end[:-1], axis=1).sum()
    return float(np.abs(s1 - s0).sum() / sensor.scan_speed_mm_s + moves / sensor.travel_speed_mm_s)


def _check_poses(poses, offsets) -> tuple[np.ndarray, np.ndarray]:
    poses = np.asarray(poses, dtype=float)
    if poses.ndim == 1:
        poses = poses[None, :]
    if poses.ndim != 2 or poses.shape[1] not in (6, 7) or not np.all(np.isfinite(poses)):
        raise SensorError(f"simulate_scans: poses: expected a finite (v, 6) or (v, 7) array, got {np.shape(poses)}")
    offsets = np.asarray(offsets, dtype=float).reshape(-1, 2) if np.size(offsets) else np.zeros((0, 2))
    if offsets.shape != (poses.shape[0], 2) or not np.all(np.isfinite(offsets)):
        raise SensorError(f"simulate_scans: scan_offsets_mm: expected finite ({poses.shape[0]}, 2), got {np.shape(offsets)}")
    return poses, offsets


class _Refiner:
    """Exact first hits of rays on the faces, from Embree's hits on the tessellation.

    Arrays of rays and hits are components first ((3, k) origins, directions
    and points), so that the arithmetic of every stage runs on contiguous rows.
    """

    def __init__(self, part_mesh: Any, faces: Sequence[Any]) -> None:
        self.mesh = part_mesh
        self.caster = intersector(part_mesh)
        self.corners = np.asarray(part_mesh.mesh.faces, dtype=np.int64)
        self.tri_uv = np.asarray(part_mesh.triangle_uv, dtype=float)
        self.tri_face = np.asarray(part_mesh.face_ids, dtype=np.int64)
        self.faces = {int(f.id): f for f in faces}
        missing = sorted(set(np.unique(self.tri_face).tolist()) - set(self.faces))
        if missing:
            raise ScanplanError(f"simulate_scans: the mesh has faces {missing[:5]} that are not among the faces given")
        self.tri_data = _triangle_table(np.asarray(part_mesh.mesh.triangles, dtype=float), self.tri_uv)
        self.tri_corner_uv = np.ascontiguousarray(self.tri_uv.reshape(-1, 6).T)  # u0, v0, u1, v1, u2, v2
        # the face of each triangle as a rank among the face ids, small integers that sort in linear time
        self.face_ids = np.unique(self.tri_face)
        rank = np.searchsorted(self.face_ids, self.tri_face)
        self.tri_rank = rank.astype(np.int16 if self.face_ids.size < (1 << 15) else np.int32)
        # (vertex, face) incidences with the vertex's parameters on that face, sorted by vertex
        vert = self.corners.ravel()
        face = np.repeat(self.tri_face, 3)
        key = np.unique(np.column_stack([vert, face]), axis=0, return_index=True)[1]
        self.inc_vertex = vert[key]
        self.inc_face = face[key]
        self.inc_uv = self.tri_uv.reshape(-1, 2)[key]
        self.inc_start = np.searchsorted(self.inc_vertex, np.arange(int(vert.max(initial=-1)) + 2))

    def mesh_hits(self, tri: np.ndarray, o: np.ndarray, d: np.ndarray):
        """Range on the hit triangle's plane (float64) and the parameters interpolated there.

        The same as :func:`scanplan.visibility.rays.first_hits` and
        :func:`~scanplan.visibility.rays.barycentric_uv`, from per-triangle
        constants: corner ``a``, normal ``n = e1 x e2``, the dual vectors
        ``g1, g2`` giving the barycentric coordinates ``(p - a) . g`` and the
        corners' parameters (``u = u_a + w_b (u_b - u_a) + w_c (u_c - u_a)``).

        Returns
        -------
        t : (k,) float, mm
        u, v : (k,) float
        """
        c = self.tri_data.take(tri, axis=1)  # (_TRI_ROWS, k)
        a, n = c[0:3], c[3:6]
        with np.errstate(divide="ignore", invalid="ignore"):
            t = _dot3(n, a - o) / _dot3(n, d)
            rel = o + t * d - a
            w1 = _dot3(rel, c[6:9])
            w2 = _dot3(rel, c[9:12])
            # a point just outside its triangle: barycentric coordinates clipped to [0, 1] and renormalised
            out = np.flatnonzero((w1 < 0.0) | (w2 < 0.0) | (w1 + w2 > 1.0))
            if out.size:
                bary = np.clip(np.stack([1.0 - w1[out] - w2[out], w1[out], w2[out]]), 0.0, 1.0)
                bary /= bary.sum(axis=0)
                w1[out], w2[out] = bary[1], bary[2]
        u = c[12] + w1 * c[14] + w2 * c[16]
        v = c[13] + w1 * c[15] + w2 * c[17]
        return t, u, v

    def _inside_triangle(self, tri: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Whether parameters lie in their seed triangle's uv corners (hence inside the trims)."""
        c = self.tri_corner_uv.take(tri, axis=1)  # u0, v0, u1, v1, u2, v2
        e1u, e1v, e2u, e2v = c[2] - c[0], c[3] - c[1], c[4] - c[0], c[5] - c[1]
        r0, r1 = u - c[0], v - c[1]
        det = e1u * e2v - e1v * e2u
        with np.errstate(divide="ignore", invalid="ignore"):
            a = (r0 * e2v - r1 * e2u) / det
            b = (e1u * r1 - e1v * r0) / det
        return (a >= 0) & (b >= 0) & (a + b <= 1)

    def refine(self, o: np.ndarray, d: np.ndarray, tri: np.ndarray, fid: np.ndarray, t_mesh: np.ndarray,
               u0: np.ndarray, v0: np.ndarray):
        """Exact hits of the rays ``o + t d`` (3, k) first met on triangles ``tri``.

        The hits come grouped by face (``fid = tri_face[tri]``, non-decreasing);
        each face's hits are refined together, on views of the arrays
        (:func:`scanplan.accuracy.ray_newton`); those that leave their face's
        trims are tried on the faces at the hit triangle's corners.

        Returns
        -------
        fid : (k,) int
            Face of each exact hit.
        u, v, t : (k,) float
        normals : (3, k) float
            Unit surface normals where found.
        ok : (k,) bool
            Whether an exact hit inside the trims was found.
        """
        from scanplan.accuracy import ray_newton
        from scanplan.geometry.tangents import normals_from_tangents

        k = tri.size
        fid = fid.copy()
        u, v, t = u0.copy(), v0.copy(), t_mesh.copy()
        normals = np.full((3, k), np.nan)
        ok = np.zeros(k, dtype=bool)
        bounds = np.r_[0, np.flatnonzero(np.diff(fid)) + 1, k] if k else np.zeros(1, dtype=np.int64)
        for lo, hi in zip(bounds[:-1].tolist(), bounds[1:].tolist()):
            face = self.faces[int(fid[lo])]
            u_r, v_r, t_r, conv, tan = ray_newton(
                face.surface, o[:, lo:hi], d[:, lo:hi], t_mesh[lo:hi], u0[lo:hi], v0[lo:hi]
            )
            good = conv & (t_r > 0)
            inside = good & self._inside_triangle(tri[lo:hi], u_r, v_r)
            check = np.flatnonzero(good & ~inside)
            if check.size:
                inside[check] = face.domain.contains(np.column_stack([u_r[check], v_r[check]]))
            u[lo:hi], v[lo:hi], t[lo:hi], ok[lo:hi] = u_r, v_r, t_r, inside
            mine = np.flatnonzero(inside)
            if mine.size:
                normals[:, lo + mine] = normals_from_tangents(
                    face.surface, u_r[mine], v_r[mine], tan[0][:, mine], tan[1][:, mine]
                )
        bad = np.flatnonzero(~ok)
        if bad.size:
            self._neighbours(o, d, tri, t_mesh, bad, fid, u, v, t, normals, ok)
        return fid, u, v, t, normals, ok

    def _neighbours(self, o, d, tri, t_mesh, bad, fid, u, v, t, normals, ok) -> None:
        """Try the faces at the hit triangle's corners for hits that left their face's trims (in place)."""
        from scanplan.accuracy import ray_newton
        from scanplan.geometry.tangents import normals_from_tangents

        verts = self.corners[tri[bad]].ravel()
        owner = np.repeat(bad, 3)
        start, stop = self.inc_start[verts], self.inc_start[verts + 1]
        counts = stop - start
        owner = np.repeat(owner, counts)
        slot = np.repeat(start - np.cumsum(counts) + counts, counts) + np.arange(counts.sum())
        cand_face, cand_uv = self.inc_face[slot], self.inc_uv[slot]
        keep = cand_face != fid[owner]
        owner, cand_face, cand_uv = owner[keep], cand_face[keep], cand_uv[keep]
        _, first = np.unique(np.column_stack([owner, cand_face]), axis=0, return_index=True)
        owner, cand_face, cand_uv = owner[first], cand_face[first], cand_uv[first]
        best_t = np.full(tri.size, np.inf)
        for f in np.unique(cand_face):
            sel = np.flatnonzero(cand_face == f)
            face = self.faces[int(f)]
            rows = owner[sel]
            u_r, v_r, t_r, conv, tan = ray_newton(
                face.surface, o[:, rows], d[:, rows], t_mesh[rows], cand_uv[sel, 0], cand_uv[sel, 1]
            )
            good = conv & (t_r > 0)
            good[good] = face.domain.contains(np.column_stack([u_r[good], v_r[good]]))
            better = np.flatnonzero(good & (t_r < best_t[rows]))
            if not better.size:
                continue
            r = rows[better]
            best_t[r] = t_r[better]
            fid[r], u[r], v[r], t[r], ok[r] = f, u_r[better], v_r[better], t_r[better], True
            normals[:, r] = normals_from_tangents(
                face.surface, u_r[better], v_r[better], tan[0][:, better], tan[1][:, better]
            )


#: Rows of the per-triangle table of :func:`_triangle_table`.
_TRI_ROWS = 18


def _triangle_table(triangles: np.ndarray, tri_uv: np.ndarray) -> np.ndarray:
    """Per-triangle constants of :meth:`_Refiner.mesh_hits`, (18, t), one triangle per column.

    Rows: corner ``a`` (3), normal ``e1 x e2`` (3), ``g1 = (d11 e1 - d01 e2) / den``
    and ``g2 = (d00 e2 - d01 e1) / den`` (3 each; ``d_ij`` the dot products of the
    edges ``e1 = b - a``, ``e2 = c - a`` and ``den = d00 d11 - d01^2``, so that
    ``(p - a) . g1`` and ``(p - a) . g2`` are the barycentric weights of ``b``
    and ``c``), the parameters ``(u, v)`` of ``a`` and their differences
    ``b - a`` and ``c - a`` (2 each).
    """
    a = triangles[:, 0]
    e1 = triangles[:, 1] - a
    e2 = triangles[:, 2] - a
    d00 = np.einsum("ij,ij->i", e1, e1)
    d01 = np.einsum("ij,ij->i", e1, e2)
    d11 = np.einsum("ij,ij->i", e2, e2)
    with np.errstate(divide="ignore", invalid="ignore"):
        den = (d00 * d11 - d01 * d01)[:, None]
        g1 = (d11[:, None] * e1 - d01[:, None] * e2) / den
        g2 = (d00[:, None] * e2 - d01[:, None] * e1) / den
    uv = tri_uv.reshape(-1, 3, 2)
    table = np.concatenate([a, np.cross(e1, e2), g1, g2, uv[:, 0], uv[:, 1] - uv[:, 0], uv[:, 2] - uv[:, 0]], axis=1)
    return np.ascontiguousarray(table.T)


def _dot3(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products of (3, k) columns."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def simulate_scans(
    sensor: Sensor,
    poses: np.ndarray,
    scan_offsets_mm: np.ndarray,
    faces: Sequence[Any],
    part_mesh: Any,
    *,
    trajectory_ids: np.ndarray | None = None,
    seed: int = 0,
    options: SimulationOptions | None = None,
) -> ScanSimulation:
    """Simulate the scanning moves of viewpoints over faces.

    Parameters
    ----------
    sensor : Sensor
    poses : (v, 6|7) float
        Viewpoints: ``x, y, z`` mm, ``phi, theta, psi`` (z-y-z) and ``gamma`` degrees.
    scan_offsets_mm : (v, 2) float, mm
        Start and end of each move along the viewpoint's travel axis.
    faces : sequence of Face-like
        Objects with ``id``, ``surface`` and ``domain``, in the poses' frame.
    part_mesh : PartMesh-like
        Their tessellation (``mesh``, ``face_ids``, ``triangle_uv``).
    trajectory_ids : (v,) int, optional
        Trajectory of each viewpoint; the viewpoint index when not given.
    seed : int
        Seed of the noise generator.
    options : SimulationOptions, optional

    Returns
    -------
    ScanSimulation
    """
    from scanplan.accuracy import laser_rays

    opts = options or SimulationOptions()
    poses, offsets = _check_poses(poses, scan_offsets_mm)
    n_vp = poses.shape[0]
    traj = np.arange(n_vp) if trajectory_ids is None else np.asarray(trajectory_ids, dtype=np.int64).reshape(-1)
    if traj.shape != (n_vp,):
        raise SensorError(f"simulate_scans: trajectory_ids: expected ({n_vp},), got {traj.shape}")
    spacing = opts.profile_spacing_mm or sensor.scan_speed_mm_s / sensor.profile_rate_hz
    n_rays = int(opts.n_rays or sensor.points_per_line)
    limits = (opts.max_incidence_deg or sensor.alpha_max_deg, opts.max_incidence_deg or sensor.beta_max_deg)
    rng = np.random.default_rng(seed)
    clock = time.perf_counter()
    stages = dict.fromkeys(("setup", "rays", "embree", "mesh", "refine", "measure", "output"), 0.0)
    refiner = _Refiner(part_mesh, faces)

    frames = viewpoint_frames(poses) if n_vp else np.zeros((0, 3, 3))
    fan = np.array([laser_rays(sensor, poses[i], n_rays)[1] for i in range(n_vp)]).reshape(n_vp, n_rays, 3)
    fan32 = embree_directions(fan.reshape(-1, 3)).reshape(fan.shape)
    prof = [profile_offsets(offsets[i, 0], offsets[i, 1], spacing) for i in range(n_vp)]
    # every profile: its viewpoint, its index along the move and its projection centre
    jobs_vp = np.repeat(np.arange(n_vp), [p.size for p in prof])
    jobs_k = np.concatenate([np.arange(p.size) for p in prof]) if n_vp else np.zeros(0, dtype=np.int64)
    shift = np.concatenate(prof) if n_vp else np.zeros(0)
    centres = poses[jobs_vp, :3] + shift[:, None] * frames[jobs_vp, :, 0]
    centres32 = embree_origins(refiner.caster, centres)
    frame_rows = np.ascontiguousarray(frames.reshape(n_vp, 9).T)  # (9, v): frame[i, j] in row 3 i + j
    fan_rows = np.ascontiguousarray(fan.reshape(-1, 3).T)  # (3, v n_rays), ray k of viewpoint i in column i n_rays + k
    centre_rows = np.ascontiguousarray(centres.T)
    per_chunk = max(1, opts.chunk_rays // n_rays)
    out = _Outputs(max(4 * per_chunk * n_rays, _OUTPUT_ROWS), jobs_vp.size * n_rays)
    counts = np.zeros(3, dtype=np.int64)

    def block(start: int):
        """Cast, refine and measure the profiles ``start .. start + per_chunk``."""
        times = dict.fromkeys(("rays", "embree", "mesh", "refine", "measure"), 0.0)
        tic = time.perf_counter()
        jv = jobs_vp[start:start + per_chunk]
        o32 = np.repeat(centres32[start:start + per_chunk], n_rays, axis=0)
        d32 = fan32[jv].reshape(-1, 3)
        tic = _lap(times, "rays", tic)
        tri = first_triangles(refiner.caster, o32, d32)
        tic = _lap(times, "embree", tic)
        hit = np.flatnonzero(tri >= 0)
        # hits grouped by face, in ray order within each
        by_face = np.argsort(refiner.tri_rank[tri[hit]], kind="stable")
        hit = hit[by_face]
        tri = tri[hit].astype(np.int64)
        fid = refiner.tri_face[tri]
        row = hit // n_rays + start  # profile of each hit
        ray = hit % n_rays
        vp = jobs_vp[row]
        o = centre_rows.take(row, axis=1)
        d = fan_rows.take(vp * n_rays + ray, axis=1)
        t_mesh, u0, v0 = refiner.mesh_hits(tri, o, d)
        tic = _lap(times, "mesh", tic)
        fid, u, v, t, normals, ok = refiner.refine(o, d, tri, fid, t_mesh, u0, v0)
        tic = _lap(times, "refine", tic)
        values = _measure_block(sensor, o, d, frame_rows, vp, t, normals, ok, limits, fid, row, ray, hit, o32.shape[0])
        n_ok = int(np.count_nonzero(ok))
        _lap(times, "measure", tic)
        return values, (hit.size, hit.size - n_ok, n_ok - values["d"].size), times

    starts = range(0, jobs_vp.size, per_chunk)
    stages["setup"] = time.perf_counter() - clock

    def collect(results) -> None:
        for values, block_counts, times in results:
            tic = time.perf_counter()
            out.add(**values)
            counts[:] += block_counts
            for name, value in times.items():
                stages[name] += value
            _lap(stages, "output", tic)

    if opts.threads > 1 and len(starts) > 1:
        from concurrent.futures import ThreadPoolExecutor

        # Embree's scene is committed by its first query: make it before the threads share it
        first_triangles(refiner.caster, centres32[:1], fan32[0, :1])
        with ThreadPoolExecutor(max_workers=opts.threads) as pool:
            collect(pool.map(block, starts))
    else:
        collect(map(block, starts))
    tic = time.perf_counter()
    data = out.finish()
    n = data["d"].size
    noise = rng.standard_normal(n) * data["sigma"] if opts.noise else np.zeros(n)
    vp = jobs_vp[data["row"]]
    ray = data["ray"]
    noisy = fan[vp, ray]
    noisy *= noise[:, None]
    noisy += data["exact"]
    cloud = PointCloud(noisy, data["face"], traj[vp], data["sigma"], centres[data["row"]])
    _lap(stages, "output", tic)
    seconds = time.perf_counter() - clock
    return ScanSimulation(
        cloud=cloud, exact_mm=data["exact"], normals=data["normal"], viewpoint=vp,
        profile=jobs_k[data["row"]].astype(np.int64), ray=ray, d_mm=data["d"],
        alpha_deg=data["alpha"], beta_deg=data["beta"], noise_mm=noise, viewpoint_trajectory=traj,
        viewpoint_profiles=np.array([p.size for p in prof], dtype=np.int64), n_rays=n_rays,
        rays_cast=int(jobs_vp.size * n_rays), rays_hit=int(counts[0]), rays_dropped=int(counts[1]),
        rays_rejected=int(counts[2]), seconds=seconds, cast_seconds=stages["embree"], stage_seconds=stages,
    )


def _lap(stages: dict, name: str, since: float) -> float:
    """Add the time since ``since`` to ``stages[name]``; returns the time now."""
    now = time.perf_counter()
    stages[name] += now - since
    return now


#: Rows reserved for the results at first (address space only: pages are touched as rows are written).
_OUTPUT_ROWS = 1 << 24


class _Outputs:
    """Per-point results written block by block into reserved arrays, shrunk to size at the end.

    ``capacity`` rows are reserved (``np.empty``: untouched pages cost no
    memory); past them the arrays grow geometrically (``ndarray.resize``, which
    zero-fills the new rows) up to ``limit`` rows, the most there can be (one
    point a ray).
    """

    _FIELDS = {"exact": (3, float), "normal": (3, float), "sigma": (0, float), "d": (0, float), "alpha": (0, float),
               "beta": (0, float), "face": (0, np.int64), "row": (0, np.int64), "ray": (0, np.int64)}

    def __init__(self, capacity: int, limit: int) -> None:
        self.size = 0
        self.limit = int(limit)
        self.capacity = min(int(capacity), self.limit)
        self.arrays = {k: np.empty((self.capacity, w) if w else self.capacity, dtype=dt)
                       for k, (w, dt) in self._FIELDS.items()}

    def add(self, **values: np.ndarray) -> None:
        """Append rows; vectors are given components first, (3, k)."""
        k = values["d"].size
        if self.size + k > self.capacity:
            self._resize(min(self.limit, max(2 * self.capacity, self.size + k)))
        sl = slice(self.size, self.size + k)
        for name, arr in values.items():
            self.arrays[name][sl] = arr.T if self._FIELDS[name][0] else arr
        self.size += k

    def _resize(self, rows: int) -> None:
        for arr in self.arrays.values():
            arr.resize((rows,) + arr.shape[1:], refcheck=False)
        self.capacity = rows

    def finish(self) -> dict[str, np.ndarray]:
        """The arrays of the rows written."""
        self._resize(self.size)
        return self.arrays


def _measure_block(sensor, o, b, frame_rows, vp, t, normals, ok, limits, fid, row, ray, hit, n_cast) -> dict:
    """Measurement geometry of exact hits (components first): the rows of :class:`_Outputs` of the measurable ones.

    The hits may come in any order; they are written in the order of ``hit``,
    their index among the ``n_cast`` rays of the block.

    Only hits with ``ok`` and a range ``t`` within the depth of field (to a
    margin of rounding: the range ``d`` of equation 3 is ``|t b|`` with ``b``
    unit) are measured; ``frame_rows`` (9, v) holds each viewpoint's frame
    ``R[i, j]`` in row ``3 i + j`` (axis ``j`` in rows ``j, j + 3, j + 6``).
    """
    slack = 1e-9 * sensor.standoff_max_mm
    sel = np.flatnonzero(ok & (t >= sensor.standoff_min_mm - slack) & (t <= sensor.standoff_max_mm + slack))
    o, b, t, normals = o[:, sel], b[:, sel], t[sel], normals[:, sel]
    frame = frame_rows.take(vp[sel], axis=1)
    pts = o + t * b
    flip = _dot3(normals, b) > 0
    normals[:, flip] *= -1.0
    axes = tuple((frame[j], frame[j + 3], frame[j + 6]) for j in range(3))
    xp = math_namespace("numpy")
    with np.errstate(divide="ignore", invalid="ignore"):
        geo = ray_geometry(tuple(o), axes, tuple(pts), tuple(normals), xp)
        alpha, beta, _ = incidence_angles_deg(geo, xp)
        vd, va, vb = variance_terms(sensor, geo.d, alpha, beta, xp)
    keep = (
        np.isfinite(normals).all(axis=0) & (geo.nu_rho > 0)
        & (geo.d >= sensor.standoff_min_mm) & (geo.d <= sensor.standoff_max_mm)
        & (np.abs(alpha) <= limits[0]) & (np.abs(beta) <= limits[1])
    )
    got = np.flatnonzero(keep)
    slot = np.full(n_cast, -1, dtype=np.int64)
    slot[hit[sel[got]]] = np.arange(got.size)
    got = got[slot[slot >= 0]]  # in ray order
    rows = sel[got]
    return dict(exact=pts[:, got], normal=normals[:, got], sigma=np.sqrt((vd + va + vb)[got]), d=geo.d[got],
                alpha=alpha[got], beta=beta[got], face=fid[rows], row=row[rows], ray=ray[rows])


def _plan_arrays(plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    poses = plan.poses
    offsets = np.array([[vp.scan_start_mm, vp.scan_end_mm] for vp in plan.viewpoints], dtype=float).reshape(-1, 2)
    traj = np.array([vp.trajectory_id for vp in plan.viewpoints], dtype=np.int64)
    return poses, offsets, traj


def placed_part(plan, part):
    """The part in the plan's frame (moved by ``plan.part_to_frame`` when that is not the identity)."""
    matrix = np.asarray(plan.part_to_frame, dtype=float)
    if matrix.shape != (4, 4):
        raise ScanplanError(f"plan frame: part_to_frame: expected 4x4, got {matrix.shape}")
    return part if np.allclose(matrix, np.eye(4), atol=0, rtol=0) else part.transformed(matrix)


def simulate_plan(
    plan,
    part,
    sensor: Sensor,
    seed: int = 0,
    *,
    options: SimulationOptions | None = None,
    part_mesh: Any = None,
) -> ScanSimulation:
    """Simulate every scanning move of a plan over a part.

    Parameters
    ----------
    plan : scanplan.plan.Plan
    part : scanplan.cad.part.Part
        In its own frame; placed by ``plan.part_to_frame`` here.
    sensor : Sensor
    seed : int
        Seed of the noise generator.
    options : SimulationOptions, optional
    part_mesh : PartMesh, optional
        Tessellation of the part *in the plan's frame*; made here when not given.

    Returns
    -------
    ScanSimulation
        Points in the plan's frame.

    Raises
    ------
    ScanplanError
        The plan was made for another part (its faces are not the part's).
    """
    opts = options or SimulationOptions()
    placed = placed_part(plan, part)
    planned = set(int(f) for f in plan.part.get("faces_planned", []))
    unknown = sorted(planned - set(placed.face_ids))
    if unknown:
        raise ScanplanError(
            f"simulate_plan: the plan's faces {unknown[:5]} are not faces of {part.path or 'the part'}; "
            "was the plan made for another file?"
        )
    if part_mesh is None:
        tol = opts.mesh_tolerance_mm or 1e-3 * placed.diagonal_mm
        part_mesh = placed.tessellate(tol)
    poses, offsets, traj = _plan_arrays(plan)
    return simulate_scans(sensor, poses, offsets, placed.faces, part_mesh, trajectory_ids=traj, seed=seed, options=opts)
