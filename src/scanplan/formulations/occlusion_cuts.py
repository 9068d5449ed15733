"""Cutting constraints from occlusion and collision witnesses, and the cut loop.

The mathematics is in ``formulations/occlusion_cuts.md``; equation numbers below
refer to it, and equations (20), (21) to ``formulations/viewpoint_nlp.md``.

A solved viewpoint is checked in the scene (:func:`scanplan.visibility.sightlines.check_view`).
Each blocked sight segment becomes a clearance cut: a probe finds the least
rotation of the segment about its target that frees it (equation 2), FCL gives
the nearest point of the scene to that freed segment (the witness), and the
sight line must pass the witness by a margin on the side the freed segment
passes it (equation 3; :class:`DetectorClearanceCut` for a detector's return
segment, equation 4). A head that meets an object becomes a separating-plane cut
on the projection centre (equations 5, 6). :func:`free_viewpoint` adds the cuts,
solves again and repeats; when cuts do not free the view it tilts the viewpoint
away from the normal by increasing angles (equation 7), the paper's move.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np

from scanplan.errors import PlanningError
from scanplan.formulations.accuracy_floor import cone_half_angle_deg
from scanplan.formulations.viewpoint_data import (
    Cut,
    HalfSpaceCut,
    PointClearanceCut,
    Reach,
    Solution,
    _positive,
    _vec3,
)
from scanplan.formulations.viewpoint_nlp import ViewpointNLP, normal_offset_pose
from scanplan.frames import poses_from_frames, viewpoint_frames
from scanplan.visibility.scene import Scene, head_boxes
from scanplan.visibility.sightlines import ViewCheck, check_view, sight_segments, sightlines

__all__ = [
    "DetectorClearanceCut",
    "escape_direction",
    "escape_directions",
    "sight_cut",
    "separating_plane",
    "head_cut",
    "tilt_cut",
    "derive_cuts",
    "FreeReport",
    "free_viewpoint",
]

_CUBE = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)


def _basis(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing each unit ``u`` (..., 3) to an orthonormal basis (the axis least along ``u`` crossed in)."""
    helper = np.eye(3)[np.argmin(np.abs(u), axis=-1)]
    e1 = np.cross(u, helper)
    e1 /= np.linalg.norm(e1, axis=-1, keepdims=True)
    return e1, np.cross(u, e1)


# ----------------------------------------------------------------------------- the detector's cut


