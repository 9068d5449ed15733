"""Statistics of point-to-CAD distances, coverage, per-surface selection, scan time
and the CLI commands."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np
import pytest

from analytic_faces import plane_face
from scanplan.cad.part import Part
from scanplan.cloud import PointCloud, read_cloud
from scanplan.plan import read_plan
from scanplan.evaluation import EvaluationOptions, evaluate, select_points
from scanplan.mesh import tessellate_faces
from scanplan.plan import Trajectory
from scanplan.sensor import load_sensor
from scanplan.simulation import scan_time_s


def plane_part():
    return Part(faces=(plane_face(100.0, 60.0, fid=3),), path="plane")


def test_statistics_and_coverage_on_a_plane():
    part = plane_part()
    rng = np.random.default_rng(2)
    n = 20000
    xy = np.column_stack([rng.uniform(0, 50, n), rng.uniform(0, 60, n)])  # the left half of the plate
    offset = rng.normal(0, 0.01, n)
    cloud = PointCloud(np.column_stack([xy, offset]))
    ev = evaluate(cloud, part, options=EvaluationOptions(max_points=None, coverage_radius_mm=1.0))
    d = np.abs(offset)
    o = ev.overall
    np.testing.assert_allclose([o.mean_mm, o.rms_mm, o.p95_mm, o.max_mm],
                               [d.mean(), np.sqrt(np.mean(d**2)), np.percentile(d, 95), d.max()], rtol=1e-9, atol=1e-12)
    assert o.points == n and ev.faces[0].face_id == 3 and ev.faces[0].points == n
    np.testing.assert_allclose(o.area_mm2, 6000.0, rtol=1e-9)
    assert abs(o.coverage - 0.5) < 0.02  # half the plate, up to the radius along the dividing line
    # a subset gives the statistics of that subset
    sub = evaluate(cloud, part, options=EvaluationOptions(max_points=500, seed=1))
    np.testing.assert_allclose(sub.overall.mean_mm, d[sub.evaluated].mean(), rtol=1e-9)
    assert sub.evaluated.size == 500 and len(np.unique(sub.evaluated)) == 500
    # a placed part and the cloud moved with it give the same distances
    m = np.eye(4)
    c, s = np.cos(0.3), np.sin(0.3)
    m[:3, :3] = [[c, -s, 0], [s, c, 0], [0, 0, 1]]
    m[:3, 3] = [10.0, -5.0, 2.0]
    moved = evaluate(cloud.transformed(m), part, pose=m, options=EvaluationOptions(max_points=None))
    np.testing.assert_allclose(moved.projection.distance_mm, ev.projection.distance_mm, atol=1e-9)


def test_coverage_does_not_leak_through_a_thin_wall():
    """A sheet 0.1 mm thick measured on one side: the other side is not covered."""
    upper = plane_face(40.0, 40.0, fid=1)
    lower = plane_face(40.0, 40.0, fid=2, offset=(0.0, 0.0, -0.1))
    part = Part(faces=(upper, lower), path="sheet")
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(0, 40, 12000), rng.uniform(0, 40, 12000), rng.normal(0, 0.003, 12000)])
    ev = evaluate(PointCloud(pts), part, options=EvaluationOptions(coverage_radius_mm=0.5))
    by_face = {f.face_id: f for f in ev.faces}
    assert by_face[1].coverage > 0.99 and by_face[2].coverage == 0.0
    assert by_face[1].points == 12000 and by_face[2].points == 0


def test_select_points_keeps_each_trajectorys_surface():
    from scanplan.frames import euler_zyz, rotation_zyz
    from scanplan.simulation import SimulationOptions, simulate_scans

    top = plane_face(100.0, 100.0, fid=1, offset=(-50.0, -50.0, 0.0))
    step = plane_face(30.0, 100.0, fid=2, offset=(-50.0, -50.0, 20.0))  # a raised strip over x in [-50, -20]
    mesh = tessellate_faces([(f.id, f.surface, f.domain) for f in (top, step)], 1.0)
    view = np.array([-20.0, 0.0, 200.0, *euler_zyz(rotation_zyz(0.0, 180.0, 90.0)), 16.0])  # line across x
    sim = simulate_scans(load_sensor("nrcc"), np.array([view, view]), np.array([[-10.0, 10.0], [-10.0, 10.0]]),
                         [top, step], mesh, trajectory_ids=np.array([0, 1]), options=SimulationOptions(n_rays=128))
    truth = sim.cloud.face_id
    assert set(np.unique(truth[sim.viewpoint == 0])) == {1, 2}
    plan = SimpleNamespace(trajectories=[Trajectory(0, 1, 0, 0, (0,)), Trajectory(1, -1, 0, 0, (1,))])
    keep = select_points(sim.cloud, plan, mesh)
    np.testing.assert_array_equal(keep[sim.viewpoint == 0], truth[sim.viewpoint == 0] == 1)
    assert np.all(keep[sim.viewpoint == 1])


def test_scan_time_adds_scanning_and_moves():
    vp = lambda p, t, s0, s1: SimpleNamespace(position_mm=p, travel_axis=t, scan_start_mm=s0, scan_end_mm=s1)  # noqa: E731
    plan = SimpleNamespace(viewpoints=[vp((0, 0, 0), (1, 0, 0), -10, 10), vp((0, 100, 0), (0, 0, 1), 0, 30)])
    sensor = SimpleNamespace(scan_speed_mm_s=5.0, travel_speed_mm_s=50.0)
    # scanning 20 + 30 mm at 5 mm/s; the move from (10, 0, 0) to (0, 100, 0) at 50 mm/s
    assert scan_time_s(plan, sensor) == pytest.approx(50 / 5 + np.hypot(10, 100) / 50, rel=1e-12)
    assert scan_time_s(SimpleNamespace(viewpoints=[]), sensor) == 0.0


def test_evaluation_options_are_validated():
    from scanplan.errors import ScanplanError

    with pytest.raises(ScanplanError, match="max_points"):
        EvaluationOptions(max_points=0)
    with pytest.raises(ScanplanError, match="coverage_radius_mm"):
        EvaluationOptions(coverage_radius_mm=-1.0)


def test_cli_baseline_simulate_evaluate(tmp_path):
    import typer
    from typer.testing import CliRunner

    from scanplan.cli_scan import register_commands

    app = typer.Typer()
    register_commands(app)
    runner = CliRunner()
    part = "data/parts/BoredCube.igs"
    plan = tmp_path / "naive.json"
    out = runner.invoke(app, ["baseline", part, "-o", str(plan)])
    assert out.exit_code == 0, out.output
    cloud = tmp_path / "cloud.ply"
    out = runner.invoke(app, ["simulate", str(plan), part, "-o", str(cloud), "--spacing", "1.0", "--images", str(tmp_path / "img")])
    assert out.exit_code == 0, out.output
    pc = read_cloud(cloud)
    assert len(pc) > 1000 and np.all(np.isfinite(pc.sigma_mm)) and np.all(pc.trajectory_id >= 0)
    planned = {t.id for t in read_plan(plan).trajectories}
    assert ("measured no point" in out.output) == (planned != set(pc.trajectory_id.tolist()))
    assert list((tmp_path / "img").glob("*.png"))
    out = runner.invoke(app, ["evaluate", str(cloud), part, "--json", "--max-points", "3000"])
    assert out.exit_code == 0, out.output
    result = json.loads(out.output)
    assert result["points"] == len(pc) and result["evaluated"] == 3000
    # simulated noise of a few micrometres: the distances are of that size
    assert 1e-4 < result["mean_mm"] < 0.02 and result["max_mm"] < 0.1
    missing = runner.invoke(app, ["evaluate", str(tmp_path / "none.ply"), part])
    assert missing.exit_code != 0 and "cannot read" in str(missing.exception)
    # the simulated cloud is in the part's frame: registration from there stays there
    pose = tmp_path / "pose.json"
    out = runner.invoke(app, ["register", str(cloud), part, "--json", "-o", str(pose)])
    assert out.exit_code == 0, out.output
    reg = json.loads(out.output)
    assert json.loads(pose.read_text()) == reg
    np.testing.assert_allclose(reg["matrix"], np.eye(4), atol=1e-3)
    assert reg["rms_mm"] < 0.01


def test_cli_compare_json():
    import typer
    from typer.testing import CliRunner

    from scanplan.cli_scan import register_commands

    app = typer.Typer()
    register_commands(app)
    out = CliRunner().invoke(app, ["compare", "data/parts/BoredCube.igs", "--json"])
    assert out.exit_code == 0, out.output
    result = json.loads(out.output)
    for key in ("strategy", "baseline"):
        assert {"mean_mm", "rms_mm", "p95_mm", "coverage", "viewpoints", "scan_time_s"} <= set(result[key])
        assert 0 < result[key]["mean_mm"] < result[key]["p95_mm"] and 0 < result[key]["coverage"] <= 1
    assert result["ratio"] == pytest.approx(result["strategy"]["mean_mm"] / result["baseline"]["mean_mm"], rel=1e-12)
