"""Plan files: schema, round trip, rejection with the failing field's path, CSV, determinism."""

import csv
import io
import json

import numpy as np
import pytest

from scanplan.cad.part import Part
from scanplan.errors import PlanFileError
from scanplan.plan import read_plan
from scanplan.planning.options import PlanOptions
from scanplan.planning.part import plan_part
from scanplan.sensor import load_sensor

from analytic_faces import cylinder_face, plane_face

SENSOR = load_sensor("nrcc")


@pytest.fixture(scope="module")
def plan():
    part = Part((plane_face(100.0, 60.0, fid=5), cylinder_face(60.0, 80.0, fid=9)), path="synthetic.igs")
    return plan_part(part, SENSOR, PlanOptions(reach="none"))


def test_round_trip_is_equal(plan, tmp_path):
    path = tmp_path / "plan.json"
    plan.write_json(path)
    back = read_plan(path)
    assert back == plan
    assert back.to_json() == path.read_text()


def test_viewpoint_axes_agree_with_euler_angles(plan):
    from scipy.spatial.transform import Rotation

    d = json.loads(plan.to_json())
    assert d["schema_version"] == "1.0" and d["units"] == {"length": "mm", "angle": "deg"}
    for vp in d["viewpoints"]:
        rot = Rotation.from_euler("ZYZ", [vp["phi_deg"], vp["theta_deg"], vp["psi_deg"]], degrees=True).as_matrix()
        assert np.allclose(rot[:, 0], vp["travel_axis"], atol=1e-7)
        assert np.allclose(rot[:, 1], vp["sweep_axis"], atol=1e-7)
        assert np.allclose(rot[:, 2], vp["boresight"], atol=1e-7)
    ids = {t["id"] for t in d["trajectories"]}
    assert all(vp["trajectory_id"] in ids for vp in d["viewpoints"])


@pytest.mark.parametrize(
    "mutate, where",
    [
        (lambda d: d["viewpoints"][0].__setitem__("theta_deg", "up"), "viewpoints/0/theta_deg"),
        (lambda d: d["viewpoints"][1]["position_mm"].pop(), "viewpoints/1/position_mm"),
        (lambda d: d.__setitem__("schema_version", "0.9"), "schema_version"),
        (lambda d: d["frame"].__setitem__("name", "world"), "frame/name"),
        (lambda d: d["trajectories"][0]["viewpoints"].append(10**6), "trajectories/0/viewpoints/"),
        (lambda d: d.pop("uncovered"), "(top level)"),
    ],
)
def test_a_file_failing_the_schema_is_rejected_with_the_field_path(plan, tmp_path, mutate, where):
    d = json.loads(plan.to_json())
    mutate(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(PlanFileError) as err:
        read_plan(path)
    assert where in str(err.value)


def test_not_json_is_a_plan_file_error(tmp_path):
    path = tmp_path / "x.json"
    path.write_text("{not json")
    with pytest.raises(PlanFileError, match="line 1"):
        read_plan(path)


def test_csv_has_one_row_per_viewpoint(plan, tmp_path):
    path = tmp_path / "vp.csv"
    plan.write_csv(path)
    rows = list(csv.DictReader(io.StringIO(path.read_text())))
    assert len(rows) == len(plan.viewpoints)
    for row, vp in zip(rows, plan.viewpoints):
        assert float(row["x_mm"]) == vp.position_mm[0]
        assert int(row["trajectory_id"]) == vp.trajectory_id


def test_same_input_gives_the_same_file_byte_for_byte(plan):
    part = Part((plane_face(100.0, 60.0, fid=5), cylinder_face(60.0, 80.0, fid=9)), path="synthetic.igs")
    again = plan_part(part, SENSOR, PlanOptions(reach="none"))
    assert again.to_json() == plan.to_json()


def test_machine_frame_plan_is_the_part_plan_moved(plan):
    from scipy.spatial.transform import Rotation

    m = np.eye(4)
    m[:3, :3] = Rotation.from_euler("xyz", [20, -35, 110], degrees=True).as_matrix()
    m[:3, 3] = [400.0, -250.0, 90.0]
    part = Part((plane_face(100.0, 60.0, fid=5), cylinder_face(60.0, 80.0, fid=9)), path="synthetic.igs")
    moved = plan_part(part, SENSOR, PlanOptions(reach="none"), pose=m)
    assert moved.frame_name == "machine"
    assert len(moved.viewpoints) == len(plan.viewpoints)
    # the predicted accuracy does not depend on where the part stands
    assert moved.summary["mean_sigma_mm"] == pytest.approx(plan.summary["mean_sigma_mm"], rel=1e-3)
    # positions relative to the part are the same
    for a, b in zip(plan.viewpoints, moved.viewpoints):
        back = np.linalg.solve(m, np.append(b.position_mm, 1.0))[:3]
        assert np.allclose(back, a.position_mm, atol=1e-6)
        assert np.allclose(m[:3, :3] @ np.array(a.boresight), b.boresight, atol=1e-8)


def test_pose_file_forms_and_bad_ones(tmp_path):
    from scanplan.errors import PlanningError
    from scanplan.planning.part import read_pose

    m = np.eye(4)
    m[:3, :3] = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]
    m[:3, 3] = [10.0, 20.0, 30.0]
    for i, data in enumerate((m.tolist(), {"matrix": m.tolist()}, {"part_to_machine": m.tolist(), "note": "cell 3"})):
        path = tmp_path / f"pose{i}.json"
        path.write_text(json.dumps(data))
        np.testing.assert_array_equal(read_pose(path), m)
    bad = {
        "keys.json": ({"pose": m.tolist()}, "key 'matrix' or 'part_to_machine', got the keys \\['pose'\\]"),
        "shape.json": (m[:3].tolist(), "4x4"),
        "scaled.json": ((2 * m).tolist(), "rigid motion"),
        "words.json": ([["a"] * 4] * 4, "4x4 matrix of numbers"),
    }
    for name, (data, match) in bad.items():
        (tmp_path / name).write_text(json.dumps(data))
        with pytest.raises(PlanningError, match=f"{name}: .*{match}"):
            read_pose(tmp_path / name)
    (tmp_path / "broken.json").write_text("[[1, 0")
    with pytest.raises(PlanningError, match="broken.json: cannot read the pose"):
        read_pose(tmp_path / "broken.json")