@dataclass(frozen=True, eq=False)
class DetectorClearanceCut:
    """Keep the detector's return line to a target ``margin_mm`` beyond a witness (equation 4).

    The sided clearance (21b) of ``viewpoint_nlp.md`` written for the line from the
    target ``q`` to the detector ``D = c + R d``, ``d`` the detector offset in the
    sensor frame.

    Parameters
    ----------
    witness : (3,) float, mm
    target_index : int
    margin_mm : float, mm, > 0
    side : (3,) float
        Direction the line must pass the witness on (normalised here).
    detector_offset_mm : (3,) float, mm
        ``d`` along ``t, s, b``.
    """

    witness: np.ndarray
    target_index: int
    margin_mm: float
    side: np.ndarray
    detector_offset_mm: np.ndarray

    kind: ClassVar[str] = "detector_clearance"
    n_params: ClassVar[int] = 13

    def __post_init__(self) -> None:
        object.__setattr__(self, "witness", _vec3("DetectorClearanceCut.witness", self.witness, finite=True))
        if isinstance(self.target_index, bool) or not isinstance(self.target_index, (int, np.integer)):
            raise PlanningError(f"DetectorClearanceCut.target_index: expected an integer, got {self.target_index!r}")
        object.__setattr__(self, "target_index", int(self.target_index))
        object.__setattr__(self, "margin_mm", _positive("DetectorClearanceCut.margin_mm", self.margin_mm))
        object.__setattr__(self, "side", _vec3("DetectorClearanceCut.side", self.side, unit=True))
        object.__setattr__(self, "detector_offset_mm",
                           _vec3("DetectorClearanceCut.detector_offset_mm", self.detector_offset_mm, finite=True))

    def _target(self, targets: np.ndarray) -> np.ndarray:
        if not -targets.shape[0] <= self.target_index < targets.shape[0]:
            raise PlanningError(f"DetectorClearanceCut.target_index: expected an index below {targets.shape[0]}, "
                                f"got {self.target_index}")
        return targets[self.target_index]

    def params(self, targets: np.ndarray) -> np.ndarray:
        # witness (3), target (3), side (3), margin, detector offset (3)
        return np.array([*self.witness, *self._target(targets), *self.side, self.margin_mm, *self.detector_offset_mm])

    @staticmethod
    def neutral_params(scale_mm: float) -> np.ndarray:
        # side 0 and margin -L: the value is 1 for every pose
        out = np.zeros(13)
        out[9] = -scale_mm
        return out

    @staticmethod
    def constraint(center, frame, params, scale_mm: float):
        t, s, b = frame
        det = tuple(center[i] + params[10] * t[i] + params[11] * s[i] + params[12] * b[i] for i in range(3))
        wd = tuple(params[i] - det[i] for i in range(3))
        qd = tuple(params[3 + i] - det[i] for i in range(3))
        qq = qd[0] * qd[0] + qd[1] * qd[1] + qd[2] * qd[2]
        lam = (wd[0] * qd[0] + wd[1] * qd[1] + wd[2] * qd[2]) / (qq + 1e-9 * scale_mm**2)
        gap = tuple(lam * qd[i] - wd[i] for i in range(3))
        return (params[6] * gap[0] + params[7] * gap[1] + params[8] * gap[2] - params[9]) / scale_mm

    def violation_mm(self, center: np.ndarray, frame: np.ndarray, targets: np.ndarray) -> float:
        det = center + frame @ self.detector_offset_mm
        line = self._target(targets) - det
        lam = float(np.dot(self.witness - det, line) / np.dot(line, line))
        return max(self.margin_mm - float(np.dot(self.side, det + lam * line - self.witness)), 0.0)


# ----------------------------------------------------------------------------- sight cuts


