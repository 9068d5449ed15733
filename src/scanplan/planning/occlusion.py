"""Occlusion and collision in the face planner.

Where the plan has a scene (:class:`scanplan.visibility.scene.Scene`: the part's
tessellation and the objects around it), the face planner

1. places every station with :func:`scanplan.formulations.occlusion_cuts.free_viewpoint`
   (the viewpoint program, cut free of blocked sight lines and head collisions,
   with the paper's tilt as fallback; ``formulations/occlusion_cuts.md``) and
   drops a station whose head still collides or whose targets are all hidden;
2. shortens each scanning move to the stretch around its station along which the
   head is free (:func:`free_scan_range`, the move sampled at ``step_mm``);
3. counts a bitmap cell as measured by a viewpoint only if the laser (and the
   detector's return ray, for a sensor with a detector offset) reaches it from the
   pose slid along the travel axis into the cell's laser plane (:func:`cells_visible`);
4. calls a failing cell ``occluded`` when some viewpoint would measure it but for
   the scene, or when none of the sight lines :func:`hidden_cells` tries reaches
   it and the accuracy floor finds no free line either
   (``formulations/occlusion_cuts.md``, sections 7a and 8).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanplan.errors import PlanningError
from scanplan.formulations.occlusion_cuts import FreeReport, free_viewpoint
from scanplan.frames import tilted_directions
from scanplan.geometry.nurbs import surface_derivatives
from scanplan.visibility.scene import Scene
from scanplan.visibility.sightlines import blocked_points, sight_segments, sightlines

__all__ = ["StationResult", "place_station", "free_scan_range", "cells_visible", "hidden_cells", "slid_poses"]


@dataclass(frozen=True, eq=False)
class StationResult:
    """A station placed among obstacles.

    Attributes
    ----------
    solution : Solution
        The settled (or best) solution of :func:`free_viewpoint`.
    report : FreeReport
    kept : bool
        Optimal, no head collision and at least one target not hidden.
    """

    solution: object
    report: FreeReport
    kept: bool


def _tangents(surface, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit parametric directions ``S_u``, ``S_v`` at the mean of the targets' (u, v)."""
    u, v = uv.mean(axis=0)
    d = surface_derivatives(surface, np.array([u]), np.array([v]), order=1)
    su, sv = d[0, 1, 0], d[0, 0, 1]
    return su / np.linalg.norm(su), sv / np.linalg.norm(sv)


def place_station(nlp, sensor, scene: Scene, surface, uv: np.ndarray, targets: np.ndarray, normals: np.ndarray,
                  reach, *, cut_rounds: int, clearance_mm: float, tilt_step_deg: float = 10.0,
                  fallback_share: float = 0.25, init: np.ndarray | None = None, held=()) -> StationResult:
    """Place one station's viewpoint and free it of the scene (module docstring, step 1).

    Parameters
    ----------
    nlp : ViewpointNLP
    sensor : Sensor
    scene : Scene
    surface : NurbsSurface
        The face's surface (its parametric directions steer the fallback's tilts).
    uv : (k, 2) float
    targets, normals : (k, 3) float
    reach : Reach or None
    cut_rounds : int
    clearance_mm : float, mm
    tilt_step_deg : float, degrees
        Step of the fallback's tilts.
    fallback_share : float
        The fallback runs only when more than this share of the targets stays
        blocked (not hidden) after the cut rounds: the cells a kept line misses
        are left to the planner's further passes.
    init : (7,) float, optional
        Start of the program (the normal-offset pose by default).
    held : sequence of Cut
        Cuts every solve keeps (``formulations/occlusion_cuts.md`` section 7).

    Returns
    -------
    StationResult
    """
    try:
        tangents = _tangents(surface, uv)
    except (FloatingPointError, ValueError):
        tangents = None
    if tangents is not None and not all(np.all(np.isfinite(t)) for t in tangents):
        tangents = None
    sol, report = free_viewpoint(nlp, sensor, scene, targets, normals, reach, tangents=tangents,
                                 max_rounds=cut_rounds, margin_mm=clearance_mm, tilt_step_deg=tilt_step_deg,
                                 fallback_share=fallback_share, init=init, held=held)
    kept = bool(sol.optimal and not report.head_collision and report.hidden.size < targets.shape[0])
    return StationResult(sol, report, kept)


