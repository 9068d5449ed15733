"""Occlusion and collision cuts: occluded viewpoints freed, with the accuracy given up.

Truth: analytic occluders (a plate over a plane, the pocket of ``pocket_rib.igs``
whose rim sets the least elevation of a free view), a brute-force tilt scan as a
second method for the objective, Embree rays as the independent check of every
freed view, a separating axis test for the head, and linear programs for the
disjointness of convex hulls.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import linprog
from scipy.spatial.transform import Rotation

from scanplan.cad.part import load_part
from scanplan.formulations.accuracy_floor import cone_half_angle_deg
from scanplan.formulations.occlusion_cuts import (
    DetectorClearanceCut,
    derive_cuts,
    escape_direction,
    escape_directions,
    free_viewpoint,
    separating_plane,
)
from scanplan.formulations.viewpoint_nlp import ViewpointNLP
from scanplan.frames import poses_from_frames, viewpoint_frames
from scanplan.sensor import Sensor, load_sensor, measure
from scanplan.visibility import BoxObject, Scene, check_view, sightlines

from test_scene import boxes_meet, scipy_head

PARTS = Path(__file__).resolve().parents[1] / "data" / "parts"
K = 12
PLATE_EDGE_X, PLATE_BOTTOM_Z = 8.0, 100.0


@pytest.fixture(scope="module")
def sensor():
    return load_sensor("nrcc")


@pytest.fixture(scope="module")
def nlp(sensor):
    return ViewpointNLP(sensor, K)


def _plane(objects=()) -> Scene:
    v = np.array([[-150.0, -150, 0], [150, -150, 0], [150, 150, 0], [-150, 150, 0]])
    return Scene(v, np.array([[0, 1, 2], [0, 2, 3]]), np.zeros(2, dtype=int), tuple(objects), tessellation_tol_mm=0.01)


def _line():
    targets = np.column_stack([np.zeros(K), np.linspace(-10, 10, K), np.zeros(K)])
    return targets, np.tile([0.0, 0.0, 1.0], (K, 1))


@pytest.fixture(scope="module")
def plate_scene():
    # a plate over the targets, x from -30 to 8, z from 100 to 105: the view straight down is hidden
    plate = BoxObject("plate", [38.0, 100.0, 5.0], [-11.0, 0.0, 102.5])
    return _plane([plate])


def _edge_clearance(pose, targets) -> np.ndarray:
    """Signed distance between each sight line and the plate's lower edge (the line x = 8, z = 100),
    positive on the edge's +x side: for lines skew to the y axis, the distance of their xz projections."""
    d = pose[:3] - targets
    s = (PLATE_BOTTOM_Z - targets[:, 2]) / d[:, 2]
    x = targets[:, 0] + s * d[:, 0]
    return (x - PLATE_EDGE_X) * d[:, 2] / np.hypot(d[:, 0], d[:, 2])


def _sum_variance(sensor, pose, targets, normals) -> float:
    return float(np.sum(measure(sensor, pose, targets, normals).variance_mm2))