def escape_directions(scene: Scene, targets: np.ndarray, sources: np.ndarray, normals: np.ndarray, *,
                      max_incidence_deg: float, exclude_tol_mm: float, step_deg: float = 2.0,
                      azimuths: int = 12, backend: str = "embree") -> tuple[np.ndarray, np.ndarray]:
    """The least rotation of each of a set of blocked sight segments about its target that frees it (equation 2).

    The segments are probed together: one query of the backend per step of the
    probe for all of them.

    Parameters
    ----------
    scene : Scene
    targets : (m, 3) float, mm
        The targets ``q``.
    sources : (m, 3) or (3,) float, mm
        The sensor points ``S`` (projection centre or detector).
    normals : (m, 3) float
        The targets' unit normals.
    max_incidence_deg : float, degrees
        Directions farther than this from the normal are not tried.
    exclude_tol_mm : float, mm
    step_deg : float, degrees
        Angular step of the probe.
    azimuths : int
        Directions tried around each segment.
    backend : {"embree", "fcl"}

    Returns
    -------
    directions : (m, 3) float
        The freed unit directions from ``q``; ``nan`` where no probed direction
        within the incidence limit is free.
    angles_deg : (m,) float, degrees
        Their angles from the blocked ones (each azimuth's first free step refined
        by six bisections, the least over the azimuths); ``nan`` where none.
    """
    q = np.asarray(targets, dtype=float).reshape(-1, 3)
    m = q.shape[0]
    found_dir, found_deg = np.full((m, 3), np.nan), np.full(m, np.nan)
    if m == 0:
        return found_dir, found_deg
    nrm = np.broadcast_to(np.asarray(normals, dtype=float), q.shape)
    d = np.broadcast_to(np.asarray(sources, dtype=float), q.shape) - q
    length = np.linalg.norm(d, axis=1)
    u = d / length[:, None]
    e1, e2 = _basis(u)
    theta = np.radians(np.arange(1, int(90.0 / step_deg) + 1) * step_deg)
    phi = 2 * np.pi * np.arange(azimuths) / azimuths
    lateral = np.cos(phi)[None, :, None] * e1[:, None, :] + np.sin(phi)[None, :, None] * e2[:, None, :]  # (m, a, 3)
    dirs = (np.cos(theta)[None, None, :, None] * u[:, None, None, :]
            + np.sin(theta)[None, None, :, None] * lateral[:, :, None, :])  # (m, a, j, 3)
    sight = sightlines(scene, backend)
    cos_limit = math.cos(math.radians(max_incidence_deg))

    def free(owner: np.ndarray, directions: np.ndarray) -> np.ndarray:
        """(r,) whether each direction (r, 3) from target ``owner`` (r,) is free and within the limit."""
        starts, ends = sight_segments(q[owner] + length[owner, None] * directions, q[owner], exclude_tol_mm)
        inside = np.einsum("rk,rk->r", directions, nrm[owner]) >= cos_limit
        return ~sight.blocked(starts, ends) & inside

    shape = dirs.shape[:3]
    ok = free(np.repeat(np.arange(m), shape[1] * shape[2]), dirs.reshape(-1, 3)).reshape(shape)
    tgt, az = np.nonzero(ok.any(axis=2))  # by target, then azimuth
    if tgt.size == 0:
        return found_dir, found_deg
    # bisect each azimuth's first free angle against the angle before it (blocked, or 0)
    first = ok[tgt, az].argmax(axis=1)
    hi = theta[first]
    lo = np.where(first > 0, theta[np.maximum(first - 1, 0)], 0.0)
    lat, ut = lateral[tgt, az], u[tgt]
    for _ in range(6):
        mid = 0.5 * (lo + hi)
        good = free(tgt, np.cos(mid)[:, None] * ut + np.sin(mid)[:, None] * lat)
        hi = np.where(good, mid, hi)
        lo = np.where(good, lo, mid)
    # per target, the least angle (the first azimuth among equal ones: the sort is stable)
    by = np.lexsort((hi, tgt))
    pick = by[np.r_[True, tgt[by][1:] != tgt[by][:-1]]]
    found_dir[tgt[pick]] = np.cos(hi[pick])[:, None] * ut[pick] + np.sin(hi[pick])[:, None] * lat[pick]
    found_deg[tgt[pick]] = np.degrees(hi[pick])
    return found_dir, found_deg


def escape_direction(scene: Scene, target: np.ndarray, source: np.ndarray, normal: np.ndarray, *,
                     max_incidence_deg: float, exclude_tol_mm: float, step_deg: float = 2.0,
                     azimuths: int = 12, backend: str = "embree") -> tuple[np.ndarray, float] | None:
    """The least rotation of one blocked sight segment about its target that frees it (equation 2).

    :func:`escape_directions` for one target ``q`` (3,), sensor point ``S`` (3,)
    and normal (3,).

    Returns
    -------
    (direction (3,), angle_deg) or None
        None when no probed direction within the incidence limit is free.
    """
    dirs, deg = escape_directions(scene, np.asarray(target, dtype=float)[None, :], source,
                                  np.asarray(normal, dtype=float)[None, :], max_incidence_deg=max_incidence_deg,
                                  exclude_tol_mm=exclude_tol_mm, step_deg=step_deg, azimuths=azimuths,
                                  backend=backend)
    if not np.isfinite(deg[0]):
        return None
    return dirs[0], float(deg[0])


