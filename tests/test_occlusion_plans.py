"""Plans among obstacles, checked independently of the planner's own scene code.

On parts with occluding features (the bored and bossed cubes, the designed
pocket-and-rib part on its table and clamp, blades of the impeller) every cell a
plan counts as measured is checked with Embree rays cast through trimesh on a
tessellation of its own (another tolerance) with the objects rebuilt by trimesh;
every pose, every scanning move and the moves between consecutive scans sampled
at 1 mm are checked against a python-fcl scene built here, with the head box
placed by scipy's z-y-z rotation.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from scanplan.cad.part import load_part
from scanplan.planning.moves import path_samples, plan_move
from scanplan.planning.options import PlanOptions
from scanplan.planning.part import plan_faces, plan_part
from scanplan.planning.surface import plan_face
from scanplan.sensor import load_sensor
from scanplan.visibility.scene import BoxObject, Scene, read_scene_objects

from analytic_faces import plane_face
from ray_check import RayCheck, object_meshes

ROOT = Path(__file__).resolve().parents[1]
PARTS = ROOT / "data" / "parts"
SCENE = ROOT / "data" / "scenes" / "pocket_rib_table_clamp.toml"
SENSOR = load_sensor("nrcc")

#: (part, faces to plan or None for all, scene file or None)
CASES = {
    "BoredCube": ("BoredCube.igs", None, None),
    "cube_cylinder": ("cube_cylinder.igs", None, None),
    "pocket_rib": ("pocket_rib.igs", None, SCENE),
    # the hub between two blades, a blade's two sides and its tip, the bore
    "impeller": ("impeller.igs", (31, 61, 363, 435, 867, 1383), None),
}


def _load(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_part(PARTS / name)


# ----------------------------------------------------------------------------- independent checks


def _rotation(pose: np.ndarray) -> np.ndarray:
    return Rotation.from_euler("ZYZ", pose[3:6], degrees=True).as_matrix()


class Checker:
    """Embree rays (tests/ray_check.py) and python-fcl collisions on geometry built here."""

    def __init__(self, part, objects, tolerance_mm: float) -> None:
        import fcl

        self.fcl = fcl
        self.sight = RayCheck(part, objects, tolerance_mm)
        mesh = self.sight.mesh
        bvh = fcl.BVHModel()
        bvh.beginModel(len(mesh.vertices), len(mesh.faces))
        bvh.addSubModel(np.asarray(mesh.vertices, float), np.asarray(mesh.faces, np.int32))
        bvh.endModel()
        self.obstacles = [fcl.CollisionObject(bvh, fcl.Transform())]
        for obj in objects:
            rot, center = obj.fcl_pose()
            geom = fcl.Box(*obj.size_mm) if obj.kind == "box" else fcl.Cylinder(obj.radius_mm, obj.length_mm)
            self.obstacles.append(fcl.CollisionObject(geom, fcl.Transform(rot, center)))

    def blocked(self, sources: np.ndarray, targets: np.ndarray) -> np.ndarray:
        return self.sight.blocked(sources, targets)

    def head_collides(self, poses: np.ndarray) -> np.ndarray:
        box = SENSOR.head_box_mm
        out = np.zeros(len(poses), dtype=bool)
        head = self.fcl.Box(*box.size)
        request = self.fcl.CollisionRequest()
        for i, pose in enumerate(poses):
            rot = _rotation(pose)
            obj = self.fcl.CollisionObject(head, self.fcl.Transform(rot, pose[:3] + rot @ np.asarray(box.offset)))
            out[i] = any(self.fcl.collide(obj, o, request, self.fcl.CollisionResult()) for o in self.obstacles)
        return out


def _slid(pose: np.ndarray, offsets: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Sensor positions of a scanning move when its laser plane holds each point."""
    t = _rotation(pose)[:, 0]
    along = np.clip((points - pose[:3]) @ t, offsets[0], offsets[1])
    return pose[:3] + along[:, None] * t


def _move_poses(pose: np.ndarray, offsets: np.ndarray, step_mm: float = 1.0) -> np.ndarray:
    t = _rotation(pose)[:, 0]
    s = np.linspace(offsets[0], offsets[1], max(2, int(np.ceil((offsets[1] - offsets[0]) / step_mm)) + 1))
    out = np.tile(pose, (s.size, 1))
    out[:, :3] += s[:, None] * t
    return out


# ----------------------------------------------------------------------------- the parts


@pytest.fixture(scope="module", params=sorted(CASES))
def planned(request):
    name, faces, scene_file = CASES[request.param]
    part = _load(name)
    objects = read_scene_objects(scene_file)[1] if scene_file else ()
    result = plan_faces(part, SENSOR, PlanOptions(), faces=faces, scene_objects=objects)
    tol = 0.5 * result.scene.tessellation_tol_mm
    return request.param, result, Checker(result.part, objects, tol)