def test_cut_frees_a_view_hidden_by_a_plate(sensor, nlp, plate_scene, record_property):
    targets, normals = _line()
    first = nlp.solve(targets, normals)
    assert first.optimal
    for backend in ("fcl", "embree"):
        assert check_view(plate_scene, sensor, first.pose, targets, backend=backend).blocked.all()
    sol, report = free_viewpoint(nlp, sensor, plate_scene, targets, normals, margin_mm=1.0)
    assert sol.optimal and report.free and not report.fallback and report.rounds >= 1
    assert check_view(plate_scene, sensor, sol.pose, targets, backend="embree").free
    # every sight line passes the plate's edge by about the margin (the cuts hold the lines 1 mm
    # from witness points on the edge, across the line of the first round)
    assert _edge_clearance(sol.pose, targets).min() >= 0.98
    assert report.objective_first_mm2 == pytest.approx(first.objective)
    assert report.objective_mm2 == pytest.approx(sol.objective)
    # a second method: turn the unconstrained optimum about the target line until it clears by the margin
    pivot = targets.mean(axis=0)
    for theta in np.arange(0.0, 15.0, 0.005):
        rot = Rotation.from_euler("y", theta, degrees=True)
        pose = first.pose.copy()
        pose[:3] = pivot + rot.apply(first.pose[:3] - pivot)
        frame = rot.as_matrix() @ first.frame
        with warnings.catch_warnings():  # theta = 180 at the start: scipy sets psi = 0, still exact
            warnings.simplefilter("ignore", UserWarning)
            pose[3:6] = Rotation.from_matrix(frame).as_euler("ZYZ", degrees=True)
        if _edge_clearance(pose, targets).min() >= 1.0:
            break
    turned = _sum_variance(sensor, pose, targets, normals)
    assert first.objective < sol.objective <= turned * 1.02
    assert sol.objective > first.objective + 0.5 * (turned - first.objective)
    lost = report.objective_lost_mm2 / report.objective_first_mm2
    record_property("objective_lost_share", lost)
    print(f"plate: objective lost by the detour {100 * lost:.1f} % ({report.objective_lost_mm2:.3g} mm^2 over "
          f"{K} targets); mean sigma {np.mean(first.sigma_mm) * 1e3:.2f} -> {np.mean(sol.sigma_mm) * 1e3:.2f} um")
    assert 0 < lost < 0.2


def test_cut_frees_a_view_into_the_pocket_of_pocket_rib(sensor, nlp, record_property):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part(PARTS / "pocket_rib.igs")
    scene = Scene.from_part(part, tessellation_tol_mm=0.05)
    # a laser line across the pocket's wall x = 80 (facing -x) at depth z = 20: seen square on, the
    # line of sight runs through the block; it must rise over the opposite rim (x = 20, z = 40)
    z = 20.0
    targets = np.column_stack([np.full(K, 80.0), np.linspace(45, 75, K), np.full(K, z)])
    normals = np.tile([-1.0, 0.0, 0.0], (K, 1))
    first = nlp.solve(targets, normals)
    assert first.optimal
    assert abs(first.pose[2] - z) < 1.0  # square on: level with the line
    for backend in ("fcl", "embree"):
        assert check_view(scene, sensor, first.pose, targets, backend=backend).blocked.all()
    sol, report = free_viewpoint(nlp, sensor, scene, targets, normals)
    assert sol.optimal and report.free
    embree = check_view(scene, sensor, sol.pose, targets, backend="embree")
    assert embree.free and not embree.head_collision
    elevation = math.degrees(math.atan2(sol.pose[2] - z, 80.0 - sol.pose[0]))
    assert elevation >= math.degrees(math.atan2(40.0 - z, 60.0))
    assert elevation <= sensor.beta_max_deg + 1e-6
    lost = report.objective_lost_mm2 / report.objective_first_mm2
    record_property("objective_lost_share", lost)
    print(f"pocket_rib: elevation {elevation:.1f} deg (rim at {math.degrees(math.atan2(20, 60)):.1f}), "
          f"objective lost {100 * lost:.1f} %, mean sigma {np.mean(first.sigma_mm) * 1e3:.2f} -> "
          f"{np.mean(sol.sigma_mm) * 1e3:.2f} um, {report.rounds} round(s), {report.n_cuts} cuts")
    assert lost > 0


def test_fallback_tilts_by_the_least_free_angle(sensor, nlp, plate_scene):
    targets, normals = _line()
    sol, report = free_viewpoint(nlp, sensor, plate_scene, targets, normals, max_rounds=0,
                                 tangents=([0.0, 1.0, 0.0], [1.0, 0.0, 0.0]))
    assert report.fallback and report.free and report.rounds == 0
    # towards +x the plate ends at atan(8 / 100) = 4.6 degrees: the first step of 5 degrees is free
    assert report.tilt_deg == 5.0
    np.testing.assert_allclose(report.tilt_direction, [1.0, 0.0, 0.0])
    assert sol.optimal
    assert check_view(plate_scene, sensor, sol.pose, targets, backend="embree").free
    lean = math.degrees(math.acos(-sol.frame[:, 2] @ np.array([0.0, 0.0, 1.0])))
    assert 4.0 < lean < 6.0


