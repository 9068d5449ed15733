"""Plan one face: regions, passes, viewpoints placed by the viewpoint program,
accuracy estimate, refinement, and the regions that cannot be digitized.

The strategy is that of Prieto et al. (1999), sections 4.2 and 4.3:

1. rasterize the trimmed face (:mod:`scanplan.planning.bitmap`); split it into
   regions whose normals stay within a cone (a face that turns more than a
   sensor can follow is planned in pieces);
2. per region, choose the sweep direction and lay ``k`` parallel passes with
   stations ``b`` apart (:mod:`scanplan.planning.sweep`);
3. at each station, the laser line's targets are the points of the band on the
   plane through the station perpendicular to the travel direction (found on the
   exact surface by Newton's method); the viewpoint program places the sensor;
4. the accuracy of every bitmap cell is estimated: the sensor translates along
   its travel axis over its segment, so a cell is measured from the viewpoint's
   pose shifted along the travel axis into the cell's laser plane; the best
   variance over the viewpoints whose segment holds the cell is kept;
5. while the covered share of the region, or the share meeting the specified
   accuracy, is below the goal, the passes are split (one more parallel
   trajectory, the old ones as edges) or, where the failure is across the laser
   plane (beta), the station spacing is halved;
6. among obstacles (a scene), stations are cut free of occlusions and head
   collisions, cells count only where the laser reaches them, hidden cells get no
   pass, and extra stations are laid on the patches the passes leave
   (:mod:`scanplan.planning.occlusion`, ``formulations/occlusion_cuts.md`` 7a);
   after polishing (step 7), floor stations: on each patch of cells no viewpoint
   measures that a free sight line reaches (the accuracy floor's), a station
   started from the pose on that line, its laser plane turned by the roll the
   line needs (:func:`scanplan.planning.floor.floor_pose`);
7. polish: where cells are measured more than ``polish_slack`` above their
   accuracy floor (the least sigma any free sight line gives them,
   :mod:`scanplan.planning.floor`), stations are laid on each such patch, in
   round ``j`` one per piece of the patch cut into ``2^j`` (across the laser
   line or along the travel, whichever way the floor changes more; across the
   line where it changes the same both ways), each line's
   targets taken from its piece alone; the stations that measure some
   cells best are kept where they lower the region's mean sigma. A line that
   must see a deep wall from one pose sees its shallow part at a steeper angle
   than needed; half the line can be seen from a gentler one;
8. every cell takes the best variance any of the face's scanning moves gives it
   (a move laid for one region measures the cells of another that it reaches);
   what still fails is reported as uv regions with a reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import partial
from typing import NamedTuple

import numpy as np
from scipy import ndimage

from scanplan.formulations.occlusion_cuts import tilt_cut
from scanplan.formulations.viewpoint_data import Reach
from scanplan.formulations.viewpoint_nlp import ViewpointNLP
from scanplan.frames import viewpoint_frames
from scanplan.geometry.nurbs import surface_derivatives, surface_normals
from scanplan.planning.bitmap import FaceBitmap, face_bitmap
from scanplan.planning.options import PlanOptions
from scanplan.planning.sweep import RegionFrame, band_of, choose_sweep, make_passes, split_by_normals
from scanplan.planning.uncovered import UncoveredRegion, classify_cells, uncovered_regions
from scanplan.sensor import Sensor, measure

__all__ = ["PlannedViewpoint", "FacePlan", "plan_face", "scan_accuracy", "ScanAccuracy"]


@dataclass(frozen=True, eq=False)
class PlannedViewpoint:
    """A viewpoint of a face's plan.

    Attributes
    ----------
    pose : (7,) float
        ``x, y, z`` mm, ``phi, theta, psi, gamma`` degrees (z-y-z).
    face_id : int
    pass_key : tuple of int
        ``(region, band)`` of the pass within the face.
    station : int
        Index along the pass.
    travel_range_mm : (2,) float
        Travel coordinates (along the region's travel axis) of the segment it scans.
    objective_mm2 : float
    status : str
        Status of its viewpoint program.
    scan_offsets_mm : (2,) float
        Start and end of its scanning move along its own travel axis, relative to
        its position: the sensor scans from ``position + s0 t`` to ``position + s1 t``.
    cut_rounds : int
        Rounds of occlusion cuts its program took (0 without a scene).
    tilt_deg : float, degrees
        Tilt of the fallback that freed it (0 when not used).
    objective_free_mm2 : float, mm^2
        Objective of its program before any cut or tilt (equal to ``objective_mm2``
        without a scene): the difference is the accuracy given up for the detour.
    """

    pose: np.ndarray
    face_id: int
    pass_key: tuple[int, int]
    station: int
    travel_range_mm: np.ndarray
    objective_mm2: float
    status: str
    scan_offsets_mm: np.ndarray = field(default_factory=lambda: np.zeros(2))
    cut_rounds: int = 0
    tilt_deg: float = 0.0
    objective_free_mm2: float = float("nan")


@dataclass(frozen=True, eq=False)
class FacePlan:
    """The plan of one face and its predicted accuracy.

    Attributes
    ----------
    face_id : int
    viewpoints : tuple of PlannedViewpoint
        In pass order, stations in travel order.
    bitmap : FaceBitmap
    best_variance_mm2 : (n,) float
        Best modelled variance of each bitmap cell (inf where not measured).
    best_viewpoint : (n,) int
        Index into ``viewpoints`` of the viewpoint achieving it (-1 where none).
    reason : (n,) object
        Why a cell is not digitized to specification ("" where it is).
    uncovered : tuple of UncoveredRegion
    regions : int
        Regions the face was split into.
    region_frames : tuple of RegionFrame
    dropped_stations : int
        Stations left out: program infeasible, or (with a scene) head still
        colliding or every target hidden.
    """

    face_id: int
    viewpoints: tuple[PlannedViewpoint, ...]
    bitmap: FaceBitmap
    best_variance_mm2: np.ndarray
    best_viewpoint: np.ndarray
    reason: np.ndarray
    uncovered: tuple[UncoveredRegion, ...]
    regions: int
    region_frames: tuple[RegionFrame, ...] = field(default=())
    dropped_stations: int = 0

    @property
    def area_mm2(self) -> float:
        return float(self.bitmap.weights.sum())

    @property
    def sigma_mm(self) -> np.ndarray:
        return np.sqrt(self.best_variance_mm2)

    def share_meeting(self, sigma_spec_mm: float | None) -> float:
        """Share of the face's area measured (and within ``sigma_spec_mm`` if given)."""
        ok = np.isfinite(self.best_variance_mm2)
        if sigma_spec_mm is not None:
            ok &= self.best_variance_mm2 <= sigma_spec_mm**2 * (1 + 1e-9)
        w = self.bitmap.weights
        return float(w[ok].sum() / w.sum())

    def digitizable_share_meeting(self, sigma_spec_mm: float | None) -> float:
        """Share of the digitizable area (cells with no reason other than '') meeting the spec."""
        w = self.bitmap.weights
        ok = np.isfinite(self.best_variance_mm2)
        if sigma_spec_mm is not None:
            ok &= self.best_variance_mm2 <= sigma_spec_mm**2 * (1 + 1e-9)
        digitizable = np.isin(self.reason, ("", "not_covered")) | ok
        if w[digitizable].sum() == 0:
            return 1.0
        return float(w[ok & digitizable].sum() / w[digitizable].sum())


# ----------------------------------------------------------------------------- targets


def section_points(surface, domain, uv_seed: np.ndarray, e: np.ndarray, t: np.ndarray, s_values: np.ndarray, tau: float, iters: int = 12):
    """Points of a surface on the plane ``p.t = tau`` at sweep coordinates ``p.e = s``.

    Newton's method on ``F(u, v) = (S.e - s, S.t - tau)`` with Jacobian
    ``[[S_u.e, S_v.e], [S_u.t, S_v.t]]``, from the given seeds, clamped to the
    surface's domain.

    Returns
    -------
    uv : (k, 2) float
    points : (k, 3) float
    ok : (k,) bool
        Converged (residual below 1e-6 mm) and inside the trims.
    """
    u0, u1, v0, v1 = surface.domain
    uv = np.array(uv_seed, dtype=float)
    for _ in range(iters):
        d = surface_derivatives(surface, uv[:, 0], uv[:, 1], order=1)
        p, su, sv = d[:, 0, 0], d[:, 1, 0], d[:, 0, 1]
        f = np.stack([p @ e - s_values, p @ t - tau], axis=1)
        j = np.stack([np.stack([su @ e, sv @ e], axis=1), np.stack([su @ t, sv @ t], axis=1)], axis=1)
        det = j[:, 0, 0] * j[:, 1, 1] - j[:, 0, 1] * j[:, 1, 0]
        safe = np.abs(det) > 1e-14
        det = np.where(safe, det, 1.0)
        du = (j[:, 1, 1] * f[:, 0] - j[:, 0, 1] * f[:, 1]) / det
        dv = (-j[:, 1, 0] * f[:, 0] + j[:, 0, 0] * f[:, 1]) / det
        step = np.where(safe[:, None], np.stack([du, dv], axis=1), 0.0)
        # limit the step to a quarter of the domain
        lim = 0.25 * np.array([u1 - u0, v1 - v0])
        step = np.clip(step, -lim, lim)
        uv = uv - step
        uv[:, 0] = np.clip(uv[:, 0], u0, u1)
        uv[:, 1] = np.clip(uv[:, 1], v0, v1)
    d = surface_derivatives(surface, uv[:, 0], uv[:, 1], order=0)
    p = d[:, 0, 0]
    res = np.hypot(p @ e - s_values, p @ t - tau)
    ok = (res < 1e-6 * max(1.0, float(np.abs(p).max()))) & domain.contains(uv)
    return uv, p, ok


# ----------------------------------------------------------------------------- accuracy


class ScanAccuracy(NamedTuple):
    """What :func:`scan_accuracy` finds (fields in its Returns section)."""

    best_var: np.ndarray
    best_vp: np.ndarray
    nearest_beta: np.ndarray
    offsets: np.ndarray
    open_var: np.ndarray


def scan_accuracy(
    sensor: Sensor,
    poses: np.ndarray,
    travel_axes: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    *,
    scan_ranges: np.ndarray | None = None,
    members: list[np.ndarray] | None = None,
    visible: Callable[[np.ndarray, np.ndarray], np.ndarray] | None = None,
) -> ScanAccuracy:
    """Best variance and viewpoint per point for sensors scanning along their travel axes.

    Viewpoint ``i`` holds its orientation and moves along its travel axis ``t_i``
    over ``position + s t_i``, ``s`` in ``scan_ranges[i]``; a point ``p`` is measured
    from the position of that move nearest to its laser plane,
    ``c' = c + clip((p - c).t_i, s0, s1) t_i`` (equivalently, the point is shifted
    by ``-(c' - c)``), with the in-view and incidence tests of the sensor model.

    Parameters
    ----------
    poses : (v, 7) float
    travel_axes : (v, 3) float
    points, normals : (n, 3) float
    scan_ranges : (v, 2) float, mm, optional
        Unbounded when not given.
    members : list of (k_i,) int, optional
        Points each viewpoint may measure (all by default).
    visible : callable, optional
        ``visible(slid_poses (m, 7), points (m, 3)) -> (m,) bool``: whether the
        sensor at each slid pose sees the point (the scene's sight lines,
        :func:`scanplan.planning.occlusion.cells_visible`); every point visible
        when not given.

    Returns
    -------
    ScanAccuracy
        best_var : (n,) float
            Least modelled variance, ``inf`` where no viewpoint measures the point.
        best_vp : (n,) int
            Viewpoint achieving it, -1 where none.
        nearest_beta : (n,) float
            Least |beta| over the viewpoints that face the point within the depth of field.
        offsets : (v, 2) float, mm
            Extent along each viewpoint's travel axis of the points it measures.
        open_var : (n,) float
            ``best_var`` as if nothing blocked the sight lines (equal to it without ``visible``).
    """
    n = points.shape[0]
    best = np.full(n, np.inf)
    open_best = np.full(n, np.inf)
    best_vp = np.full(n, -1)
    nearest_beta = np.full(n, np.inf)
    offsets = np.zeros((len(poses), 2))
    everyone = np.arange(n)
    for i, pose in enumerate(poses):
        sel = members[i] if members is not None else everyone
        if sel.size == 0:
            continue
        c = pose[:3]
        ti = travel_axes[i]
        p = points[sel]
        along = (p - c) @ ti
        slide = along if scan_ranges is None else np.clip(along, scan_ranges[i, 0], scan_ranges[i, 1])
        meas = measure(sensor, pose, p - np.outer(slide, ti), normals[sel])
        ok = meas.in_view & (np.abs(meas.alpha_deg) <= sensor.alpha_max_deg) & (np.abs(meas.beta_deg) <= sensor.beta_max_deg)
        open_var = np.where(ok, meas.variance_mm2, np.inf)
        open_best[sel] = np.minimum(open_best[sel], open_var)
        if visible is not None and np.any(ok):
            idx = np.flatnonzero(ok)
            slid = np.tile(pose, (idx.size, 1))
            slid[:, :3] += slide[idx, None] * ti[None, :]
            ok[idx[~visible(slid, p[idx])]] = False
        var = np.where(ok, meas.variance_mm2, np.inf)
        if np.any(ok):
            offsets[i] = along[ok].min(), along[ok].max()
        better = var < best[sel]
        best[sel[better]] = var[better]
        best_vp[sel[better]] = i
        nearest_beta[sel] = np.minimum(nearest_beta[sel], np.abs(meas.beta_deg))
    return ScanAccuracy(best, best_vp, nearest_beta, offsets, open_best)


# ----------------------------------------------------------------------------- the face planner


class _NLPCache:
    """One viewpoint program per shape, built once and re-solved."""

    def __init__(self, sensor: Sensor, options: PlanOptions) -> None:
        self.sensor = sensor
        self.options = options
        self._nlp: ViewpointNLP | None = None

    @property
    def nlp(self) -> ViewpointNLP:
        if self._nlp is None:
            self._nlp = ViewpointNLP(self.sensor, self.options.n_targets, objective=self.options.objective, solver=self.options.solver)
        return self._nlp


def _line_targets(surface, domain, bitmap_uv, points, frame: RegionFrame, band_cells, tau_station: float, strip_mm: float, k_targets: int):
    """Targets of a station's laser line: points of the band on the station's plane."""
    s = points @ frame.e
    tau = points @ frame.t
    near = band_cells[np.abs(tau[band_cells] - tau_station) <= 0.75 * strip_mm]
    if near.size < 2:
        near = band_cells[np.argsort(np.abs(tau[band_cells] - tau_station))[: max(2, k_targets)]]
    s_lo, s_hi = s[near].min(), s[near].max()
    s_values = np.linspace(s_lo, s_hi, k_targets)
    # seeds: nearest cell in (s, tau)
    d2 = (s[near][None, :] - s_values[:, None]) ** 2 + (tau[near][None, :] - tau_station) ** 2
    seeds = bitmap_uv[near[np.argmin(d2, axis=1)]]
    uv, pts, ok = section_points(surface, domain, seeds, frame.e, frame.t, s_values, tau_station)
    if np.count_nonzero(ok) < 2:
        # fall back to the nearest cells themselves
        pick = near[np.argmin(d2, axis=1)]
        return bitmap_uv[pick], points[pick]
    idx = np.flatnonzero(ok)
    # fixed program shape: repeat found targets to fill k slots
    fill = idx[np.linspace(0, idx.size - 1, k_targets).round().astype(int)]
    return uv[fill], pts[fill]


def plan_face(face, sensor: Sensor, options: PlanOptions, reach: Reach | None = None, nlp_cache: _NLPCache | None = None,
              scene=None) -> FacePlan:
    """Plan one face (module docstring).

    Parameters
    ----------
    face : scanplan.cad.part.Face
    sensor : Sensor
    options : PlanOptions
    reach : Reach, optional
    nlp_cache : optional
        Shared viewpoint programs (built once per plan).
    scene : scanplan.visibility.scene.Scene, optional
        The part and the objects around it, in the face's frame: stations are cut
        free of occlusions and head collisions, scanning moves kept free, and cells
        count as measured only where the sight lines are free
        (:mod:`scanplan.planning.occlusion`).

    Returns
    -------
    FacePlan
    """
    cache = nlp_cache or _NLPCache(sensor, options)
    surface, domain = face.surface, face.domain
    spacing = options.bitmap_spacing_mm
    if spacing is None:
        spacing = _auto_spacing(surface, domain)
    bitmap = face_bitmap(surface, domain, spacing)
    n = bitmap.uv.shape[0]
    d_star = float(np.clip(sensor.best_standoff_mm, sensor.standoff_min_mm, sensor.standoff_max_mm))
    line_len = 2 * d_star * np.tan(np.radians(sensor.fov_deg) / 2)
    b0 = options.spacing_mm or options.profiles_per_viewpoint * sensor.scan_speed_mm_s / sensor.profile_rate_hz
    strip = max(spacing, 0.5)
    spec_var = None if options.accuracy_sigma_mm is None else options.accuracy_sigma_mm**2
    labels = split_by_normals(bitmap.normals, bitmap.weights, options.max_cone_deg)

    all_vps: list[PlannedViewpoint] = []
    best_var = np.full(n, np.inf)
    open_var = np.full(n, np.inf)
    best_vp = np.full(n, -1)
    frames: list[RegionFrame] = []
    dropped = 0
    visible = None
    hidden_all = np.zeros(n, dtype=bool)
    goal_met = np.zeros(n, dtype=bool)  # cells of regions that reached the coverage goal
    if scene is not None:
        from scanplan.formulations.accuracy_floor import incidence_table
        from scanplan.planning import occlusion
        from scanplan.planning.floor import floor_pose, laser_plane, seen_on_plane

        incidence = incidence_table(sensor)  # the floor stations' rolls
        visible = partial(occlusion.cells_visible, scene, sensor, face.id)
        # cells none of the normal and eight tilted sight lines reaches: no pass is laid for them
        hidden_all = occlusion.hidden_cells(scene, sensor, bitmap.points, bitmap.normals)
    # the accuracy floor: polishing's yardstick and, among obstacles, the free lines of step 6's floor stations
    floor_sigma, floor_line = _floor(sensor, scene, bitmap) if options.polish_rounds or scene is not None else (None, None)
    stations: dict[bytes, tuple] = {}  # a station's solved viewpoint, by its targets and start (rounds revisit stations)

    def station(cells, pts, frame, band_cells, tau_st, pass_key, si, travel_range, init=None, lean=None):
        """The viewpoint of one station, or None where it is dropped (solved once per set of targets and start).

        ``init`` starts the program (the normal-offset pose by default). A floor station (``init`` given)
        is also dropped where it sees none of its targets; ``lean`` (a direction and an angle, degrees)
        holds it tilted so far towards the direction (equation 7 of ``occlusion_cuts.md``), with no fallback."""
        uv_t, p_t = _line_targets(surface, domain, bitmap.uv[cells], pts, frame, band_cells, tau_st, strip, options.n_targets)
        n_t = surface_normals(surface, uv_t[:, 0], uv_t[:, 1])
        key = p_t.tobytes() + n_t.tobytes() + (b"" if init is None else np.asarray(init, dtype=float).tobytes())
        key += b"" if lean is None else np.r_[lean[0], lean[1]].tobytes()
        if key not in stations:
            if scene is None:
                sol = cache.nlp.solve(p_t, n_t, reach=reach, init=init)
                stations[key] = (sol, sol.optimal, sol.objective, 0, 0.0)
            else:
                held = {} if lean is None else {"held": [tilt_cut(p_t, lean[0], lean[1], d_star)], "fallback_share": 1.0}
                placed = occlusion.place_station(cache.nlp, sensor, scene, surface, uv_t, p_t, n_t, reach,
                                                 cut_rounds=options.cut_rounds, clearance_mm=options.clearance_mm,
                                                 init=init, **held)
                blind = init is not None and placed.report.blocked.size == p_t.shape[0]
                stations[key] = (placed.solution, placed.kept and not blind, placed.report.objective_first_mm2,
                                 placed.report.rounds, placed.report.tilt_deg)
        sol, kept, first, rounds, tilt = stations[key]
        if not kept:
            return None
        return PlannedViewpoint(
            pose=np.asarray(sol.pose, dtype=float),
            face_id=face.id,
            pass_key=pass_key,
            station=si,
            travel_range_mm=np.asarray(travel_range, dtype=float),
            objective_mm2=float(sol.objective),
            status=sol.status,
            cut_rounds=int(rounds),
            tilt_deg=float(tilt),
            objective_free_mm2=float(first),
        )

    def estimate(vps, pts, nrm, w, tau):
        """Accuracy of the region's cells from the viewpoints' scanning moves, and the moves' extents."""
        members = [np.flatnonzero((tau >= vp.travel_range_mm[0]) & (tau <= vp.travel_range_mm[1])) for vp in vps]
        poses = np.array([vp.pose for vp in vps]).reshape(-1, 7)
        axes = viewpoint_frames(poses)[:, :, 0] if len(vps) else np.zeros((0, 3))
        acc = scan_accuracy(sensor, poses, axes, pts, nrm, members=members, visible=visible)
        # the cells stand for squares about one spacing wide: scan half a cell beyond the outer centres
        half_cell = 0.5 * float(np.sqrt(np.median(w)))
        ranges = acc.offsets + [-half_cell, half_cell]
        if scene is not None and len(vps):
            free = np.array([occlusion.free_scan_range(scene, sensor, poses[i], axes[i], ranges[i]) for i in range(len(vps))])
            if not np.allclose(free, ranges):
                acc = scan_accuracy(sensor, poses, axes, pts, nrm, members=members, visible=visible, scan_ranges=free)
                ranges = np.clip(acc.offsets + [-half_cell, half_cell], free[:, :1], free[:, 1:])
        return acc, [replace(vp, scan_offsets_mm=ranges[i]) for i, vp in enumerate(vps)]

    def failing(var, hidden):
        fail = ~np.isfinite(var)
        if spec_var is not None:
            fail |= var > spec_var * (1 + 1e-9)
        return fail & ~hidden

    def best_somewhere(vps, added, pts, nrm, w, tau):
        """The region's estimate with those of the added stations that measure some cell best, and the
        viewpoints; None where none does (or none was added)."""
        if not added:
            return None
        trial, _ = estimate(list(vps) + added, pts, nrm, w, tau)
        used = set(np.unique(trial.best_vp[trial.best_vp >= len(vps)]).tolist())
        keep = [a for i, a in enumerate(added) if len(vps) + i in used]
        return estimate(list(vps) + keep, pts, nrm, w, tau) if keep else None

    def floor_stations(region, cells, pts, nrm, w, tau, vps, acc):
        """Stations on the free lines of the cells no viewpoint measures (step 6, floor stations).

        Per patch of such cells that the accuracy floor sees, largest first: the program starts from
        the pose on the floor's line of the cell nearest the patch's centroid (its roll that of the
        line's least incidence variance), its targets on that pose's laser plane. The stations that
        measure cells nothing measured before are kept, round after round."""
        band = max((vp.pass_key[1] for vp in vps), default=-1)
        for _round in range(options.gap_rounds):
            unmeasured = np.ones(cells.size, dtype=bool) if acc is None else ~np.isfinite(acc.best_var)
            added = []
            for patch in _patches(bitmap, cells, unmeasured & np.isfinite(floor_sigma[cells]), w)[: options.gap_stations]:
                centre = np.average(pts[patch], axis=0, weights=w[patch])
                c = patch[int(np.argmin(np.linalg.norm(pts[patch] - centre, axis=1)))]
                line_u, n_c = floor_line[cells[c]], nrm[c]
                init = floor_pose(sensor, pts[c], n_c, line_u, incidence)
                # the line of targets: where the pose's laser plane cuts the patch, one fan wide about the cell
                t_pose, offset = laser_plane(init)
                e_line = np.cross(n_c, t_pose)
                line = RegionFrame(n_c, e_line / np.linalg.norm(e_line), t_pose, 0.0, np.zeros((0, 3)))
                along = np.abs((pts[patch] - pts[c]) @ line.e) <= 0.5 * line_len
                band += 1
                lo, hi = float(tau[patch].min()), float(tau[patch].max())
                travel = [lo - 0.5 * strip, hi + 0.5 * strip]
                vp = station(cells, pts, line, patch[along], offset, (region, band), 0, travel, init=init)
                if vp is None:
                    # the targets the pose sees (on a curved patch the line turns beyond the limits), the program
                    # held leaning as far as the line, less 3 degrees: its pull towards the normal loses the line
                    seen = patch[along][seen_on_plane(sensor, init, pts[patch[along]], nrm[patch[along]], 0.75 * strip)]
                    lateral = line_u - (line_u @ n_c) * n_c
                    if seen.size >= 2 and np.linalg.norm(lateral) > 1e-9:
                        theta = float(np.degrees(np.arccos(np.clip(line_u @ n_c, -1.0, 1.0))))
                        lean = (lateral / np.linalg.norm(lateral), max(theta - 3.0, 0.0))
                        vp = station(cells, pts, line, seen, offset, (region, band), 0, travel, init=init, lean=lean)
                if vp is not None:
                    added.append(vp)
            got = best_somewhere(vps, added, pts, nrm, w, tau)
            if got is None:
                break
            trial, trial_vps = got
            if not np.any(np.isfinite(trial.best_var) & unmeasured):
                break
            vps, acc = trial_vps, trial
        return vps, acc

    def keep_region(cells, vps, acc, met):
        """Gather a region's viewpoints and its cells' accuracy into the face's."""
        goal_met[cells] = met
        offset = len(all_vps)
        all_vps.extend(vps)
        best_var[cells] = acc.best_var
        open_var[cells] = acc.open_var
        best_vp[cells] = np.where(acc.best_vp >= 0, acc.best_vp + offset, -1)

    for region in range(labels.max() + 1):
        cells = np.flatnonzero(labels == region)
        pts, nrm, w = bitmap.points[cells], bitmap.normals[cells], bitmap.weights[cells]
        hidden = hidden_all[cells]
        frame = choose_sweep(pts, nrm, w, strip, options.n_dirs)
        frames.append(frame)
        if np.all(hidden):
            if scene is not None:  # no pass: the floor stations alone
                vps, acc = floor_stations(region, cells, pts, nrm, w, pts @ frame.t, [], None)
                if acc is not None:
                    keep_region(cells, vps, acc, False)
            continue
        s = pts @ frame.e
        tau = pts @ frame.t
        _, s_lo, s_hi = band_of(s, tau, strip, 1)
        width = float(np.max(s_hi - s_lo))
        k = max(1, int(np.ceil(width / (0.9 * line_len))))
        b = b0
        b_min = max(0.5, b0 / 64)
        best_round = None
        stall = 0
        for _round in range(options.max_rounds):
            passes = make_passes(pts, w, frame, k, b, strip)
            vps: list[PlannedViewpoint] = []
            infeasible = 0
            for ps in passes:
                for si, tau_st in enumerate(ps.station_tau):
                    vp = station(cells, pts, frame, ps.cells, tau_st, (region, ps.band), si,
                                 [ps.segment_edges[si], ps.segment_edges[si + 1]])
                    if vp is None:
                        infeasible += 1
                    else:
                        vps.append(vp)
            acc, vps = estimate(vps, pts, nrm, w, tau)
            var, near_beta = acc.best_var, acc.nearest_beta
            fail = failing(var, hidden)
            fail_share = float(w[fail].sum() / w[~hidden].sum())
            if best_round is None or fail_share < best_round[0] - 1e-12:
                best_round = (fail_share, vps, acc, infeasible)
                stall = 0
            else:
                stall += 1
            if fail_share <= 1 - options.coverage_goal or stall >= 2:
                break
            beta_limited = np.count_nonzero(fail & (near_beta > sensor.beta_max_deg)) > 0.5 * np.count_nonzero(fail)
            # the longest segment scanned from one station: halving the spacing must split it
            longest = max(float(np.diff(ps.segment_edges).max()) for ps in passes)
            if beta_limited and b > b_min:
                b = max(min(b, longest) / 2, b_min)
            elif k < options.max_passes:
                k += 1
            elif b > b_min:
                b = max(min(b, longest) / 2, b_min)
            else:
                break
        fail_share, vps, acc, n_dropped = best_round
        if scene is not None and fail_share > 1 - options.coverage_goal:
            # among obstacles the passes leave gaps: a station on each patch of cells still failing
            band = max((vp.pass_key[1] for vp in vps), default=-1)  # extra stations: one trajectory each, after the passes
            for _gap in range(options.gap_rounds):
                fail = failing(acc.best_var, hidden)
                patches = _patches(bitmap, cells, fail, w)
                added = []
                for patch in patches[: options.gap_stations]:
                    band += 1
                    lo, hi = float(tau[patch].min()), float(tau[patch].max())
                    vp = station(cells, pts, frame, patch, float(np.median(tau[patch])), (region, band), 0,
                                 [lo - 0.5 * strip, hi + 0.5 * strip])
                    if vp is None:
                        n_dropped += 1
                    else:
                        added.append(vp)
                if not added:
                    break
                trial, trial_vps = estimate(list(vps) + added, pts, nrm, w, tau)
                trial_share = float(w[failing(trial.best_var, hidden)].sum() / w[~hidden].sum())
                if trial_share >= fail_share - 1e-12:
                    break
                fail_share, vps, acc = trial_share, trial_vps, trial
        if floor_sigma is not None and vps:
            band = max((vp.pass_key[1] for vp in vps), default=-1)
            for _polish in range(options.polish_rounds):
                above = np.isfinite(acc.best_var) & ~hidden
                above &= np.sqrt(np.where(above, acc.best_var, 0.0)) > (1 + options.polish_slack) * floor_sigma[cells]
                added = []
                for patch in _patches(bitmap, cells, above, w)[: options.gap_stations]:
                    # round j splits the patch into 2^j pieces, across the line or along the travel, whichever way
                    # its floor changes more: a wall's shallow half need not be seen as steeply as its deep half
                    axis = _floor_axis(s[patch], tau[patch], floor_sigma[cells[patch]])
                    for piece in _split_along(axis, 2**_polish, strip):
                        sub = patch[piece]
                        band += 1
                        lo, hi = float(tau[sub].min()), float(tau[sub].max())
                        vp = station(cells, pts, frame, sub, float(np.median(tau[sub])), (region, band), 0,
                                     [lo - 0.5 * strip, hi + 0.5 * strip])
                        if vp is not None:
                            added.append(vp)
                got = best_somewhere(vps, added, pts, nrm, w, tau)
                if got is None:
                    continue
                trial, trial_vps = got
                trial_share = float(w[failing(trial.best_var, hidden)].sum() / w[~hidden].sum())
                if trial_share > fail_share + 1e-12 or _mean_sigma(trial.best_var, w, acc.best_var) >= _mean_sigma(acc.best_var, w) * (1 - 1e-3):
                    continue
                fail_share, vps, acc = trial_share, trial_vps, trial
        if scene is not None:
            vps, acc = floor_stations(region, cells, pts, nrm, w, tau, vps, acc)
        keep_region(cells, vps, acc, fail_share <= 1 - options.coverage_goal)
        dropped += n_dropped

    if all_vps:
        # a scanning move measures every cell of the face it reaches, whichever region it was laid for
        poses = np.array([vp.pose for vp in all_vps])
        ranges = np.array([vp.scan_offsets_mm for vp in all_vps], dtype=float)
        whole = scan_accuracy(sensor, poses, viewpoint_frames(poses)[:, :, 0], bitmap.points, bitmap.normals,
                              scan_ranges=ranges, visible=visible)
        better = whole.best_var < best_var
        best_var[better], best_vp[better] = whole.best_var[better], whole.best_vp[better]
        open_var = np.minimum(open_var, whole.open_var)

    # occluded for want of a free line: the quick test's hidden cells where the floor finds none either
    hidden_any = hidden_all & ~np.isfinite(floor_sigma) if scene is not None else hidden_all
    reason = classify_cells(sensor, options, bitmap, best_var, reach, open_var=open_var, scene=scene, hidden=hidden_any,
                       goal_met=goal_met)
    uncovered = uncovered_regions(face.id, bitmap, reason)
    return FacePlan(
        face_id=face.id,
        viewpoints=tuple(all_vps),
        bitmap=bitmap,
        best_variance_mm2=best_var,
        best_viewpoint=best_vp,
        reason=reason,
        uncovered=uncovered,
        regions=int(labels.max() + 1),
        region_frames=tuple(frames),
        dropped_stations=dropped,
    )


def _floor(sensor: Sensor, scene, bitmap: FaceBitmap) -> tuple[np.ndarray, np.ndarray]:
    """The accuracy floor's sigma (n,) of the bitmap's cells and the sight line (n, 3) attaining it.

    ``formulations/accuracy_floor.md`` (5); ``inf`` and ``nan`` where no line is
    free. Without a scene nothing is in the way and every cell's floor is the
    sensor's optimum, at its best stand-off along the normal."""
    if scene is None:
        a2, a1, a0 = sensor.var_d
        d = float(np.clip(sensor.best_standoff_mm, sensor.standoff_min_mm, sensor.standoff_max_mm))
        best = (a2 * d + a1) * d + a0 + sensor.var_alpha[0] + sensor.var_beta[0]
        return np.full(bitmap.uv.shape[0], float(np.sqrt(best))), bitmap.normals.copy()
    from scanplan.planning.floor import accuracy_floor

    floor = accuracy_floor(scene, sensor, bitmap.points, bitmap.normals)
    return floor.sigma_mm, floor.direction


def _floor_axis(s: np.ndarray, tau: np.ndarray, floor: np.ndarray) -> np.ndarray:
    """The coordinate (``s`` along the laser line or ``tau`` along the travel, mm) along which the floor changes more.

    Judged by the difference of the floor's mean between the two halves of each; ``s`` where they are
    equal, as where the floor is the same over the patch (every cell's normal free: the sensor's optimum)."""
    def spread(x):
        lower = x <= np.median(x)
        if lower.all() or not lower.any():
            return 0.0
        return abs(float(floor[lower].mean() - floor[~lower].mean()))

    ok = np.isfinite(floor)
    if ok.sum() < 2:
        return s
    f = np.where(ok, floor, np.nan)
    floor = np.where(ok, f, np.nanmean(f))
    return s if spread(s) >= spread(tau) else tau


def _split_along(s: np.ndarray, pieces: int, strip: float) -> list[np.ndarray]:
    """Indices of ``s`` (positions along the laser line, mm) in ``pieces`` equal intervals, the empty ones left out.

    Intervals narrower than two strips are not made: a piece must hold a line of targets."""
    lo, hi = float(s.min()), float(s.max())
    pieces = max(1, min(int(pieces), int((hi - lo) // (2 * strip)) or 1))
    edges = np.linspace(lo, hi, pieces + 1)
    which = np.clip(np.searchsorted(edges, s, side="right") - 1, 0, pieces - 1)
    return [np.flatnonzero(which == k) for k in range(pieces) if np.any(which == k)]


def _mean_sigma(var: np.ndarray, w: np.ndarray, on: np.ndarray | None = None) -> float:
    """Area-weighted mean sigma over the measured cells (those measured in ``on`` if given; inf where none is)."""
    ok = np.isfinite(var) & (np.isfinite(on) if on is not None else True)
    return float(np.average(np.sqrt(var[ok]), weights=w[ok])) if ok.any() and w[ok].sum() > 0 else float("inf")


def _patches(bitmap: FaceBitmap, cells: np.ndarray, fail: np.ndarray, w: np.ndarray) -> list[np.ndarray]:
    """Connected patches (in the face's bitmap grid) of a region's failing cells, largest area first.

    Returns region-local cell indices."""
    if not np.any(fail):
        return []
    mask = np.zeros(bitmap.uv.shape[0], dtype=bool)
    mask[cells[fail]] = True
    labels, count = ndimage.label(bitmap.grid(mask, fill=False))
    cell_label = labels[bitmap.cells[cells, 0], bitmap.cells[cells, 1]]
    patches = [np.flatnonzero(fail & (cell_label == lab)) for lab in range(1, count + 1)]
    patches = [p for p in patches if p.size]
    return sorted(patches, key=lambda p: (-float(w[p].sum()), int(p[0])))


def _auto_spacing(surface, domain) -> float:
    """Bitmap spacing ``clip(sqrt(area / 4000), 0.5, 4)`` mm from a coarse area estimate."""
    coarse = face_bitmap(surface, domain, 1e9, max_cells=4096)
    area = float(coarse.weights.sum())
    fine = face_bitmap(surface, domain, max(np.sqrt(area / 1024), 1e-6), max_cells=4096)
    area = float(fine.weights.sum())
    return float(np.clip(np.sqrt(max(area, 1e-9) / 4000.0), 0.5, 4.0))
