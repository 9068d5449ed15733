"""The accuracy floor of surface points: the best modelled accuracy any pose can give them.

For each point, sight lines over the cone of admissible angles from its normal
are cast against the scene (the part and the objects around it) with Embree;
the floor is the least sigma and the least expected distance to the surface over
the free ones (``formulations/accuracy_floor.md``, equations 5 and 6, section 5
for the directions). It is the yardstick a plan, or a comparison of two plans,
is read against; the face planner also starts a station from the free line that
attains it where no pose of its passes sees a cell (:func:`floor_pose`,
``formulations/occlusion_cuts.md`` section 7a).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scanplan.errors import PlanningError
from scanplan.frames import poses_from_frames, tangent_frames, viewpoint_frames
from scanplan.formulations.accuracy_floor import (
    cone_half_angle_deg,
    incidence_table,
    line_floor,
    line_values,
    normal_attains_floor,
)
from scanplan.sensor import measure
from scanplan.visibility.scene import Scene
from scanplan.visibility.sightlines import sight_segments, sightlines

__all__ = ["AccuracyFloor", "cone_directions", "accuracy_floor", "floor_pose", "laser_plane", "seen_on_plane"]


@dataclass(frozen=True, eq=False)
class AccuracyFloor:
    """Floors of a set of surface points (equations 5 and 6).

    Attributes
    ----------
    sigma_mm : (n,) float, mm
        Least modelled sigma; ``inf`` where no sight line is free.
    distance_mm : (n,) float, mm
        Least expected distance of a measured point to the surface.
    theta_deg : (n,) float, degrees
        Angle from the normal of the line attaining ``distance_mm``.
    direction : (n, 3) float
        That line's unit direction, from the point towards the sensor.
    spacing_deg : float, degrees
        The finest direction spacing searched (section 5).
    """

    sigma_mm: np.ndarray
    distance_mm: np.ndarray
    theta_deg: np.ndarray
    direction: np.ndarray
    spacing_deg: float

    @property
    def reachable(self) -> np.ndarray:
        """(n,) bool: some free sight line within the incidence limits."""
        return np.isfinite(self.sigma_mm)


def cone_directions(count: int, half_angle_deg: float) -> tuple[np.ndarray, float]:
    """The normal and a Fibonacci spiral of ``count`` directions over a cone about +z (section 5).

    Returns
    -------
    directions : (count + 1, 3) float
        Unit vectors, the first one +z.
    spacing_rad : float
        ``sqrt(solid angle / count)``: the spiral's typical spacing.
    """
    if count < 1:
        raise PlanningError(f"cone_directions: count: expected at least 1, got {count}")
    if not 0.0 < half_angle_deg < 90.0:
        raise PlanningError(f"cone_directions: half angle: expected in (0, 90) degrees, got {half_angle_deg}")
    lo = math.cos(math.radians(half_angle_deg))
    i = np.arange(count) + 0.5
    z = 1.0 - (1.0 - lo) * i / count
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    spiral = np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    return np.vstack([[0.0, 0.0, 1.0], spiral]), math.sqrt(2.0 * math.pi * (1.0 - lo) / count)


def _free_ranges(rays, scene: Scene, sensor, points: np.ndarray, dirs: np.ndarray) -> np.ndarray:
    """(n, m) distances from each point to the first obstacle along each of its lines, ``inf`` where free."""
    n, m, _ = dirs.shape
    q = np.repeat(points, m, axis=0)
    u = dirs.reshape(-1, 3)
    starts, ends = sight_segments(q + sensor.standoff_max_mm * u, q, scene.exclude_tol_mm)
    hits = rays.hits(starts, ends)
    return (np.linalg.norm(starts - q, axis=1) + hits.distance_mm).reshape(n, m)


def _angles_deg(dirs: np.ndarray, normals: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip(np.einsum("nmk,nk->nm", dirs, normals), -1.0, 1.0)))


def _around(best: np.ndarray, step_rad: float, k: int) -> np.ndarray:
    """(n, k*k, 3): a square of directions about each of ``best`` (n, 3), ``step_rad`` apart."""
    b1, b2 = tangent_frames(best)
    offsets = step_rad * (np.arange(k) - (k - 1) / 2.0)
    i, j = np.meshgrid(offsets, offsets, indexing="ij")
    d = best[:, None, :] + i.reshape(1, -1, 1) * b1[:, None, :] + j.reshape(1, -1, 1) * b2[:, None, :]
    return d / np.linalg.norm(d, axis=2, keepdims=True)


def _starts(sensor, table, theta, h, dirs, count: int, spacing: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Starting lines of the pattern searches: per point, the best spiral line for sigma and for the
    distance, then the best ones more than two spacings from those already taken (other basins)."""
    rows = np.arange(theta.shape[0])
    near = math.cos(2.0 * spacing)
    out, costs = [], list(line_values(sensor, table, theta, h))
    for _ in range(count):
        picked = []
        for c in costs:
            u = dirs[rows, np.argmin(c, axis=1)]
            c[np.einsum("nmk,nk->nm", dirs, u) > near] = np.inf  # that basin is taken
            picked.append(u)
        out.append((picked[0], picked[1]))
    return out