def test_escape_direction_is_the_least_probed_rotation(plate_scene):
    q = np.array([0.0, 0.0, 0.0])
    found = escape_direction(plate_scene, q, q + [0.0, 0.0, 190.0], [0.0, 0.0, 1.0],
                             max_incidence_deg=35.0, exclude_tol_mm=0.05)
    assert found is not None
    direction, angle = found
    # the plate's edge is at atan(8 / 100) = 4.57 degrees towards +x; the 12 azimuths include +x
    # (the basis of the probe around +z is y, -x), and each is bisected to 2 / 64 degree
    assert math.degrees(math.atan(0.08)) - 0.01 < angle < math.degrees(math.atan(0.08)) + 2.0 / 64 + 0.01
    np.testing.assert_allclose(direction, [math.sin(math.radians(angle)), 0.0, math.cos(math.radians(angle))],
                               atol=1e-9)
    # no free direction inside a 3 degree cone
    assert escape_direction(plate_scene, q, q + [0.0, 0.0, 190.0], [0.0, 0.0, 1.0],
                            max_incidence_deg=3.0, exclude_tol_mm=0.05) is None


def test_escape_directions_probe_many_targets_at_once(plate_scene):
    # targets under the plate (x from -30 to 8, bottom at z = 100), each seen from straight above: the least
    # rotation clears the nearer edge, atan((8 - x) / 100) towards +x or atan((x + 30) / 100) towards -x
    x = np.array([0.0, -10.0, -25.0, -12.5, 5.0])
    q = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
    normals = np.tile([0.0, 0.0, 1.0], (x.size, 1))
    sources = q + [0.0, 0.0, 190.0]
    plus, minus = np.degrees(np.arctan((8.0 - x) / 100.0)), np.degrees(np.arctan((x + 30.0) / 100.0))
    least = np.minimum(plus, minus)
    sign = np.where(plus <= minus, 1.0, -1.0)
    for limit in (15.0, 8.0):  # at 8 degrees the probe's steps (2 degrees) find none for the middle two
        dirs, deg = escape_directions(plate_scene, q, sources, normals, max_incidence_deg=limit, exclude_tol_mm=0.05)
        # a free step within the limit exists where the first step past the edge (a multiple of 2) is within it
        expect = 2.0 * np.ceil(least / 2.0) <= limit
        np.testing.assert_array_equal(np.isfinite(deg), expect)
        ok = np.flatnonzero(expect)
        assert np.all(deg[ok] > least[ok] - 0.01) and np.all(deg[ok] < least[ok] + 2.0 / 64 + 0.01)
        rad = np.radians(deg[ok])
        np.testing.assert_allclose(dirs[ok], np.column_stack([sign[ok] * np.sin(rad), np.zeros(ok.size), np.cos(rad)]),
                                   atol=1e-9)
        assert np.all(np.isnan(dirs[~expect]))
        # each target alone gives what the batch gives it
        for k in range(x.size):
            one = escape_direction(plate_scene, q[k], sources[k], normals[k], max_incidence_deg=limit,
                                   exclude_tol_mm=0.05)
            assert (one is None) == (not expect[k])
            if one is not None:
                np.testing.assert_array_equal(one[0], dirs[k])
                assert one[1] == deg[k]


def test_head_cut_moves_the_head_off_a_block(sensor, nlp):
    targets, normals = _line()
    first = nlp.solve(targets, normals)
    # a block where the head stands when looking straight down (the machine's column, say)
    block = BoxObject("column", [310.0, 400.0, 200.0], [-145.0, 0.0, 300.0])
    scene = _plane([block])
    want = lambda pose: boxes_meet(*scipy_head(sensor, pose), block.center_mm, block.rotation.T, 0.5 * block.size_mm)  # noqa: E731
    assert want(first.pose)
    assert check_view(scene, sensor, first.pose, targets).head_collision
    sol, report = free_viewpoint(nlp, sensor, scene, targets, normals)
    assert sol.optimal and report.free and not report.head_collision
    assert not want(sol.pose)
    assert check_view(scene, sensor, sol.pose, targets, backend="embree").free
    assert report.objective_lost_mm2 > 0