def sight_cut(scene: Scene, target_index: int, target: np.ndarray, source: np.ndarray, direction: np.ndarray,
              margin_mm: float, *, exclude_tol_mm: float, detector_offset_mm: np.ndarray | None = None) -> Cut:
    """A clearance cut for one blocked sight segment (equation 3).

    The witness is the point of the scene nearest (FCL distance) to the freed
    segment along ``direction`` (from :func:`escape_direction`), that segment
    started half-way to the first obstacle so that the target's own face near it
    does not count; the side is the direction from the witness to the segment,
    made perpendicular to the current line.

    Returns
    -------
    PointClearanceCut, or DetectorClearanceCut when ``detector_offset_mm`` is given
    """
    q = np.asarray(target, dtype=float)
    src = np.asarray(source, dtype=float)
    direction = np.asarray(direction, dtype=float)
    length = float(np.linalg.norm(src - q))
    u = (src - q) / length
    fcl = sightlines(scene, "fcl")
    start, end = sight_segments(src, q, exclude_tol_mm)
    hit = fcl.hits(start, end)
    first = float(hit.distance_mm[0]) if hit.blocked[0] else length
    lead = max(0.5 * first, exclude_tol_mm)
    near = fcl.nearest((q + lead * direction)[None, :], (q + length * direction)[None, :])
    witness, on_seg = near.on_scene[0], near.on_segment[0]
    if not np.all(np.isfinite(witness)):  # the freed segment touches: use its own point
        witness = on_seg = q + lead * direction
    side = on_seg - witness
    side = side - np.dot(side, u) * u
    if np.linalg.norm(side) < 1e-9:
        side = direction - np.dot(direction, u) * u
    if detector_offset_mm is None:
        return PointClearanceCut(witness, target_index, margin_mm, side=side)
    return DetectorClearanceCut(witness, target_index, margin_mm, side, detector_offset_mm)


# ----------------------------------------------------------------------------- head cuts


def separating_plane(corners: np.ndarray, points: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, float]:
    """The direction that separates a box from obstacle points with the least shift (equation 5).

    Parameters
    ----------
    corners : (8, 3) float, mm
        The box's corners.
    points : (k, 3) float, mm
        Points whose hull holds the obstacle.
    normals : (j, 3) float
        Candidate directions besides the box's axes and the centre-to-centre direction.

    Returns
    -------
    h : (3,) float
        Unit direction; the box is free of the hull once moved by ``shift`` along ``h``.
    shift : float, mm
        ``max_p h.p - min_corner h.x`` (<= 0 when the plane already separates them).
    """
    centre = corners.mean(axis=0)
    axes = corners[[4, 2, 1]] - corners[0]  # the box's three edge directions
    axes = axes / np.linalg.norm(axes, axis=1, keepdims=True)
    towards = centre - points.mean(axis=0)
    cand = [np.vstack([axes, -axes]), np.asarray(normals, dtype=float).reshape(-1, 3)]
    if np.linalg.norm(towards) > 0:
        cand.append((towards / np.linalg.norm(towards))[None, :])
    h = np.vstack(cand)
    h = h[np.linalg.norm(h, axis=1) > 0]
    h = h / np.linalg.norm(h, axis=1, keepdims=True)
    shift = (points @ h.T).max(axis=0) - (corners @ h.T).min(axis=0)
    k = int(np.argmin(shift))
    return h[k], float(shift[k])


def head_cut(sensor, pose: np.ndarray, points: np.ndarray, normals: np.ndarray, margin_mm: float) -> HalfSpaceCut:
    """A half-space cut on the projection centre that moves the head off an obstacle (equation 6).

    Parameters
    ----------
    sensor : Sensor
    pose : (6|7,) float
        The viewpoint whose head meets the obstacle.
    points, normals : arrays
        The obstacle's contact geometry (:class:`scanplan.visibility.scene.HeadContact`).
    margin_mm : float, mm

    Returns
    -------
    HalfSpaceCut
        ``h.c >= max_p h.p + margin - min_corner h.(x - c)``, with the corners at
        this pose's orientation.
    """
    pose = np.asarray(pose, dtype=float)
    centers, rots, half = head_boxes(sensor, pose[None, :])
    corners = centers[0] + (_CUBE * half) @ rots[0].T
    h, _ = separating_plane(corners, points, normals)
    rel = corners - pose[:3]
    offset = float(np.max(points @ h)) + margin_mm - float(np.min(rel @ h))
    return HalfSpaceCut(h, offset)


