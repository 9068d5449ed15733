"""The naive plan an operator makes without the strategy (the comparison baseline).

Fixed orientations along the axes of the plan's frame that see the part, a fixed
stand-off at the middle of the sensor's range measured from the bounding box, and
raster passes over the bounding box with the same overlap between neighbouring
laser lines as the planner's first split (10 % of the line length):

* for each axis direction ``a`` among +-x, +-y, +-z with some face area facing it
  (``n.a > 0``), the boresight is ``-a``;
* the laser line lies across the shorter of the two other box axes and the
  sensor travels along the longer one, each pass one straight move over the
  whole box;
* passes are ``(1 - overlap) * a`` apart, ``a = 2 d tan(gamma / 2)`` the laser
  line length at the stand-off ``d = (d_min + d_max) / 2`` from the box face.
"""

from __future__ import annotations

import numpy as np

from scanplan.frames import poses_from_frames
from scanplan.planning.part import PlanViewpoint
from scanplan.sensor import Sensor

__all__ = ["naive_viewpoints", "naive_plan"]

_AXES = (
    ("+x", np.array([1.0, 0, 0])),
    ("-x", np.array([-1.0, 0, 0])),
    ("+y", np.array([0, 1.0, 0])),
    ("-y", np.array([0, -1.0, 0])),
    ("+z", np.array([0, 0, 1.0])),
    ("-z", np.array([0, 0, -1.0])),
)


def naive_viewpoints(bbox_mm: np.ndarray, facing_area: dict[str, float], sensor: Sensor, overlap: float = 0.1) -> list[PlanViewpoint]:
    """Raster passes over a bounding box along the axis directions that see the part.

    Parameters
    ----------
    bbox_mm : (6,) float
        ``[xmin, ymin, zmin, xmax, ymax, zmax]``.
    facing_area : dict
        Face area facing each axis direction (keys ``"+x"`` ...); directions with
        no area are skipped.
    sensor : Sensor
    overlap : float
        Share of the laser line shared by neighbouring passes.

    Returns
    -------
    list of PlanViewpoint
        One viewpoint per pass, scanning over the box's whole length; trajectory
        keys ``(-1, direction index, pass)`` and face id -1 (the whole part).
    """
    lo, hi = np.asarray(bbox_mm[:3], float), np.asarray(bbox_mm[3:], float)
    center = 0.5 * (lo + hi)
    ext = hi - lo
    d = 0.5 * (sensor.standoff_min_mm + sensor.standoff_max_mm)
    line = 2 * d * np.tan(np.radians(sensor.fov_deg) / 2)
    step = (1 - overlap) * line
    out: list[PlanViewpoint] = []
    for k, (name, a) in enumerate(_AXES):
        if facing_area.get(name, 0.0) <= 0:
            continue
        axis = int(np.argmax(np.abs(a)))
        others = [i for i in range(3) if i != axis]
        # the laser line across the shorter box side, travel along the longer
        sweep_i, travel_i = sorted(others, key=lambda i: ext[i])
        b = -a
        s = np.zeros(3)
        s[sweep_i] = 1.0
        t = np.cross(s, b)
        frame = np.stack([t, s, b], axis=1)
        n_pass = max(1, int(np.ceil((ext[sweep_i] - line) / step)) + 1) if ext[sweep_i] > line else 1
        width = (n_pass - 1) * step
        face_plane = hi[axis] if a[axis] > 0 else lo[axis]
        half_travel = 0.5 * ext[travel_i]
        for j in range(n_pass):
            pos = center.copy()
            pos[sweep_i] = center[sweep_i] - 0.5 * width + j * step
            pos[axis] = face_plane + a[axis] * d
            pose = poses_from_frames(pos[None, :], frame[None], sensor.fov_deg)[0]
            # the scan move along the travel axis over the whole box
            along = t[travel_i]
            offsets = np.sort(np.array([-half_travel, half_travel]) * along)
            out.append(PlanViewpoint(pose, -1, (-1, k, j), 0, offsets))
    return out


def naive_plan(part, sensor: Sensor, options=None, *, faces=None, pose=None, overlap: float = 0.1):
    """The naive plan of a part as a :class:`scanplan.plan.Plan` with its predicted accuracy.

    Parameters
    ----------
    part : Part
    sensor : Sensor
    options : PlanOptions, optional
        Bitmap spacing and accuracy specification of the prediction; with
        ``occlusion`` the prediction counts only cells the laser reaches, and with
        ``orient_faces`` inward faces are turned first (as the planner does).
    faces : sequence of int, optional
        Faces whose accuracy is predicted (all by default); the raster covers the
        whole part's bounding box regardless.
    pose : (4, 4) float, optional
        Part-to-machine transform; the axes are the machine's.
    """
    from scanplan.planning.options import PlanOptions
    from scanplan.planning.part import assemble_plan, part_scene
    from scanplan.planning.predict import predict_faces

    options = options or PlanOptions(reach="none")
    matrix = np.eye(4) if pose is None else np.asarray(pose, dtype=float)
    placed = part.transformed(matrix) if pose is not None else part
    chosen = list(faces) if faces else [f.id for f in placed.faces]
    placed, scene, turned = part_scene(placed, options)
    facing = {name: 0.0 for name, _ in _AXES}
    from scanplan.planning.bitmap import face_bitmap
    from scanplan.planning.surface import _auto_spacing

    for f in placed.faces:
        bm = face_bitmap(f.surface, f.domain, _auto_spacing(f.surface, f.domain))
        for name, a in _AXES:
            facing[name] += float(bm.weights[bm.normals @ a > 1e-9].sum())
    vps = naive_viewpoints(placed.bbox_mm, facing, sensor, overlap)
    results = predict_faces([placed.face(i) for i in chosen], sensor, vps, options, scene=scene)
    opts = {**options.to_dict(), "baseline": {"overlap": overlap, "standoff_mm": 0.5 * (sensor.standoff_min_mm + sensor.standoff_max_mm)}}
    return assemble_plan(part, sensor, opts, matrix, pose is not None, chosen, vps, results, [], options.accuracy_sigma_mm)
