"""Plans of bundled parts, checked by an independent recomputation from the plan file.

The recomputation uses only the plan file's explicit fields (position, the unit
axes, the scanning move) and the sensor's published model, written here from
scratch: a point is measured by a viewpoint when the point's laser plane is
reached during the move (the sensor slides along its travel axis between
``scan_start_mm`` and ``scan_end_mm``), the point is inside the fan and the depth of
field, and the incidence in and across the laser plane is within the limits.
Points are drawn uniformly on every face, independently of the planner's bitmap.
Plans made among obstacles (the default) are recomputed with the sight lines cast
by Embree through trimesh on a tessellation of the test's own (tests/ray_check.py),
with the planner's beam of finite width.
"""

import json
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest

from scanplan import load_part
from scanplan.plan import read_plan
from scanplan.planning.options import PlanOptions
from scanplan.planning.part import plan_part
from scanplan.sensor import load_sensor

from ray_check import RayCheck

PARTS = Path(__file__).resolve().parents[1] / "data" / "parts"
SENSOR = load_sensor("nrcc")
#: The planner's beam: a sight line counts as free when a beam this wide converging
#: on the point is (formulations/occlusion_cuts.md, section 7a).
BEAM_MM = 0.5


def load(name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_part(PARTS / name)


def paper_variance(d, alpha, beta):
    """Prieto et al. (1999), section 3.2."""
    return 6e-10 * d**2 - 2.22e-7 * d + 2.416e-5 + 3e-6 * np.exp(0.07 * np.abs(alpha)) + 4e-6 * np.exp(0.0415 * np.abs(beta))


def recompute(plan_dict, points, normals, rays=None):
    """Best variance of each point over the plan's viewpoints (module docstring).

    With ``rays`` (a :class:`ray_check.RayCheck`), a point counts for a viewpoint
    only if the segment from the sensor, slid into the point's laser plane, is free."""
    best = np.full(points.shape[0], np.inf)
    for vp in plan_dict["viewpoints"]:
        c = np.array(vp["position_mm"])
        t, s, b = (np.array(vp[k]) for k in ("travel_axis", "sweep_axis", "boresight"))
        along = (points - c) @ t
        reach = (along >= vp["scan_start_mm"] - 1e-6) & (along <= vp["scan_end_mm"] + 1e-6)
        ray = points - (c + np.outer(along, t))
        rs, rb = ray @ s, ray @ b
        d = np.hypot(rs, rb)
        fan = np.degrees(np.abs(np.arctan2(rs, rb)))
        rho = ray / d[:, None]
        # incidence: the normal projected on the laser plane span(s, b) and on span(rho, t)
        ns, nb, nt = normals @ s, normals @ b, normals @ t
        alpha = np.degrees(np.arctan2(ns * (rho @ b) - nb * (rho @ s), -(ns * (rho @ s) + nb * (rho @ b))))
        n_rho = -(normals * rho).sum(axis=1)
        beta = np.degrees(np.arctan2(nt, n_rho))
        ok = (
            reach
            & (rb > 0)
            & (fan <= vp["gamma_deg"] / 2 + 1e-6)
            & (d >= SENSOR.standoff_min_mm - 1e-6)
            & (d <= SENSOR.standoff_max_mm + 1e-6)
            & (np.abs(alpha) <= SENSOR.alpha_max_deg + 1e-6)
            & (np.abs(beta) <= SENSOR.beta_max_deg + 1e-6)
            & (n_rho > 0)
        )
        if rays is not None and np.any(ok):
            idx = np.flatnonzero(ok)
            ok[idx[rays.blocked(c + np.outer(along[idx], t), points[idx], beam_mm=BEAM_MM)]] = False
        var = np.where(ok, paper_variance(d, alpha, beta), np.inf)
        best = np.minimum(best, var)
    return best


@pytest.fixture(scope="module", params=["BoredCube.igs", "cube_cylinder.igs", "pocket_rib.igs", "freeform_hood.igs"])
def planned(request, tmp_path_factory):
    part = load(request.param)
    plan = plan_part(part, SENSOR, PlanOptions())
    path = tmp_path_factory.mktemp("plans") / "plan.json"
    plan.write_json(path)
    return part, json.loads(path.read_text()), plan


def test_every_face_is_covered_on_99_percent_of_its_digitizable_area(planned):
    part, d, _ = planned
    from scanplan.geometry.nurbs import surface_normals

    predicted = {f["face_id"]: f for f in d["faces"]}
    rays = RayCheck(part, (), 0.02) if d["options"]["occlusion"] else None
    turned = set(d["options"]["faces_turned"])
    for face in part.faces:
        uv, pts = face.sample(600, seed=7)
        nrm = surface_normals(face.surface, uv[:, 0], uv[:, 1]) * (-1 if face.id in turned else 1)
        var = recompute(d, pts, nrm, rays)
        share = np.isfinite(var).mean()
        pf = predicted[face.id]
        # the plan's own prediction agrees with the independent recomputation, to within the sampling and a row
        # and a half of the plan's bitmap cells (its default spacing, options.py): on a small face a measured
        # region's edge shifted by one row of cells (the bore walls of BoredCube: 0.5 mm cells, 5 % of the face)
        spacing = float(np.clip(np.sqrt(face.area_mm2 / 4000.0), 0.5, 4.0))
        tol = max(0.04, 1.5 * spacing / np.sqrt(face.area_mm2))
        assert share == pytest.approx(pf["share_meeting_spec"], abs=tol), face.id
        # and meets the goal on the digitizable area (uncovered regions are reported)
        unreachable = sum(u["area_mm2"] for u in d["uncovered"] if u["face_id"] == face.id and u["reason"] != "not_covered")
        digitizable = 1 - unreachable / face.area_mm2
        # (within the same tolerance: the edge of the measured region on the bitmap against random samples)
        assert share >= 0.99 * digitizable - max(0.03, tol), face.id


def test_predicted_sigma_is_the_models_and_never_below_its_floor(planned):
    _, d, _ = planned
    floor = np.sqrt(paper_variance(185.0, 0.0, 0.0))
    for vp in d["viewpoints"]:
        p = vp["predicted"]
        if p["mean_sigma_mm"] is None:
            continue
        assert floor - 1e-9 <= p["mean_sigma_mm"] <= p["max_sigma_mm"]
        assert p["max_sigma_mm"] <= np.sqrt(paper_variance(240.0, 35.0, 35.0)) + 1e-9


def test_a_wall_seen_only_beyond_35_degrees_is_measured_from_its_free_lines():
    """pocket_rib's wall y = 40 (facing +y) under the rim across the pocket (y = 80, z = 40): its cells below
    z = 11 are seen only along lines rising atan(29 / 40) = 36 degrees or more, which keep both incidence
    limits only with the laser plane turned diagonally (a roll). The planner's quick test (lines up to 35
    degrees) calls them all hidden; the floor stations (formulations/occlusion_cuts.md 7a) measure them."""
    from scanplan.geometry.nurbs import surface_normals
    from scanplan.planning.occlusion import hidden_cells
    from scanplan.visibility.scene import Scene

    part = load("pocket_rib.igs")
    plan = plan_part(part, SENSOR, PlanOptions(), faces=[101])
    face = next(f for f in part.faces if f.id == 101)
    uv, pts = face.sample(2000, seed=3)
    nrm = surface_normals(face.surface, uv[:, 0], uv[:, 1])
    assert np.allclose(nrm, [0.0, 1.0, 0.0], atol=1e-9) and np.allclose(pts[:, 1], 40.0, atol=1e-6)
    low = (pts[:, 2] < 11.0) & (pts[:, 0] > 30.0) & (pts[:, 0] < 70.0)  # away from the pocket's ends
    assert hidden_cells(Scene.from_part(part), SENSOR, pts[low], nrm[low]).all()
    var = recompute(json.loads(plan.to_json()), pts[low], nrm[low], RayCheck(part, (), 0.02))
    assert np.isfinite(var).mean() >= 0.9


def test_plan_file_is_valid_and_reads_back_equal(planned, tmp_path):
    _, d, plan = planned
    path = tmp_path / "again.json"
    plan.write_json(path)
    assert read_plan(path) == plan
    assert d["schema_version"] == "1.0"


def test_same_part_same_plan_file_byte_for_byte():
    # once in this process, once read again and planned by two fresh worker processes, faces in another order
    part = load("BoredCube.igs")
    a = plan_part(part, SENSOR, PlanOptions()).to_json()
    calls = []
    b = plan_part(load("BoredCube.igs"), SENSOR, PlanOptions(), jobs=2,
                  progress=lambda done, n, fid: calls.append((done, n, fid))).to_json()
    assert a == b
    assert [c[0] for c in calls] == list(range(1, len(part.faces) + 1)) and {c[1] for c in calls} == {len(part.faces)}
    assert sorted(c[2] for c in calls) == sorted(part.face_ids)


def test_cli_plan_writes_a_plan_and_a_summary(tmp_path):
    out = tmp_path / "p.json"
    res = subprocess.run(
        [sys.executable, "-m", "scanplan", "plan", str(PARTS / "pocket_rib.igs"), "-o", str(out), "--quiet", "--jobs", "2"],
        capture_output=True, text=True, timeout=600,
    )
    assert res.returncode == 0, res.stderr
    assert "viewpoints" in res.stdout and "predicted mean sigma" in res.stdout
    ordered = read_plan(out)
    assert ordered.summary["viewpoints"] > 0
    # the CLI orders the trajectories and frees the moves between scans in the part's scene
    assert ordered.sequence is not None and ordered.sequence["moves"]
    assert all(m["free"] for m in ordered.sequence["moves"])
    assert ordered.sequence["scan_time_s"] <= ordered.sequence["file_order_scan_time_s"] + 1e-9


def test_cli_plan_bad_input_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "bad.igs"
    bad.write_text("this is not an IGES file\n")
    res = subprocess.run([sys.executable, "-m", "scanplan", "plan", str(bad), "-o", str(tmp_path / "x.json")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 2
    assert len(res.stderr.strip().splitlines()) == 1 and "bad.igs" in res.stderr
    assert not (tmp_path / "x.json").exists()
    res = subprocess.run([sys.executable, "-m", "scanplan", "plan", str(PARTS / "hammer.iges"), "-o", str(tmp_path / "h.json")],
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 2 and "units" in res.stderr and len(res.stderr.strip().splitlines()) == 1
