"""What a face's plan cannot digitize to specification, and why.

Each failing bitmap cell of a face gets one reason (:data:`REASONS`,
:func:`classify_cells`); connected cells of one reason become a region with its
outlines in the face's (u, v) and its area (:func:`uncovered_regions`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from scanplan.formulations.viewpoint_data import Reach
from scanplan.frames import tilted_directions
from scanplan.planning.bitmap import FaceBitmap, mask_outlines
from scanplan.planning.options import PlanOptions
from scanplan.sensor import Sensor

__all__ = ["REASONS", "UncoveredRegion", "classify_cells", "uncovered_regions"]

#: Why a region cannot be digitized.
#: ``not_covered``: digitizable, but left out once the plan met its coverage goal.
REASONS = ("out_of_reach", "too_steep", "occluded", "accuracy_unreachable", "not_covered")


@dataclass(frozen=True, eq=False)
class UncoveredRegion:
    """A region of a face that the plan does not digitize to specification.

    Attributes
    ----------
    face_id : int
    reason : str
        One of :data:`REASONS`.
    loops_uv : tuple of (k, 2) float
        Outlines in the face's (u, v): outer boundaries counter-clockwise, holes clockwise.
    area_mm2 : float
    share : float
        Share of the face's area.
    """

    face_id: int
    reason: str
    loops_uv: tuple[np.ndarray, ...]
    area_mm2: float
    share: float


def classify_cells(sensor: Sensor, options: PlanOptions, bitmap: FaceBitmap, best_var: np.ndarray, reach: Reach | None,
                   *, open_var: np.ndarray | None = None, scene=None, hidden: np.ndarray | None = None,
                   goal_met: np.ndarray | None = None) -> np.ndarray:
    """Reason each failing cell cannot be digitized to specification.

    In this order: ``out_of_reach`` (no pose within the incidence limits and the
    depth of field lies outside the reach sphere); ``occluded`` (with a scene: a
    viewpoint of the plan would measure it to specification but for the scene, or
    it is ``hidden``: by default none of the sight lines of
    :func:`scanplan.planning.occlusion.hidden_cells` reaches it; the face planner
    passes the cells where the accuracy floor finds no free line either);
    ``accuracy_unreachable``
    (measured, or the sensor's floor, above the specification, in a region that
    did not reach its coverage goal); ``not_covered`` (digitizable, left out once
    its region met the goal, ``goal_met``).
    """
    n = best_var.size
    reason = np.full(n, "", dtype=object)
    spec_var = None if options.accuracy_sigma_mm is None else options.accuracy_sigma_mm**2
    fail = ~np.isfinite(best_var)
    if spec_var is not None:
        fail |= best_var > spec_var * (1 + 1e-9)
    if not np.any(fail):
        return reason
    d_star = float(np.clip(sensor.best_standoff_mm, sensor.standoff_min_mm, sensor.standoff_max_mm))
    floor = float(sensor.variance_mm2(d_star, 0.0, 0.0))
    # can the cell be seen at all along a cone of directions within the incidence limits?
    p = bitmap.points[fail]
    nrm = bitmap.normals[fail]
    reachable = np.zeros(p.shape[0], dtype=bool)
    if reach is None or reach.radius_mm == 0 and not np.any(np.isfinite(reach.box_min_mm)):
        reachable[:] = True
    else:
        for dvec in tilted_directions(nrm, np.radians(min(sensor.alpha_max_deg, sensor.beta_max_deg))):
            for dist in (sensor.standoff_min_mm, d_star, sensor.standoff_max_mm):
                pos = p + dist * dvec
                r_ok = np.linalg.norm(pos - reach.center_mm, axis=1) >= reach.radius_mm
                b_ok = np.all((pos >= reach.box_min_mm) & (pos <= reach.box_max_mm), axis=1)
                reachable |= r_ok & b_ok
    out = np.where(~reachable, "out_of_reach", "")
    if scene is not None:
        from scanplan.planning.occlusion import hidden_cells

        would = np.isfinite(open_var[fail]) if open_var is not None else np.zeros(p.shape[0], dtype=bool)
        if spec_var is not None and open_var is not None:
            would &= open_var[fail] <= spec_var * (1 + 1e-9)
        unseen = would  # every cell here fails: blocked where it would otherwise pass
        if hidden is None:
            todo = np.flatnonzero((out == "") & ~unseen)
            none_free = np.zeros(p.shape[0], dtype=bool)
            none_free[todo] = hidden_cells(scene, sensor, p[todo], nrm[todo])
        else:
            none_free = hidden[fail]
        out = np.where((out == "") & (unseen | none_free), "occluded", out)
    measured = np.isfinite(best_var[fail])
    floor_fails = spec_var is not None and floor > spec_var
    if goal_met is not None and not floor_fails:
        out = np.where((out == "") & goal_met[fail], "not_covered", out)
    if spec_var is not None:
        out = np.where((out == "") & (floor > spec_var), "accuracy_unreachable", out)
        out = np.where((out == "") & measured, "accuracy_unreachable", out)
    out = np.where(out == "", "not_covered", out)
    reason[np.flatnonzero(fail)] = out
    return reason


def uncovered_regions(face_id: int, bitmap: FaceBitmap, reason: np.ndarray) -> tuple[UncoveredRegion, ...]:
    total = float(bitmap.weights.sum())
    regions = []
    for why in REASONS:
        sel = reason == why
        if not np.any(sel):
            continue
        grid = bitmap.grid(sel, fill=False)
        labels, count = ndimage.label(grid)
        cell_label = labels[bitmap.cells[:, 0], bitmap.cells[:, 1]]
        for lab in range(1, count + 1):
            mask = labels == lab
            area = float(bitmap.weights[cell_label == lab].sum())
            loops = tuple(mask_outlines(mask, bitmap.u_edges, bitmap.v_edges))
            regions.append(UncoveredRegion(face_id, why, loops, area, area / total))
    return tuple(regions)