def test_detector_cut_frees_the_return_lines(sensor):
    fields = {key: getattr(sensor, key) for key in sensor.__dataclass_fields__}
    fields["detector_offset_mm"] = (60.0, 0.0, 0.0)
    tri = Sensor(**fields)
    nlp = ViewpointNLP(tri, K)
    targets, normals = _line()
    first = nlp.solve(targets, normals)
    detector = first.pose[:3] + first.frame @ np.array([60.0, 0.0, 0.0])
    # a plate a third of the way up the return lines, 15 mm clear of the laser's lines
    plate = BoxObject("plate", [10.0, 60.0, 4.0], [detector[0] / 3, 0.0, detector[2] / 3])
    scene = _plane([plate])
    check = check_view(scene, tri, first.pose, targets, backend="embree")
    assert not check.laser_blocked.any() and check.detector_blocked.all()
    sol, report = free_viewpoint(nlp, tri, scene, targets, normals)
    assert sol.optimal and report.free
    assert any(isinstance(c, DetectorClearanceCut) for c in report.cuts) or report.fallback
    assert check_view(scene, tri, sol.pose, targets, backend="embree").free


def test_detector_cut_value_is_the_sided_clearance_of_the_return_line():
    rng = np.random.default_rng(5)
    L = 205.0
    for _ in range(30):
        targets = rng.normal(size=(4, 3)) * 20
        offset = rng.normal(size=3) * 50
        cut = DetectorClearanceCut(rng.normal(size=3) * 30, 2, 1.5, rng.normal(size=3), offset)
        center = rng.normal(size=3) * 100 + [0, 0, 200]
        frame = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        value = DetectorClearanceCut.constraint(center, tuple(frame[:, j] for j in range(3)), cut.params(targets), L)
        det = center + frame @ offset
        line = targets[2] - det
        foot = det + line * np.dot(cut.witness - det, line) / np.dot(line, line)
        gap = np.dot(cut.side, foot - cut.witness)
        assert value == pytest.approx((gap - 1.5) / L, rel=1e-6, abs=1e-9)
        assert cut.violation_mm(center, frame, targets) == pytest.approx(max(1.5 - gap, 0.0), abs=1e-6)
        neutral = DetectorClearanceCut.constraint(center, tuple(frame[:, j] for j in range(3)),
                                                  DetectorClearanceCut.neutral_params(L), L)
        assert neutral == pytest.approx(1.0)


def _hulls_meet(p: np.ndarray, q: np.ndarray) -> bool:
    """Whether conv(p) and conv(q) share a point: a feasibility LP."""
    n, m = p.shape[0], q.shape[0]
    a_eq = np.zeros((5, n + m))
    a_eq[:3, :n] = p.T
    a_eq[:3, n:] = -q.T
    a_eq[3, :n] = 1.0
    a_eq[4, n:] = 1.0
    res = linprog(np.zeros(n + m), A_eq=a_eq, b_eq=[0, 0, 0, 1, 1], bounds=(0, None), method="highs")
    return res.status == 0


def test_separating_plane_shift_frees_the_box():
    rng = np.random.default_rng(9)
    signs = np.array([[i, j, k] for i in (-1, 1) for j in (-1, 1) for k in (-1, 1)], dtype=float)
    checked = 0
    for _ in range(40):
        rot = Rotation.random(random_state=rng.integers(1 << 30)).as_matrix()
        corners = rng.normal(size=3) * 5 + (signs * rng.uniform(5, 20, 3)) @ rot.T
        cloud = corners.mean(axis=0) + rng.normal(size=(30, 3)) * rng.uniform(3, 15)
        normals = rng.normal(size=(4, 3))
        h, shift = separating_plane(corners, cloud, normals)
        assert np.linalg.norm(h) == pytest.approx(1.0)
        if shift > 1e-6:
            assert _hulls_meet(corners, cloud)
            checked += 1
        assert not _hulls_meet(corners + (shift + 1e-3) * h, cloud)
    assert checked > 30


