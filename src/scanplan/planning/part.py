"""Plan a whole part, or the faces a user picks: the union of the faces' plans.

The part's voxel model is built (Prieto et al. 1999, section 4.1) and the reach
sphere taken from it; then every chosen face is planned on its own
(:func:`scanplan.planning.surface.plan_face`) and the results are gathered into a
:class:`scanplan.plan.Plan`. Planning happens in the part's frame; with a pose
the viewpoints are then carried into the machine frame by that rigid motion, so
the plan of a placed part is exactly the part's plan moved. The faces can be
planned in several worker processes (``jobs``, :mod:`scanplan.planning.workers`)
with the same plan as a result.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from scanplan.errors import GeometryError, PlanningError
from scanplan.formulations.viewpoint_data import Reach
from scanplan.frames import viewpoint_frames
from scanplan.plan import FaceSummary, Plan, Trajectory, Uncovered, Viewpoint, _opt, _r
from scanplan.planning.options import PlanOptions
from scanplan.planning.surface import FacePlan, _NLPCache
from scanplan.planning.uncovered import REASONS
from scanplan.planning.voxels import VoxelModel
from scanplan.planning.workers import plan_in_workers, plan_one_face, worker_count
from scanplan.sensor import Sensor

__all__ = ["plan_part", "plan_faces", "FacePlans", "part_voxels", "part_scene", "read_pose", "assemble_plan", "PlanViewpoint", "FaceResult"]


def read_pose(path) -> np.ndarray:
    """A 4x4 part-to-machine transform from a JSON file (a 4x4 list, or ``{"matrix": ...}``).

    Raises
    ------
    PlanningError
        Not JSON, not 4x4, or not a rigid motion.
    """
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except (OSError, json.JSONDecodeError) as exc:
        raise PlanningError(f"{path}: cannot read the pose: {exc}") from None
    if isinstance(data, dict):
        key = next((k for k in ("matrix", "part_to_machine") if k in data), None)
        if key is None:
            raise PlanningError(f"{path}: the pose: expected a 4x4 list or an object with the key 'matrix' "
                                f"or 'part_to_machine', got the keys {sorted(data)}")
        data = data[key]
    from scanplan.frames import rigid_motion

    try:
        return rigid_motion(data, f"{path}: the pose")
    except GeometryError as exc:
        raise PlanningError(str(exc)) from None
    except (ValueError, TypeError):
        raise PlanningError(f"{path}: the pose is not a 4x4 matrix of numbers") from None


def part_voxels(part, voxel_mm: float | None = None) -> VoxelModel:
    """The voxel model of a part from its tessellation (voxel size default: 1/64 of its extent, >= 0.5 mm)."""
    extent = float(np.max(part.bbox_mm[3:] - part.bbox_mm[:3]))
    size = voxel_mm or max(0.5, extent / 64.0)
    tol = min(0.25 * size, max(1e-3 * part.diagonal_mm, 1e-3))
    mesh = part.tessellate(tol).mesh
    return VoxelModel.from_triangles(np.asarray(mesh.triangles), size)


def part_scene(part, options: PlanOptions, objects: Sequence = (), name: str = ""):
    """The part as planned (faces turned outward) and its scene.

    Parameters
    ----------
    part : scanplan.cad.part.Part
    options : PlanOptions
        ``orient_faces`` and ``occlusion`` say what is needed.
    objects : sequence of BoxObject, CylinderObject, MeshObject
        Declared objects, in the part's frame.
    name : str
        The scene's name.

    Returns
    -------
    part : Part
        With its inward faces turned where ``orient_faces``.
    scene : Scene or None
        The part's tessellation with the objects where ``occlusion``.
    turned : tuple of int
        Ids of the faces turned.
    """
    if not (options.orient_faces or options.occlusion):
        return part, None, ()
    from scanplan.visibility.orientation import orient_outward
    from scanplan.visibility.scene import Scene

    own = Scene.from_part(part, name=name)
    turned: tuple[int, ...] = ()
    if options.orient_faces:
        part, turned = orient_outward(part, own)
    if not options.occlusion:
        return part, None, turned
    return part, (own.with_objects(objects) if objects else own), turned


@dataclass(frozen=True, eq=False)
class FacePlans:
    """The faces' plans of a part before they are gathered into a :class:`Plan`.

    Attributes
    ----------
    part : Part
        The part as planned (faces turned outward where the file does not orient them).
    face_plans : tuple of FacePlan
        In the order of the chosen faces (faces that could not be planned left out).
    scene : Scene or None
        The scene the faces were planned in (``options.occlusion``).
    reach : Reach
    turned : tuple of int
        Faces turned to face outwards.
    warnings : tuple of str
    chosen : tuple of int
        The face ids asked for.
    """

    part: object
    face_plans: tuple
    scene: object
    reach: Reach
    turned: tuple
    warnings: tuple
    chosen: tuple


def plan_faces(
    part,
    sensor: Sensor,
    options: PlanOptions | None = None,
    *,
    faces: Sequence[int] | None = None,
    scene_objects: Sequence = (),
    scene_name: str = "",
    progress: Callable[[int, int, int], None] | None = None,
    jobs: int = 1,
) -> FacePlans:
    """Plan the chosen faces of a part in its own frame (:func:`plan_part` without the plan file).

    Parameters as for :func:`plan_part`.
    """
    options = options or PlanOptions()
    if not part.faces:
        raise PlanningError(f"{part.path or 'part'}: the part has no faces to plan")
    chosen = list(dict.fromkeys(int(f) for f in faces)) if faces else [f.id for f in part.faces]
    for fid in chosen:
        part.face(fid)  # raises with the list of ids
    warnings: list[str] = []
    diag = part.diagonal_mm
    if diag > options.max_extent_ratio * sensor.standoff_max_mm:
        message = (
            f"the part spans {diag:.0f} mm, {diag / sensor.standoff_max_mm:.0f} times the sensor's far field "
            f"({sensor.standoff_max_mm:g} mm) (file unit {part.unit_name}, factor {part.unit_factor_mm:g}); check the units"
        )
        if not options.allow_large:
            raise PlanningError(f"{part.path or 'part'}: {message}, or allow large parts explicitly")
        warnings.append(message)
    elif diag < 0.01 * sensor.standoff_min_mm:
        warnings.append(f"the part spans only {diag:.4f} mm; check the file's units")
    reach = Reach()
    if options.reach == "sphere":
        voxels = part_voxels(part, options.voxel_mm)
        center, radius = voxels.bounding_sphere
        reach = Reach(center_mm=center, radius_mm=radius)
    if scene_objects and not options.occlusion:
        warnings.append("the scene's objects are ignored: occlusion handling is off")
    placed, scene, turned = part_scene(part, options, scene_objects, scene_name)
    if turned:
        shown = ", ".join(str(i) for i in turned[:12]) + (", ..." if len(turned) > 12 else "")
        warnings.append(f"{len(turned)} faces turned to face outwards (the file does not say which side is outside): {shown}")
    workers = worker_count(jobs, len(chosen))
    if workers > 1:
        outcomes = plan_in_workers(part, sensor, options, chosen, reach, scene_objects, scene_name, workers)
    else:
        cache = _NLPCache(sensor, options)
        outcomes = ((k, plan_one_face(placed, fid, sensor, options, reach, cache, scene)) for k, fid in enumerate(chosen))
    results: list = [None] * len(chosen)
    for done, (k, outcome) in enumerate(outcomes, 1):
        results[k] = outcome
        if progress is not None:
            progress(done, len(chosen), chosen[k])
    face_plans = [r for r in results if isinstance(r, FacePlan)]
    warnings += [f"face {fid} not planned: {r}" for fid, r in zip(chosen, results) if not isinstance(r, FacePlan)]
    return FacePlans(placed, tuple(face_plans), scene, reach, turned, tuple(warnings), tuple(chosen))


def plan_part(
    part,
    sensor: Sensor,
    options: PlanOptions | None = None,
    *,
    faces: Sequence[int] | None = None,
    pose: np.ndarray | None = None,
    scene_objects: Sequence = (),
    scene_name: str = "",
    progress: Callable[[int, int, int], None] | None = None,
    jobs: int = 1,
) -> Plan:
    """Plan the digitization of a part.

    Parameters
    ----------
    part : scanplan.cad.part.Part
    sensor : Sensor
    options : PlanOptions, optional
    faces : sequence of int, optional
        Face ids to plan; all faces by default. The whole part still forms the
        voxel model and the reach sphere.
    pose : (4, 4) float, optional
        Part-to-machine transform; the plan is then given in the machine frame.
    scene_objects : sequence of BoxObject, CylinderObject, MeshObject
        What stands around the part (table, fixture, clamps), in the part's frame
        (:func:`scanplan.visibility.scene.read_scene_objects`); with
        ``options.occlusion`` they hide surfaces and stop the head like the part.
    scene_name : str
    progress : callable, optional
        Called as ``progress(done, total, face_id)`` after each face.
    jobs : int
        Worker processes planning faces side by side (0: one per core); the
        plan is the same whatever their number (:mod:`scanplan.planning.workers`).

    Returns
    -------
    Plan
    """
    options = options or PlanOptions()
    matrix = np.eye(4) if pose is None else np.asarray(pose, dtype=float)
    if pose is not None:
        part.transformed(matrix)  # validates the pose as a rigid motion
    planned = plan_faces(part, sensor, options, faces=faces, scene_objects=scene_objects, scene_name=scene_name,
                         progress=progress, jobs=jobs)
    face_plans, reach, scene, turned = planned.face_plans, planned.reach, planned.scene, planned.turned
    warnings, chosen = list(planned.warnings), list(planned.chosen)
    vps, results = face_results_from_plans(face_plans)
    if pose is not None:
        vps = [_moved(vp, matrix) for vp in vps]
    opts = {**options.to_dict(), "reach_sphere": {"center_mm": list(_vec(reach.center_mm)), "radius_mm": _r(reach.radius_mm)}}
    if scene is not None:
        opts["scene"] = {"name": scene_name, "objects": [o.name for o in scene_objects],
                         "tessellation_tol_mm": _r(scene.tessellation_tol_mm)}
    opts["faces_turned"] = list(turned)
    return assemble_plan(part, sensor, opts, matrix, pose is not None, chosen, vps, results, warnings, options.accuracy_sigma_mm)


def _moved(vp: "PlanViewpoint", matrix: np.ndarray) -> "PlanViewpoint":
    """A viewpoint carried by a rigid motion (position and frame; the scan move follows)."""
    from scanplan.frames import poses_from_frames

    frame = viewpoint_frames(vp.pose[None, :])[0]
    pos = matrix[:3, :3] @ vp.pose[:3] + matrix[:3, 3]
    pose = poses_from_frames(pos[None, :], (matrix[:3, :3] @ frame)[None], vp.pose[6])[0]
    return PlanViewpoint(pose, vp.face_id, vp.trajectory, vp.station, vp.scan_offsets_mm)


def _vec(v) -> tuple[float, float, float]:
    return tuple(_r(x) for x in v)


@dataclass(frozen=True, eq=False)
class PlanViewpoint:
    """A viewpoint as assembled into a plan: pose, owner face, trajectory key, scan move."""

    pose: np.ndarray
    face_id: int
    trajectory: tuple
    station: int
    scan_offsets_mm: np.ndarray


@dataclass(frozen=True, eq=False)
class FaceResult:
    """Predicted accuracy of one face: its bitmap cells' best variance and viewpoint (plan-wide index)."""

    face_id: int
    bitmap: object
    best_variance_mm2: np.ndarray
    best_viewpoint: np.ndarray
    uncovered: tuple
    regions: int
    reason: np.ndarray


