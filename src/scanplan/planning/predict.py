"""Predicted accuracy of any set of scanning viewpoints on a part's faces.

Used for plans that do not come from the face planner (the naive baseline) and
to recompute a plan's prediction from its file: each face is rasterized
(:func:`scanplan.planning.bitmap.face_bitmap`) and every cell is measured by
:func:`scanplan.planning.surface.scan_accuracy` from every viewpoint's scanning
move.
"""

from __future__ import annotations

from collections.abc import Sequence
from functools import partial

import numpy as np

from scanplan.frames import viewpoint_frames
from scanplan.planning.bitmap import face_bitmap
from scanplan.planning.occlusion import cells_visible
from scanplan.planning.part import FaceResult, PlanViewpoint
from scanplan.planning.surface import _auto_spacing, scan_accuracy
from scanplan.planning.uncovered import classify_cells, uncovered_regions
from scanplan.planning.options import PlanOptions
from scanplan.sensor import Sensor

__all__ = ["predict_faces", "viewpoints_from_plan"]


def predict_faces(
    faces: Sequence,
    sensor: Sensor,
    viewpoints: Sequence[PlanViewpoint],
    options: PlanOptions,
    reach=None,
    scene=None,
) -> list[FaceResult]:
    """Best modelled variance of every bitmap cell of every face over the viewpoints.

    Parameters
    ----------
    faces : sequence of Face
    sensor : Sensor
    viewpoints : sequence of PlanViewpoint
        Poses and scan moves (``scan_offsets_mm`` along each travel axis).
    options : PlanOptions
        Bitmap spacing and the accuracy specification.
    reach : Reach, optional
    scene : scanplan.visibility.scene.Scene, optional
        Where given, a cell counts as measured only if the sight lines from the
        slid pose are free (:func:`scanplan.planning.occlusion.cells_visible`),
        and cells lost to the scene are reported ``occluded``.

    Returns
    -------
    list of FaceResult
        With plan-wide viewpoint indices.
    """
    poses = np.array([vp.pose for vp in viewpoints], dtype=float).reshape(-1, 7)
    travel = viewpoint_frames(poses)[:, :, 0] if len(viewpoints) else np.zeros((0, 3))
    ranges = np.array([vp.scan_offsets_mm for vp in viewpoints], dtype=float).reshape(-1, 2)
    results = []
    for face in faces:
        spacing = options.bitmap_spacing_mm or _auto_spacing(face.surface, face.domain)
        bitmap = face_bitmap(face.surface, face.domain, spacing)
        visible = None if scene is None else partial(cells_visible, scene, sensor, face.id)
        acc = scan_accuracy(sensor, poses, travel, bitmap.points, bitmap.normals, scan_ranges=ranges, visible=visible)
        var, vp_idx = acc.best_var, acc.best_vp
        reason = classify_cells(sensor, options, bitmap, var, reach, open_var=acc.open_var, scene=scene)
        results.append(FaceResult(face.id, bitmap, var, vp_idx, uncovered_regions(face.id, bitmap, reason), 1, reason))
    return results


def viewpoints_from_plan(plan) -> list[PlanViewpoint]:
    """The scanning viewpoints of a plan file, for :func:`predict_faces`."""
    return [
        PlanViewpoint(vp.pose, vp.face_id, (vp.trajectory_id,), vp.station, np.array([vp.scan_start_mm, vp.scan_end_mm]))
        for vp in plan.viewpoints
    ]
