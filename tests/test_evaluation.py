"""Point-to-CAD distances against a brute-force dense reference, statistics, coverage,
per-surface selection, scan time and the CLI commands.

The reference distance of a point to a trimmed face is found without Newton's
method: the face's parameter rectangle is sampled on a grid (kept where the
trim test says inside) and its trim polylines, mapped on the surface, are
sampled densely; the best sample is then refined by repeatedly re-sampling a
shrinking window around it, on the grid and along the boundary.
"""

from __future__ import annotations

import json
import warnings
from types import SimpleNamespace

import numpy as np
import pytest

from analytic_faces import plane_face
from scanplan.cad.part import Part, load_part
from scanplan.cloud import PointCloud, read_cloud
from scanplan.plan import read_plan
from scanplan.evaluation import (
    EvaluationOptions,
    evaluate,
    model_index,
    project_points,
    select_points,
)
from scanplan.geometry.nurbs import surface_normals, surface_points
from scanplan.mesh import tessellate_faces
from scanplan.plan import Trajectory
from scanplan.sensor import load_sensor
from scanplan.simulation import scan_time_s


class BruteFace:
    """Dense-sampling reference for the distance to one trimmed face."""

    def __init__(self, face, n: int = 160, per_segment: int = 24) -> None:
        self.face = face
        u0, u1, v0, v1 = face.surface.domain
        self.box = np.array([u0, u1, v0, v1])
        self.cell = np.array([(u1 - u0) / n, (v1 - v0) / n])
        u, v = np.meshgrid(np.linspace(u0, u1, n + 1), np.linspace(v0, v1, n + 1), indexing="ij")
        uv = np.column_stack([u.ravel(), v.ravel()])
        uv = uv[face.domain.contains(uv)]
        self.uv, self.xyz = uv, surface_points(face.surface, uv[:, 0], uv[:, 1])
        self.a = np.vstack([loop for loop in face.domain.loops])
        self.b = np.vstack([np.roll(loop, -1, axis=0) for loop in face.domain.loops])
        t = np.linspace(0, 1, per_segment + 1)
        q = self.a[:, None] + t[None, :, None] * (self.b - self.a)[:, None]
        self.bt = t
        self.bxyz = surface_points(face.surface, q[..., 0].ravel(), q[..., 1].ravel()).reshape(len(self.a), -1, 3)

    def coarse(self, p: np.ndarray) -> float:
        return min(np.linalg.norm(self.xyz - p, axis=1).min(), np.linalg.norm(self.bxyz - p, axis=2).min())

    def distance(self, p: np.ndarray, levels: int = 9) -> float:
        s = self.face.surface
        best = np.inf
        if self.uv.shape[0]:
            k = int(np.argmin(np.linalg.norm(self.xyz - p, axis=1)))
            centre, half = self.uv[k], 2.0 * self.cell
            for _ in range(levels):
                g = np.linspace(-1, 1, 21)
                uu, vv = np.meshgrid(centre[0] + g * half[0], centre[1] + g * half[1], indexing="ij")
                uv = np.column_stack([uu.ravel(), vv.ravel()])
                uv = uv[(uv[:, 0] >= self.box[0]) & (uv[:, 0] <= self.box[1]) & (uv[:, 1] >= self.box[2]) & (uv[:, 1] <= self.box[3])]
                uv = uv[self.face.domain.contains(uv)]
                if uv.shape[0] == 0:
                    break
                d = np.linalg.norm(surface_points(s, uv[:, 0], uv[:, 1]) - p, axis=1)
                centre = uv[np.argmin(d)]
                best = min(best, d.min())
                half = half / 5.0
        # along the boundary: the best segment and its neighbours, shrinking windows in t
        d = np.linalg.norm(self.bxyz - p, axis=2)
        seg, j = np.unravel_index(np.argmin(d), d.shape)
        n_seg = len(self.a)
        for cand in {int(seg), (int(seg) - 1) % n_seg, (int(seg) + 1) % n_seg}:
            centre, half = (self.bt[j] if cand == seg else (1.0 if cand == (seg - 1) % n_seg else 0.0)), 1.0 / 12
            a, b = self.a[cand], self.b[cand]
            for _ in range(levels + 2):
                t = np.clip(centre + np.linspace(-1, 1, 41) * half, 0, 1)
                q = a + t[:, None] * (b - a)
                dd = np.linalg.norm(surface_points(s, q[:, 0], q[:, 1]) - p, axis=1)
                centre = t[np.argmin(dd)]
                best = min(best, dd.min())
                half /= 8.0
        return float(best)