def _pattern(sensor, table, rays, scene, q, nn, top, spacing, refine, u_s, u_d):
    """The pattern search of section 5 from given lines (for sigma and for the distance)."""
    rows = np.arange(q.shape[0])
    th = _angles_deg(np.stack([u_s, u_d], axis=1), nn)
    h = np.where(th <= top, _free_ranges(rays, scene, sensor, q, np.stack([u_s, u_d], axis=1)), 0.0)
    sig, dist, _, _ = line_floor(sensor, table, th[:, :1], h[:, :1])
    _, dist_d, _, _ = line_floor(sensor, table, th[:, 1:], h[:, 1:])
    s, e, t_d = sig, dist_d, th[:, 1]
    for level in range(refine):
        near = np.concatenate([_around(u_s, spacing / 2.0 ** (level + 1), 3),
                               _around(u_d, spacing / 2.0 ** (level + 1), 3)], axis=1)
        th2 = _angles_deg(near, nn)
        h2 = np.where(th2 <= top, _free_ranges(rays, scene, sensor, q, near), 0.0)
        s2, e2, bs2, bd2 = line_floor(sensor, table, th2, h2)
        better_s, better_d = s2 < s, e2 < e
        s, e = np.where(better_s, s2, s), np.where(better_d, e2, e)
        u_s = np.where(better_s[:, None], near[rows, bs2], u_s)
        u_d = np.where(better_d[:, None], near[rows, bd2], u_d)
        t_d = np.where(better_d, th2[rows, bd2], t_d)
    return s, e, u_s, u_d, t_d