def _pocket_rib_scene():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part(PARTS / "pocket_rib.igs")
    return Scene.from_part(part, tessellation_tol_mm=0.05)


def _free_in_cone(scene, sensor, target, normal, reach, n=20000):
    """Whether any of n random directions within the incidence cone (44.7 degrees) is free at this reach (FCL)."""
    rng = np.random.default_rng(1)
    dirs = rng.normal(size=(n, 3))
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    dirs = dirs[dirs @ normal >= math.cos(math.radians(cone_half_angle_deg(sensor)))]
    starts = target + scene.exclude_tol_mm * dirs
    return not sightlines(scene, "fcl").blocked(starts, target + reach * dirs).all()


def test_targets_no_sight_line_reaches_are_reported_hidden(sensor, nlp):
    scene = _pocket_rib_scene()
    # a vertical line down the pocket's wall x = 20 (facing +x): over it the pocket's far rim (x = 80, z = 40),
    # and beyond that the rib (x = 95 to 101, up to z = 90) across the whole pocket
    targets = np.column_stack([np.full(K, 20.0), np.full(K, 60.0), np.linspace(7, 38, K)])
    normals = np.tile([1.0, 0.0, 0.0], (K, 1))
    sol, report = free_viewpoint(nlp, sensor, scene, targets, normals)
    assert sol.optimal and not report.head_collision
    # independent: the targets no direction of the whole cone leaves free are all reported hidden
    reach = np.linalg.norm(sol.pose[:3] - targets, axis=1)
    none_free = [k for k in range(K) if not _free_in_cone(scene, sensor, targets[k], normals[k], reach[k])]
    assert 0 in none_free and set(none_free) <= set(report.hidden)
    embree = check_view(scene, sensor, sol.pose, targets, backend="embree")
    assert embree.blocked[report.hidden].all()


def test_escape_probe_searches_the_whole_incidence_cone(sensor):
    scene = _pocket_rib_scene()
    # a point low on the pocket's wall y = 40 (facing +y): the rim across (y = 80, z = 40) leaves free
    # only lines rising at least atan(32 / 40) = 38.7 degrees, beyond 35 but within the 44.7 degree cone
    target = np.array([[50.0, 40.0, 8.0]])
    normal = np.array([[0.0, 1.0, 0.0]])
    # square on, looking along -y: travel t = x, boresight b = -y, s = b x t
    frame = np.column_stack([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]])
    pose = poses_from_frames(np.array([[50.0, 40.0 + sensor.best_standoff_mm, 8.0]]), frame[None], sensor.fov_deg)[0]
    assert np.allclose(viewpoint_frames(pose[None, :6])[0], frame, atol=1e-9)
    check = check_view(scene, sensor, pose, target)
    assert check.laser_blocked[0]
    dirs, deg = escape_directions(scene, target, pose[:3], normal, max_incidence_deg=35.0, exclude_tol_mm=scene.exclude_tol_mm)
    assert not np.isfinite(deg[0])  # nothing within 35 degrees
    cuts, hopeless = derive_cuts(scene, sensor, pose, target, normal, check)
    assert not hopeless[0] and len(cuts) == 1
    dirs, deg = escape_directions(scene, target, pose[:3], normal, max_incidence_deg=cone_half_angle_deg(sensor),
                                  exclude_tol_mm=scene.exclude_tol_mm)
    assert math.degrees(math.atan2(32.0, 40.0)) - 2.0 <= deg[0] <= cone_half_angle_deg(sensor)
    rise = math.degrees(math.atan2(dirs[0, 2], dirs[0, 1]))
    assert rise >= math.degrees(math.atan2(32.0, 40.0)) - 1e-6  # clears the rim (analytic)