def tilt_cut(targets: np.ndarray, direction: np.ndarray, angle_deg: float, distance_mm: float) -> HalfSpaceCut:
    """Keep the projection centre tilted by about ``angle_deg`` towards ``direction`` (equation 7).

    ``direction.(c - qbar) >= distance_mm sin(angle)``, ``qbar`` the targets' centroid.
    """
    u = np.asarray(direction, dtype=float)
    u = u / np.linalg.norm(u)
    centroid = np.asarray(targets, dtype=float).mean(axis=0)
    return HalfSpaceCut(u, float(u @ centroid) + distance_mm * math.sin(math.radians(angle_deg)))


def _spread(indices: np.ndarray, count: int) -> np.ndarray:
    if indices.size <= count:
        return indices
    return indices[np.unique(np.linspace(0, indices.size - 1, count).round().astype(int))]


def derive_cuts(scene: Scene, sensor, pose: np.ndarray, targets: np.ndarray, normals: np.ndarray,
                check: ViewCheck, *, margin_mm: float = 1.0, exclude_tol_mm: float | None = None,
                max_per_round: int = 6, probe_backend: str = "embree") -> tuple[list[Cut], np.ndarray]:
    """Cuts that exclude a checked viewpoint's blocked segments and head collisions.

    Parameters
    ----------
    scene : Scene
    sensor : Sensor
    pose : (7,) float
    targets, normals : (k, 3) float
    check : ViewCheck
        :func:`check_view` of this pose.
    margin_mm : float, mm
    exclude_tol_mm : float, mm, optional
    max_per_round : int
        Most sight cuts of each kind (laser, detector); the blocked targets that
        can be freed are thinned evenly along the line.
    probe_backend : {"embree", "fcl"}
        Backend of the escape probe (equation 2).

    Returns
    -------
    cuts : list of Cut
    hopeless : (k,) bool
        Blocked targets with no free sight line at the current distance among
        the directions of equation 2: no cut is derived for them.
    """
    tol = scene.exclude_tol_mm if exclude_tol_mm is None else float(exclude_tol_mm)
    pose = np.asarray(pose, dtype=float)
    limit = cone_half_angle_deg(sensor)  # beyond it no roll keeps both incidence limits
    frame = viewpoint_frames(pose[None, :6])[0]
    centre = pose[:3]
    cuts: list[Cut] = []
    hopeless = np.zeros(targets.shape[0], dtype=bool)
    sources = [(check.laser_blocked, centre, None)]
    if sensor.detector_offset_mm is not None:
        offset = np.asarray(sensor.detector_offset_mm, dtype=float)
        sources.append((check.detector_blocked, centre + frame @ offset, offset))
    for blocked, source, offset in sources:
        which = np.flatnonzero(blocked)
        escapes, angles = escape_directions(scene, targets[which], source, normals[which], max_incidence_deg=limit,
                                            exclude_tol_mm=tol, backend=probe_backend)
        freed = np.isfinite(angles)
        hopeless[which[~freed]] = True
        for j in _spread(np.flatnonzero(freed), max_per_round):
            k = int(which[j])
            cuts.append(sight_cut(scene, k, targets[k], source, escapes[j], margin_mm,
                                  exclude_tol_mm=tol, detector_offset_mm=offset))
    if check.head_collision:
        contacts = scene.head_contacts(sensor, pose, inflate_mm=0.0)
        if contacts:  # everything the head meets at once: one plane frees it from all (equation 5)
            points = np.vstack([c.points for c in contacts])
            normals_c = np.vstack([c.normals for c in contacts])
            cuts.append(head_cut(sensor, pose, points, normals_c, margin_mm))
    return cuts, hopeless


# ----------------------------------------------------------------------------- the loop