def test_no_measured_cell_is_blocked(planned):
    name, result, check = planned
    measured = blocked = 0
    for fp in result.face_plans:
        cells = np.flatnonzero(fp.best_viewpoint >= 0)
        for i in np.unique(fp.best_viewpoint[cells]):
            vp = fp.viewpoints[i]
            own = cells[fp.best_viewpoint[cells] == i]
            p = fp.bitmap.points[own]
            hit = check.blocked(_slid(vp.pose, vp.scan_offsets_mm, p), p)
            measured += own.size
            blocked += int(hit.sum())
    assert measured > 0, f"{name}: nothing measured"
    assert blocked == 0, f"{name}: {blocked} of {measured} measured cells are blocked"


def test_no_pose_or_scanning_move_collides(planned):
    name, result, check = planned
    vps = [vp for fp in result.face_plans for vp in fp.viewpoints]
    assert vps, f"{name}: no viewpoints"
    poses = np.vstack([_move_poses(vp.pose, vp.scan_offsets_mm) for vp in vps])
    hits = check.head_collides(poses)
    assert not hits.any(), f"{name}: {hits.sum()} of {len(poses)} sampled head poses collide"


def test_moves_between_scans_are_free_at_1_mm(planned):
    name, result, check = planned
    vps = [vp for fp in result.face_plans for vp in fp.viewpoints]
    scans = [_move_poses(vp.pose, vp.scan_offsets_mm) for vp in vps]
    for a, b in zip(scans[:-1], scans[1:]):
        move = plan_move(result.scene, SENSOR, a[-1], b[0], step_mm=1.0)
        assert move.free, f"{name}: a move between scans was not freed"
        poses, _, _ = path_samples(SENSOR, move.waypoints[:, :3], a[-1], b[0], 1.0)
        hits = check.head_collides(poses)
        assert not hits.any(), f"{name}: a move collides at {hits.sum()} of {len(poses)} samples"


def test_blocked_area_is_reported_occluded(planned):
    name, result, _ = planned
    occluded = sum(r.area_mm2 for fp in result.face_plans for r in fp.uncovered if r.reason == "occluded")
    if name == "cube_cylinder":
        return  # nothing hidden on the boss from every side: checked on the other parts
    assert occluded > 0, f"{name}: expected hidden surface to be reported occluded"


# ----------------------------------------------------------------------------- a wall beside a plate


def test_a_shelf_over_a_plate_hides_what_it_hides():
    """A plate 100 x 40 mm under a low shelf over its strip y > 25 mm.

    Planned without the scene, the accuracy estimate counts cells that the shelf
    hides; with it, every measured cell is free, the strip no sight line within
    the incidence limits reaches is reported occluded, and the accuracy the
    detours cost is reported."""
    face = plane_face(100.0, 40.0)
    shelf = BoxObject("shelf", [140.0, 35.0, 4.0], [50.0, 42.5, 12.0])  # y in [25, 60], z in [10, 14]
    wall = shelf
    part_tri = np.array([[[0, 0, 0], [100, 0, 0], [100, 40, 0]], [[0, 0, 0], [100, 40, 0], [0, 40, 0]]], float)
    scene = Scene(part_tri.reshape(-1, 3), np.arange(6).reshape(2, 3), np.full(2, face.id), (wall,), 0.01)
    plain = plan_face(face, SENSOR, PlanOptions(reach="none"))
    among = plan_face(face, SENSOR, PlanOptions(reach="none"), scene=scene)
    rays = trimesh.ray.ray_pyembree.RayMeshIntersector(object_meshes([wall])[0])

    def blocked_share(fp):
        cells = np.flatnonzero(fp.best_viewpoint >= 0)
        hit = np.zeros(cells.size, dtype=bool)
        for k, c in enumerate(cells):
            vp = fp.viewpoints[fp.best_viewpoint[c]]
            p = fp.bitmap.points[c][None]
            src = _slid(vp.pose, vp.scan_offsets_mm, p)
            hit[k] = rays.intersects_any(src, p - src)[0]
        return hit.mean() if cells.size else 0.0

    assert blocked_share(plain) > 0.05
    assert blocked_share(among) == 0.0
    occluded = sum(r.area_mm2 for r in among.uncovered if r.reason == "occluded")
    assert occluded > 0
    lost = [vp.objective_mm2 - vp.objective_free_mm2 for vp in among.viewpoints]
    assert min(lost) >= -1e-9  # a detour never improves the objective


def test_plan_file_records_scene_and_turned_faces(tmp_path):
    part = _load("pocket_rib.igs")
    _, objects = read_scene_objects(SCENE)
    plan = plan_part(part, SENSOR, PlanOptions(), faces=[part.faces[0].id], scene_objects=objects, scene_name="table")
    assert plan.options["scene"]["objects"] == [o.name for o in objects]
    assert plan.options["occlusion"] is True
    assert plan.options["faces_turned"] == []