def accuracy_floor(scene: Scene, sensor, points: np.ndarray, normals: np.ndarray, *, directions: int = 1024,
                   refine: int = 5, starts: int = 3, chunk_rays: int = 1 << 20) -> AccuracyFloor:
    """The accuracy floor of surface points among the scene's obstacles (equations 5 and 6).

    A point whose normal is free beyond the sensor's best stand-off takes both
    floors from its normal, with no search, where the sensor meets condition (7)
    of section 5 (as the NRCC sensor does); the others are searched over the
    cone's directions.

    Parameters
    ----------
    scene : Scene
        The part's tessellation and the objects around it (in the points' frame).
    sensor : Sensor
    points : (n, 3) float, mm
        Points on the part's surface.
    normals : (n, 3) float
        Their unit normals, pointing to the side to be seen.
    directions : int
        Fibonacci directions over the cone (section 5), besides the normal.
    refine : int
        Refinement levels (section 5): at each, the 3 x 3 directions about each
        point's best line so far (for sigma and for the distance), their spacing
        half the spiral's at the first level and halved at each; 0 for none.
    starts : int
        Pattern searches per point, from its best spiral lines (section 5).
    chunk_rays : int
        Rays per Embree call.

    Returns
    -------
    AccuracyFloor
    """
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    nrm = np.asarray(normals, dtype=float).reshape(-1, 3)
    if p.shape != nrm.shape:
        raise PlanningError(f"accuracy_floor: normals: expected {p.shape}, got {nrm.shape}")
    if refine < 0:
        raise PlanningError(f"accuracy_floor: refine: expected >= 0, got {refine}")
    top = cone_half_angle_deg(sensor)
    local, spacing = cone_directions(directions, top)
    table = incidence_table(sensor)
    rays = sightlines(scene, "embree")
    n = p.shape[0]
    sigma, dist, theta = np.full(n, np.inf), np.full(n, np.inf), np.full(n, np.nan)
    best_dir = np.full((n, 3), np.nan)
    step = spacing / 2.0 ** refine
    if starts < 1:
        raise PlanningError(f"accuracy_floor: starts: expected >= 1, got {starts}")
    per = max(1, chunk_rays // (local.shape[0] + 18 * refine * starts))
    # section 5, (7): a point whose normal is free beyond the best stand-off has both floors there
    search = np.arange(n)
    if n and normal_attains_floor(sensor, table):
        th0 = np.zeros((n, 1))  # the normal, at no angle
        h0 = np.concatenate([_free_ranges(rays, scene, sensor, p[lo:lo + chunk_rays], nrm[lo:lo + chunk_rays, None, :])
                             for lo in range(0, n, chunk_rays)])
        settled = h0[:, 0] > sensor.best_standoff_mm
        if settled.any():
            sigma[settled], dist[settled], _, _ = line_floor(sensor, table, th0[settled], h0[settled])
            theta[settled], best_dir[settled] = th0[settled, 0], nrm[settled]
        search = np.flatnonzero(~settled)
    for lo in range(0, search.size, per):
        sl = search[lo:lo + per]
        q, nn = p[sl], nrm[sl]
        a1, a2 = tangent_frames(nn)
        dirs = local[None, :, 0:1] * a1[:, None] + local[None, :, 1:2] * a2[:, None] + local[None, :, 2:3] * nn[:, None]
        th = _angles_deg(dirs, nn)
        th[:, 0] = 0.0  # the normal (the first direction), at no angle whatever the rounding of n . n
        h = _free_ranges(rays, scene, sensor, q, dirs)
        s, e, bs, bd = line_floor(sensor, table, th, h)
        rows = np.arange(q.shape[0])
        u_d, t_d = dirs[rows, bd], th[rows, bd]
        # a pattern search from each of the best few spiral lines: the free set can be a thin sliver
        # whose best part lies in another basin than the best spiral line's
        for u0_s, u0_d in _starts(sensor, table, th, h, dirs, starts, spacing):
            s0, e0, _, u0_d, t0 = _pattern(sensor, table, rays, scene, q, nn, top, spacing, refine, u0_s, u0_d)
            better_d = e0 < e
            s, e = np.minimum(s0, s), np.where(better_d, e0, e)
            u_d = np.where(better_d[:, None], u0_d, u_d)
            t_d = np.where(better_d, t0, t_d)
        sigma[sl], dist[sl] = s, e
        ok = np.isfinite(e)
        theta[sl] = np.where(ok, t_d, np.nan)
        best_dir[sl] = np.where(ok[:, None], u_d, np.nan)
    return AccuracyFloor(sigma, dist, theta, best_dir, math.degrees(step))


def floor_pose(sensor, point: np.ndarray, normal: np.ndarray, direction: np.ndarray, table=None) -> np.ndarray:
    """The pose that measures a point along a given sight line with the least incidence variance.

    The projection centre sits on the line at the sensor's best stand-off, the
    ray at the centre of the fan (the boresight ``b = -u``), and the travel axis
    is turned about the ray by the roll ``chi`` that attains ``g(theta)``
    (``formulations/accuracy_floor.md``, equations 1 to 3): with ``m`` the unit
    part of the normal across the ray, ``t = sin(chi) m + cos(chi) (b x m)``, so
    that ``nu_beta = n.t = sin(theta) sin(chi)`` and ``|nu_alpha| = sin(theta) cos(chi)``.

    Parameters
    ----------
    sensor : Sensor
    point, normal : (3,) float
        The point (mm) and its unit normal.
    direction : (3,) float
        Unit sight line from the point towards the sensor, within the cone of section 5.
    table : IncidenceTable, optional
        ``incidence_table(sensor)``, made here when not given.

    Returns
    -------
    (7,) float
        ``x, y, z`` mm, ``phi, theta, psi, gamma`` degrees.
    """
    p, n, u = (np.asarray(a, dtype=float).reshape(3) for a in (point, normal, direction))
    u = u / np.linalg.norm(u)
    table = table or incidence_table(sensor)
    b = -u
    across = n - np.dot(n, b) * b
    size = float(np.linalg.norm(across))
    theta = math.degrees(math.acos(float(np.clip(np.dot(n, u), -1.0, 1.0))))
    # along the normal any roll will do
    across = tangent_frames(b[None])[0][0] if size < 1e-12 else across / size
    chi = math.radians(float(np.interp(theta, table.theta_deg, table.chi_deg)))
    t = math.sin(chi) * across + math.cos(chi) * np.cross(b, across)
    frame = np.column_stack([t, np.cross(b, t), b])
    d = float(np.clip(sensor.best_standoff_mm, sensor.standoff_min_mm, sensor.standoff_max_mm))
    return poses_from_frames((p + d * u)[None], frame[None], sensor.fov_deg)[0]


def laser_plane(pose: np.ndarray) -> tuple[np.ndarray, float]:
    """The travel axis ``t`` (3,) of a pose and the offset ``t.c`` of its laser plane ``{p : t.p = t.c}``."""
    pose = np.asarray(pose, dtype=float)
    t = viewpoint_frames(pose[None, :6])[0][:, 0]
    return t, float(t @ pose[:3])


def seen_on_plane(sensor, pose: np.ndarray, points: np.ndarray, normals: np.ndarray, half_width_mm: float) -> np.ndarray:
    """(n,) which points a pose measures on its laser plane, sight lines left out.

    A point counts when it lies within ``half_width_mm`` of the plane, inside
    the fan and the depth of field, and within both incidence limits
    (``viewpoint_nlp.md`` equations 3 to 7).
    """
    m = measure(sensor, np.asarray(pose, dtype=float), points, normals, plane_tol_mm=float(half_width_mm))
    return m.in_view & (np.abs(m.alpha_deg) <= sensor.alpha_max_deg) & (np.abs(m.beta_deg) <= sensor.beta_max_deg)