@dataclass(frozen=True, eq=False)
class FreeReport:
    """How :func:`free_viewpoint` freed a viewpoint (or did not).

    Attributes
    ----------
    free : bool
        No blocked segment and no head collision at the returned pose.
    rounds : int
        Cut rounds (re-solves with new cuts) before the fallback.
    cuts : tuple of Cut
        The cuts of the returned solution.
    fallback : bool
        Whether the tilt fallback was used.
    tilt_deg : float, degrees
        The fallback's tilt (0 when not used or not successful).
    tilt_direction : (3,) float or None
    blocked : (j,) int
        Targets still not seen (laser or detector segment blocked).
    hidden : (h,) int
        Those of ``blocked`` that no probed sight line reaches at the returned
        distance (equation 2 finds none within the cone of
        ``accuracy_floor.cone_half_angle_deg`` about the normal).
    settled : bool
        No head collision and every blocked target is hidden: the best the
        scene allows. ``free`` implies ``settled``.
    head_collision : bool
    objective_first_mm2 : float, mm^2
        Objective of the first (unconstrained) solve.
    objective_mm2 : float, mm^2
        Objective of the returned solution.
    solves : int
        Programs solved.
    check : ViewCheck
        The scene check of the returned pose.
    """

    free: bool
    rounds: int
    cuts: tuple
    fallback: bool
    tilt_deg: float
    tilt_direction: np.ndarray | None
    blocked: np.ndarray
    hidden: np.ndarray
    settled: bool
    head_collision: bool
    objective_first_mm2: float
    objective_mm2: float
    solves: int
    check: ViewCheck = field(repr=False)

    @property
    def objective_lost_mm2(self) -> float:
        """Objective given up for the detour, mm^2 (returned minus first)."""
        return self.objective_mm2 - self.objective_first_mm2

    @property
    def n_cuts(self) -> int:
        return len(self.cuts)


def _tilted(pose: np.ndarray, pivot: np.ndarray, normal: np.ndarray, direction: np.ndarray,
            angle_deg: float) -> np.ndarray:
    """The pose turned about ``pivot`` so that the normal leans by ``angle_deg`` towards ``direction``."""
    from scipy.spatial.transform import Rotation

    axis = np.cross(normal, direction)
    axis = axis / np.linalg.norm(axis)
    rot = Rotation.from_rotvec(math.radians(angle_deg) * axis).as_matrix()
    frame = rot @ viewpoint_frames(pose[None, :6])[0]
    position = pivot + rot @ (pose[:3] - pivot)
    return poses_from_frames(position[None, :], frame[None], pose[6] if pose.size > 6 else None)[0]