def free_scan_range(scene: Scene, sensor, pose: np.ndarray, travel_axis: np.ndarray, s_range: np.ndarray,
                    *, step_mm: float = 1.0) -> np.ndarray:
    """The stretch of a scanning move, around its station, along which the head is free.

    The move ``position + s t``, ``s`` in ``s_range``, is sampled at most
    ``step_mm`` apart (both ends included) and every sample's head box is checked
    with FCL; the result is the longest run of free samples that holds ``s = 0``
    (or the free sample nearest to it).

    Returns
    -------
    (2,) float
        ``[s0, s1]`` within ``s_range``; ``[0, 0]`` if no sample is free.
    """
    s0, s1 = float(min(s_range[0], 0.0)), float(max(s_range[1], 0.0))
    n = max(2, int(np.ceil((s1 - s0) / step_mm)) + 1)
    s = np.unique(np.concatenate([np.linspace(s0, s1, n), [0.0]]))
    poses = np.tile(np.asarray(pose, dtype=float), (s.size, 1))
    poses[:, :3] += s[:, None] * np.asarray(travel_axis, dtype=float)[None, :]
    free = ~scene.head_collisions(sensor, poses)
    if not np.any(free):
        return np.zeros(2)
    k = int(np.flatnonzero(s == 0.0)[0])
    if not free[k]:
        k = int(np.flatnonzero(free)[np.argmin(np.abs(s[free]))])
    lo = k
    while lo > 0 and free[lo - 1]:
        lo -= 1
    hi = k
    while hi < s.size - 1 and free[hi + 1]:
        hi += 1
    return np.array([max(s[lo], s_range[0]), min(s[hi], s_range[1])])


def slid_poses(pose: np.ndarray, travel_axis: np.ndarray, slide: np.ndarray) -> np.ndarray:
    """``(m, 7)`` poses of a scanning sensor moved by ``slide`` along its travel axis."""
    out = np.tile(np.asarray(pose, dtype=float), (slide.size, 1))
    out[:, :3] += slide[:, None] * np.asarray(travel_axis, dtype=float)[None, :]
    return out


def cells_visible(scene: Scene, sensor, face_id: int, poses: np.ndarray, points: np.ndarray,
                  *, beam_mm: float = 0.5) -> np.ndarray:
    """Which cells the laser (and detector) reach from the slid poses (module docstring, step 3).

    A sight line that only grazes an obstacle is not counted free: besides the ray
    from the sensor, four rays from points ``beam_mm`` to either side of it (along
    the travel axis, which is normal to the laser plane, and across the ray in that
    plane) to the same cell must be free too; they converge on the cell, so what
    lies next to the cell is judged as by the central ray alone.

    Parameters
    ----------
    poses : (m, 7) float
    points : (m, 3) float, mm
    beam_mm : float, mm

    Returns
    -------
    (m,) bool
    """
    from scanplan.frames import viewpoint_frames

    m = points.shape[0]
    if m == 0:
        return np.zeros(0, dtype=bool)
    ids = np.full(m, face_id)
    blocked = blocked_points(scene, poses, points, face_ids=ids, sensor=sensor)
    frames = viewpoint_frames(poses)
    travel = frames[:, :, 0]
    ray = points - poses[:, :3]
    across = np.cross(ray, travel)
    across /= np.maximum(np.linalg.norm(across, axis=1, keepdims=True), 1e-12)
    for side in (travel, -travel, across, -across):
        todo = np.flatnonzero(~blocked)
        if todo.size == 0:
            break
        shifted = poses[todo].copy()
        shifted[:, :3] += beam_mm * side[todo]
        blocked[todo] = blocked_points(scene, shifted, points[todo], face_ids=ids[todo], sensor=sensor)
    return ~blocked


def hidden_cells(scene: Scene, sensor, points: np.ndarray, normals: np.ndarray) -> np.ndarray:
    """Cells none of a few sight lines reaches (module docstring, step 4).

    From each cell, segments to the near and far ends of the depth of field and
    its best stand-off along the normal and along eight directions tilted by
    ``min(alpha_max, beta_max)`` are cast with Embree; a cell is hidden when every
    one is blocked.

    Returns
    -------
    (n,) bool
    """
    if points.shape[0] == 0:
        return np.zeros(0, dtype=bool)
    if normals.shape != points.shape:
        raise PlanningError(f"hidden_cells: normals: expected {points.shape}, got {normals.shape}")
    directions = tilted_directions(normals, np.radians(min(sensor.alpha_max_deg, sensor.beta_max_deg)))
    rays = sightlines(scene, "embree")
    seen = np.zeros(points.shape[0], dtype=bool)
    for d in directions:
        for dist in (sensor.standoff_min_mm, sensor.best_standoff_mm, sensor.standoff_max_mm):
            todo = np.flatnonzero(~seen)
            if todo.size == 0:
                return ~seen
            starts, ends = sight_segments(points[todo] + dist * d[todo], points[todo], scene.exclude_tol_mm)
            seen[todo[~rays.blocked(starts, ends)]] = True
    return ~seen