def brute_part_distance(brutes, p: np.ndarray) -> float:
    coarse = np.array([b.coarse(p) for b in brutes])
    near = np.flatnonzero(coarse <= coarse.min() + 3.0)
    return min(brutes[k].distance(p) for k in near)


@pytest.fixture(scope="module")
def hood():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part("data/parts/freeform_hood.igs")
    return part


def near_boundary_points(face, rng, n, spread):
    """Points near a face's trim loops: boundary points moved by up to ``spread`` mm in any direction."""
    a = np.vstack(face.domain.loops)
    b = np.vstack([np.roll(loop, -1, axis=0) for loop in face.domain.loops])
    k = rng.integers(0, len(a), n)
    uv = a[k] + rng.uniform(0, 1, (n, 1)) * (b[k] - a[k])
    base = surface_points(face.surface, uv[:, 0], uv[:, 1])
    return base + rng.normal(size=(n, 3)) * spread / np.sqrt(3)


def interior_points(face, rng, n, spread):
    u0, u1, v0, v1 = face.domain.bounds
    uv = np.column_stack([rng.uniform(u0, u1, 4 * n), rng.uniform(v0, v1, 4 * n)])
    uv = uv[face.domain.contains(uv)][:n]
    base = surface_points(face.surface, uv[:, 0], uv[:, 1])
    normal = surface_normals(face.surface, uv[:, 0], uv[:, 1])
    return base + normal * rng.uniform(-spread, spread, (len(uv), 1))


def test_single_trimmed_face_matches_brute_force(hood):
    """The hood's doubly curved top with a hole and a cut-out, alone: trims decide."""
    face = max(hood.faces, key=lambda f: len(np.vstack(f.domain.loops)))
    mesh = tessellate_faces([(face.id, face.surface, face.domain)], 1.0)
    index = model_index([face], mesh)
    rng = np.random.default_rng(5)
    pts = np.vstack([near_boundary_points(face, rng, 45, 3.0), interior_points(face, rng, 15, 2.0)])
    proj = project_points(index, pts)
    brute = BruteFace(face)
    ref = np.array([brute.distance(p) for p in pts])
    np.testing.assert_allclose(proj.distance_mm, ref, atol=1e-4)
    assert np.count_nonzero(proj.on_boundary) >= 15  # many of them are beyond the trims
    # the reported nearest points are on the face and at the reported distance
    np.testing.assert_allclose(np.linalg.norm(proj.closest_mm - pts, axis=1), proj.distance_mm, atol=1e-9)
    np.testing.assert_allclose(surface_points(face.surface, proj.uv[:, 0], proj.uv[:, 1]), proj.closest_mm, atol=1e-9)


def test_part_distances_near_edges_match_brute_force(hood):
    """Points near the edges where the hood's faces meet: the nearer face wins."""
    mesh = hood.tessellate(2.0)
    index = model_index(hood.faces, mesh)
    rng = np.random.default_rng(8)
    chosen = [hood.faces[k] for k in rng.choice(len(hood.faces), 6, replace=False)]
    pts = np.vstack([near_boundary_points(f, rng, 7, 2.0) for f in chosen])
    proj = project_points(index, pts)
    brutes = [BruteFace(f, n=120, per_segment=12) for f in hood.faces]
    ref = np.array([brute_part_distance(brutes, p) for p in pts])
    np.testing.assert_allclose(proj.distance_mm, ref, atol=1e-4)
    assert len(set(proj.face_id.tolist())) >= 4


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