def _tangents(targets: np.ndarray, normals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    nbar = normals.sum(axis=0)
    nbar = nbar / np.linalg.norm(nbar) if np.linalg.norm(nbar) > 1e-9 else normals[0]
    spread = targets - targets.mean(axis=0)
    spread = spread - np.outer(spread @ nbar, nbar)
    if np.linalg.norm(spread) > 1e-9:
        tu = np.linalg.svd(spread, full_matrices=False)[2][0]
    else:
        tu = _basis(nbar)[0]
    tu = tu - np.dot(tu, nbar) * nbar
    tu /= np.linalg.norm(tu)
    return nbar, tu, np.cross(nbar, tu)


def free_viewpoint(
    nlp: ViewpointNLP,
    sensor,
    scene: Scene,
    targets: np.ndarray,
    normals: np.ndarray,
    reach: Reach | None = None,
    *,
    tangents: Sequence[np.ndarray] | None = None,
    max_rounds: int = 6,
    margin_mm: float = 1.0,
    init: np.ndarray | None = None,
    exclude_tol_mm: float | None = None,
    backend: str = "fcl",
    tilt_step_deg: float = 5.0,
    fallback_rounds: int = 2,
    fallback_share: float = 0.0,
    held: Sequence[Cut] = (),
) -> tuple[Solution, FreeReport]:
    """Solve a viewpoint, then cut it free of occlusions and head collisions (``occlusion_cuts.md``, section 7).

    Parameters
    ----------
    nlp : ViewpointNLP
    sensor : Sensor
    scene : Scene
    targets, normals : (k, 3) float
        As for :meth:`ViewpointNLP.solve`.
    reach : Reach, optional
    tangents : ((3,), (3,)) float, optional
        The face's two parametric directions at the targets (unit), for the
        fallback's tilts; by default the targets' principal direction and its
        perpendicular in the tangent plane.
    max_rounds : int
        Cut rounds before the fallback.
    margin_mm : float, mm
        Clearance the cuts ask for.
    init : (6|7,) float, optional
        Start of the first solve.
    exclude_tol_mm : float, mm, optional
        Part of each sight segment next to its target left out; ``scene.exclude_tol_mm``.
    backend : {"fcl", "embree"}
        Sight-line backend of the checks (witnesses always come from FCL).
    tilt_step_deg : float, degrees
        The fallback's tilts are multiples of this up to the incidence limit.
    fallback_rounds : int
        Cut rounds at each tilt.
    fallback_share : float
        The fallback runs only when, after the cut rounds, more than this share of
        the targets is blocked but not hidden (or the head collides); 0 runs it for
        any such target. A planner that lays further passes where cells stay
        unseen can keep a line that sees most of its targets.
    held : sequence of Cut
        Cuts every solve keeps, the first included (section 7, held cuts); the
        report's cuts leave them out.

    Returns
    -------
    Solution
        The settled solution (free, or with only hidden targets blocked) closest
        to the normal; where none is settled, the one with the fewest problems
        (head collision first, then blocked targets): check ``report.settled``.
    FreeReport
    """
    pts = np.asarray(targets, dtype=float)
    nrm = np.asarray(normals, dtype=float)
    if not isinstance(scene, Scene):
        raise PlanningError(f"free_viewpoint: scene: expected a Scene, got {type(scene).__name__}")
    if isinstance(max_rounds, bool) or not isinstance(max_rounds, (int, np.integer)) or max_rounds < 0:
        raise PlanningError(f"free_viewpoint: max_rounds: expected an integer >= 0, got {max_rounds!r}")
    margin = _positive("free_viewpoint: margin_mm", margin_mm)
    step = _positive("free_viewpoint: tilt_step_deg", tilt_step_deg)
    tol = scene.exclude_tol_mm if exclude_tol_mm is None else _positive("free_viewpoint: exclude_tol_mm", exclude_tol_mm)
    solves = 0

    def solve(cuts, start):
        nonlocal solves
        solves += 1
        return nlp.solve(pts, nrm, reach=reach, init=start, cuts=[*held, *cuts])

    def visit(sol, cuts) -> _Visit:
        chk = check_view(scene, sensor, sol.pose, pts, exclude_tol_mm=tol, backend=backend)
        new, hidden = derive_cuts(scene, sensor, sol.pose, pts, nrm, chk, margin_mm=margin, exclude_tol_mm=tol)
        return _Visit(sol, chk, tuple(cuts), new, hidden)

    def cut_loop(v: _Visit, rounds: int) -> tuple[_Visit, int]:
        """Add cuts and re-solve until settled or out of rounds; returns the last good visit and rounds done.

        When the new cuts together make the program infeasible, the sight cuts are
        tried alone, then the head cut alone (a head cut taken at one orientation
        can ask for more than the turned sensor needs)."""
        done = 0
        while not v.settled and not v.blind and v.new and done < rounds:
            sight = [c for c in v.new if not isinstance(c, HalfSpaceCut)]
            head = [c for c in v.new if isinstance(c, HalfSpaceCut)]
            options = [v.new] + ([sight, head] if sight and head else [])
            done += 1
            for new in options:
                trial = solve(list(v.cuts) + new, v.sol.pose)
                if trial.optimal:
                    break
            if not trial.optimal:
                break
            v = visit(trial, list(v.cuts) + new)
        return v, done

    first = solve([], init)
    v0 = visit(first, [])
    if not first.optimal or v0.settled or v0.blind:
        return first, _report(v0, 0, False, 0.0, None, first.objective, solves)
    v, rounds = cut_loop(v0, max_rounds)
    unhidden = np.count_nonzero(v.chk.blocked & ~v.hidden) / pts.shape[0]
    if v.settled or v.blind or (not v.chk.head_collision and unhidden <= fallback_share):
        return v.sol, _report(v, rounds, False, 0.0, None, first.objective, solves)

    best = v
    nbar, tu, tv = _tangents(pts, nrm)
    if tangents is not None:
        tu, tv = (np.asarray(t, dtype=float) for t in tangents)
    base = normal_offset_pose(sensor, pts, nrm, reach)
    pivot = pts.mean(axis=0)
    distance = sensor.best_standoff_mm
    limit = max(sensor.alpha_max_deg, sensor.beta_max_deg)
    directions = [d / np.linalg.norm(d) for d in (tu, -tu, tv, -tv)]

    def settled_key(visit_: _Visit):
        """Fewest blocked targets, then the boresight closest to the normal, then the least objective."""
        lean = math.degrees(math.acos(np.clip(-visit_.sol.frame[:, 2] @ nbar, -1.0, 1.0)))
        return int(np.count_nonzero(visit_.chk.blocked)), lean, visit_.sol.objective

    angle = step
    while angle <= limit + 1e-9:
        tilted = []
        for direction in directions:
            tilt = [tilt_cut(pts, direction, angle, distance)]
            trial = solve(tilt, _tilted(base, pivot, nbar, direction, angle))
            if trial.optimal:
                tilted.append((visit(trial, tilt), direction))
        found = [(vt, d) for vt, d in tilted if vt.settled]
        if not found:  # cut rounds from the two most promising tilts only
            for vt, direction in sorted(tilted, key=lambda t: t[0].rank)[:2]:
                vt, _ = cut_loop(vt, fallback_rounds)
                if vt.settled:
                    found.append((vt, direction))
                elif vt.rank < best.rank:
                    best = vt
        if found:
            vt, direction = min(found, key=lambda f: settled_key(f[0]))
            return vt.sol, _report(vt, rounds, True, angle, direction, first.objective, solves)
        angle += step
    return best.sol, _report(best, rounds, True, 0.0, None, first.objective, solves)


@dataclass(frozen=True, eq=False)
class _Visit:
    """A solved pose, its scene check, the cuts it was solved with, and the cuts it calls for."""

    sol: Solution
    chk: ViewCheck
    cuts: tuple
    new: list
    hidden: np.ndarray

    @property
    def settled(self) -> bool:
        return not self.chk.head_collision and bool(np.all(self.hidden[self.chk.blocked]))

    @property
    def blind(self) -> bool:
        """Every target is hidden (equation 2 frees none of them)."""
        return bool(np.all(self.hidden))

    @property
    def rank(self) -> tuple[int, int]:
        """Smaller is better: head collision, then blocked targets."""
        return int(self.chk.head_collision), int(np.count_nonzero(self.chk.blocked))


def _report(v: _Visit, rounds, fallback, tilt, direction, first_obj, solves) -> FreeReport:
    return FreeReport(
        free=v.chk.free,
        rounds=int(rounds),
        cuts=v.cuts,
        fallback=bool(fallback),
        tilt_deg=float(tilt),
        tilt_direction=None if direction is None else np.asarray(direction, dtype=float),
        blocked=np.flatnonzero(v.chk.blocked),
        hidden=np.flatnonzero(v.chk.blocked & v.hidden),
        settled=v.settled,
        head_collision=v.chk.head_collision,
        objective_first_mm2=float(first_obj),
        objective_mm2=float(v.sol.objective),
        solves=int(solves),
        check=v.chk,
    )