def face_results_from_plans(face_plans: Sequence[FacePlan]) -> tuple[list[PlanViewpoint], list[FaceResult]]:
    """Order the faces' viewpoints by trajectory and station, with plan-wide indices."""
    vps: list[PlanViewpoint] = []
    results: list[FaceResult] = []
    for fp in face_plans:
        groups: dict[tuple[int, int], list[int]] = {}
        for i, vp in enumerate(fp.viewpoints):
            groups.setdefault(vp.pass_key, []).append(i)
        local_to_global = np.full(len(fp.viewpoints) + 1, -1)
        for key in sorted(groups):
            for i in sorted(groups[key], key=lambda i: fp.viewpoints[i].station):
                vp = fp.viewpoints[i]
                local_to_global[i] = len(vps)
                vps.append(PlanViewpoint(vp.pose, fp.face_id, (fp.face_id, *key), vp.station, vp.scan_offsets_mm))
        best = np.where(fp.best_viewpoint >= 0, local_to_global[fp.best_viewpoint], -1)
        results.append(FaceResult(fp.face_id, fp.bitmap, fp.best_variance_mm2, best, fp.uncovered, fp.regions, fp.reason))
    return vps, results


def assemble_plan(part, sensor, options: dict, matrix, machine: bool, chosen, vps: Sequence[PlanViewpoint],
                  results: Sequence[FaceResult], warnings, spec: float | None) -> Plan:
    """Gather viewpoints and per-face predictions into a :class:`Plan`."""
    viewpoints: list[Viewpoint] = []
    trajectories: list[Trajectory] = []
    uncovered: list[Uncovered] = []
    summaries: list[FaceSummary] = []
    # predicted statistics per viewpoint, over the cells it measures best
    n = len(vps)
    acc_w = np.zeros(n)
    acc_s = np.zeros(n)
    acc_max = np.full(n, -np.inf)
    for fr in results:
        mine = fr.best_viewpoint >= 0
        idx = fr.best_viewpoint[mine]
        sig = np.sqrt(fr.best_variance_mm2[mine])
        w = fr.bitmap.weights[mine]
        np.add.at(acc_w, idx, w)
        np.add.at(acc_s, idx, w * sig)
        np.maximum.at(acc_max, idx, sig)
    traj_ids: dict[tuple, int] = {}
    members: dict[int, list[int]] = {}
    for gi, vp in enumerate(vps):
        tid = traj_ids.setdefault(vp.trajectory, len(traj_ids))
        members.setdefault(tid, []).append(gi)
        frame = viewpoint_frames(vp.pose[None, :])[0]
        has = acc_w[gi] > 0
        viewpoints.append(
            Viewpoint(
                index=gi,
                face_id=int(vp.face_id),
                trajectory_id=tid,
                station=len(members[tid]) - 1,
                position_mm=_vec(vp.pose[:3]),
                phi_deg=_r(vp.pose[3]),
                theta_deg=_r(vp.pose[4]),
                psi_deg=_r(vp.pose[5]),
                gamma_deg=_r(vp.pose[6]),
                boresight=_vec(frame[:, 2]),
                sweep_axis=_vec(frame[:, 1]),
                travel_axis=_vec(frame[:, 0]),
                scan_start_mm=_r(vp.scan_offsets_mm[0]),
                scan_end_mm=_r(vp.scan_offsets_mm[1]),
                mean_sigma_mm=_opt(acc_s[gi] / acc_w[gi]) if has else None,
                max_sigma_mm=_opt(acc_max[gi]) if has else None,
                area_mm2=_r(acc_w[gi], 6),
            )
        )
    for key, tid in traj_ids.items():
        face_id = int(key[0])
        region = int(key[1]) if len(key) > 1 else 0
        band = int(key[2]) if len(key) > 2 else 0
        trajectories.append(Trajectory(tid, face_id, region, band, tuple(members[tid])))
    total_area = meeting_area = sig_sum = sig_w = 0.0
    sig_max = -math.inf
    by_reason = {r: 0.0 for r in REASONS}
    for fr in results:
        w = fr.bitmap.weights
        sigma = np.sqrt(fr.best_variance_mm2)
        measured = np.isfinite(sigma)
        ok = measured & ((sigma <= spec * (1 + 1e-9)) if spec is not None else True)
        area = float(w.sum())
        share = float(w[ok].sum() / area)
        digitizable = np.isin(fr.reason, ("", "not_covered")) | ok
        dig_share = float(w[ok & digitizable].sum() / w[digitizable].sum()) if w[digitizable].sum() > 0 else 1.0
        for u in fr.uncovered:
            uncovered.append(
                Uncovered(u.face_id, u.reason, _r(u.area_mm2, 6), _r(u.share),
                          tuple(tuple((_r(p[0]), _r(p[1])) for p in loop) for loop in u.loops_uv))
            )
            by_reason[u.reason] += u.area_mm2
        summaries.append(
            FaceSummary(
                face_id=fr.face_id,
                area_mm2=_r(area, 6),
                share_meeting_spec=_r(share),
                digitizable_share_meeting_spec=_r(dig_share),
                mean_sigma_mm=_opt(float(np.average(sigma[measured], weights=w[measured]))) if measured.any() else None,
                max_sigma_mm=_opt(float(sigma[measured].max())) if measured.any() else None,
                regions=int(fr.regions),
                viewpoints=int(np.count_nonzero([vp.face_id == fr.face_id for vp in vps])),
            )
        )
        total_area += area
        meeting_area += share * area
        if measured.any():
            sig_sum += float(sigma[measured] @ w[measured])
            sig_w += float(w[measured].sum())
            sig_max = max(sig_max, float(sigma[measured].max()))
    summary = {
        "faces": len(results),
        "trajectories": len(trajectories),
        "viewpoints": len(viewpoints),
        "area_mm2": _r(total_area, 6),
        "share_meeting_spec": _r(meeting_area / total_area if total_area > 0 else 0.0),
        "mean_sigma_mm": _opt(sig_sum / sig_w) if sig_w > 0 else None,
        "max_sigma_mm": _opt(sig_max) if sig_w > 0 else None,
        "uncovered_mm2": {r: _r(a, 6) for r, a in by_reason.items() if a > 0},
    }
    sensor_dict = json.loads(json.dumps(asdict(sensor), default=lambda o: list(o) if isinstance(o, tuple) else str(o)))
    return Plan(
        frame_name="machine" if machine else "part",
        part_to_frame=tuple(tuple(_r(x) for x in row) for row in np.asarray(matrix)),
        part={
            "path": part.path.replace("\\", "/").rsplit("/", 1)[-1] if part.path else "",
            "sha256": part.sha256,
            "system": part.system,
            "file_unit": part.unit_name,
            "unit_factor_mm": part.unit_factor_mm,
            "faces_planned": [int(f) for f in chosen],
        },
        sensor=sensor_dict,
        options=options,
        viewpoints=tuple(viewpoints),
        trajectories=tuple(trajectories),
        uncovered=tuple(uncovered),
        faces=tuple(summaries),
        summary=summary,
        warnings=tuple(warnings),
    )
