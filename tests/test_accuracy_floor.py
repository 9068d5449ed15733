"""The accuracy floor (formulations/accuracy_floor.md) against closed forms and a second minimiser."""

from __future__ import annotations

import math

import numpy as np
import pytest
import trimesh
from scipy.optimize import minimize_scalar

from scanplan.formulations.accuracy_floor import cone_half_angle_deg, free_standoff_mm, incidence_table
from scanplan.frames import tangent_frames
from scanplan.planning.floor import accuracy_floor, cone_directions, floor_pose, laser_plane
from scanplan.sensor import load_sensor, measure
from scanplan.visibility.scene import Scene

SENSOR = load_sensor("nrcc")


def var_d(d):
    a2, a1, a0 = SENSOR.var_d
    return (a2 * d + a1) * d + a0


def g_reference(theta_deg: float) -> float:
    """Equation (3) by a bounded scalar minimiser over the roll, incidence limits as penalties."""
    (ca, ka), (cb, kb) = SENSOR.var_alpha, SENSOR.var_beta
    t = math.tan(math.radians(theta_deg))

    def cost(chi):
        a = math.degrees(math.atan(t * math.cos(chi)))
        b = math.degrees(math.atan(t * math.sin(chi)))
        over = max(0.0, a - SENSOR.alpha_max_deg) + max(0.0, b - SENSOR.beta_max_deg)
        return ca * math.exp(ka * a) + cb * math.exp(kb * b) + 1.0 * over

    grid = np.linspace(0.0, math.pi / 2, 91)
    start = grid[np.argmin([cost(c) for c in grid])]
    res = minimize_scalar(cost, bounds=(max(0.0, start - 0.02), min(math.pi / 2, start + 0.02)), method="bounded",
                          options={"xatol": 1e-10})
    return float(res.fun)


def scene_of(*meshes) -> Scene:
    m = trimesh.util.concatenate(list(meshes))
    return Scene(m.vertices, m.faces, np.zeros(len(m.faces), dtype=int), (), 0.01, "test")


def box(lo, hi):
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return trimesh.creation.box(extents=hi - lo, transform=trimesh.transformations.translation_matrix((lo + hi) / 2))


@pytest.mark.parametrize("theta", [0.0, 5.0, 17.0, 30.0, 40.0, 44.0])
def test_incidence_table_matches_a_scalar_minimiser(theta):
    table = incidence_table(SENSOR)
    assert table(np.array([theta]))[0] == pytest.approx(g_reference(theta), rel=2e-5)


def test_incidence_table_is_infeasible_beyond_the_cone():
    top = cone_half_angle_deg(SENSOR)
    assert top == pytest.approx(math.degrees(math.atan(math.hypot(math.tan(math.radians(35)), math.tan(math.radians(35))))))
    table = incidence_table(SENSOR)
    assert np.isinf(table(np.array([top + 0.1]))[0]) and np.isfinite(table(np.array([top - 0.1]))[0])


def test_free_standoff_clips_to_the_free_range():
    d = free_standoff_mm(SENSOR, np.array([np.inf, 300.0, 200.0, 175.0, 170.0, 100.0]))
    best = SENSOR.best_standoff_mm
    assert d[0] == d[1] == best and d[2] == best and d[3] == 175.0
    assert np.isnan(d[4]) and np.isnan(d[5])


def test_cone_directions_cover_the_cone_evenly():
    dirs, spacing = cone_directions(400, 40.0)
    assert np.allclose(np.linalg.norm(dirs, axis=1), 1.0) and np.array_equal(dirs[0], [0.0, 0.0, 1.0])
    assert np.all(dirs[:, 2] >= math.cos(math.radians(40.0)) - 1e-12)
    # every direction of a dense check set lies within about one spacing of the spiral
    check, _ = cone_directions(20000, 39.0)
    nearest = np.arccos(np.clip(check @ dirs.T, -1, 1)).min(axis=1)
    assert nearest.max() < spacing


def test_open_plane_floor_is_the_sensor_optimum():
    plate = box([-50, -50, -5], [50, 50, 0])
    pts = np.column_stack([np.linspace(-20, 20, 7), np.zeros(7), np.zeros(7)])
    fl = accuracy_floor(scene_of(plate), SENSOR, pts, np.tile([0.0, 0.0, 1.0], (7, 1)), directions=64, refine=3)
    best = math.sqrt(var_d(SENSOR.best_standoff_mm) + SENSOR.var_alpha[0] + SENSOR.var_beta[0])
    assert np.allclose(fl.sigma_mm, best, rtol=1e-12)
    assert np.allclose(fl.distance_mm, math.sqrt(2 / math.pi) * best, rtol=1e-12)
    assert np.allclose(fl.theta_deg, 0.0) and fl.reachable.all()


def test_slot_wall_floor_follows_the_rim():
    """A wall point at depth z in a slot of width w is seen at best at atan(z / w) from its normal."""
    w, depth = 20.0, 60.0
    left = box([-10, -400, -depth - 10], [0, 400, 0])
    right = box([w, -400, -depth - 10], [w + 10, 400, 0])
    bottom = box([-10, -400, -depth - 10], [w + 10, 400, -depth])
    z = np.array([2.0, 6.0, 10.0, 15.0])
    pts = np.column_stack([np.zeros_like(z), np.zeros_like(z), -z])
    fl = accuracy_floor(scene_of(left, right, bottom), SENSOR, pts, np.tile([1.0, 0.0, 0.0], (z.size, 1)))
    # sigma grows with the angle from the normal, so the least one sits on the rim's sight line
    exact = np.degrees(np.arctan(z / w))
    truth = np.sqrt(var_d(SENSOR.best_standoff_mm) + np.array([g_reference(t) for t in exact]))
    assert fl.reachable.all()
    assert np.all(fl.sigma_mm >= truth * (1 - 1e-9))
    assert np.all(fl.sigma_mm <= truth * 1.005)
    assert np.all(fl.theta_deg >= exact - 1e-6) and np.all(fl.theta_deg <= exact + 2 * fl.spacing_deg)
    # the expected distance's floor: sqrt(2 / pi) sigma cos(theta), least on the rim's line too
    dist = math.sqrt(2 / math.pi) * np.cos(np.radians(exact)) * truth
    assert np.all(fl.distance_mm >= dist * (1 - 1e-9)) and np.all(fl.distance_mm <= dist * 1.005)


def test_deep_slot_wall_has_no_floor():
    """Deeper than w * tan(theta_max) no admissible line leaves the slot."""
    w = 10.0
    scene = scene_of(box([-10, -400, -200], [0, 400, 0]), box([w, -400, -200], [w + 10, 400, 0]),
                     box([-10, -400, -210], [w + 10, 400, -200]))
    top = cone_half_angle_deg(SENSOR)
    z = np.array([0.8, 1.2]) * w * math.tan(math.radians(top))
    fl = accuracy_floor(scene, SENSOR, np.column_stack([np.zeros(2), np.zeros(2), -z]), np.tile([1.0, 0.0, 0.0], (2, 1)))
    assert fl.reachable.tolist() == [True, False]


def test_free_normals_give_the_floors_the_full_search_gives(monkeypatch):
    """Section 5, (7): points whose normal is free beyond the best stand-off skip the search, with the same floors."""
    import scanplan.planning.floor as floor_module

    w, depth = 20.0, 60.0
    scene = scene_of(box([-10, -400, -depth - 10], [0, 400, 0]), box([w, -400, -depth - 10], [w + 10, 400, 0]),
                     box([-10, -400, -depth - 10], [w + 10, 400, -depth]), box([w + 10, -400, -5], [w + 200, 400, 0]))
    rng = np.random.default_rng(2)
    # slot walls (normals blocked), the slot's floor (free), the open plate beside it (free), a tilted normal
    wall = np.column_stack([np.zeros(6), rng.uniform(-50, 50, 6), -rng.uniform(1, 30, 6)])
    bottom = np.column_stack([rng.uniform(2, 18, 4), rng.uniform(-50, 50, 4), np.full(4, -depth)])
    plate = np.column_stack([rng.uniform(w + 20, w + 150, 6), rng.uniform(-50, 50, 6), np.zeros(6)])
    pts = np.vstack([wall, bottom, plate, [[w + 60.0, 0.0, 0.0]]])
    tilt = np.array([math.sin(0.3), 0.0, math.cos(0.3)])
    nrm = np.vstack([np.tile([1.0, 0.0, 0.0], (6, 1)), np.tile([0.0, 0.0, 1.0], (10, 1)), tilt])
    fast = accuracy_floor(scene, SENSOR, pts, nrm, directions=256, refine=3)
    monkeypatch.setattr(floor_module, "normal_attains_floor", lambda sensor, table: False)
    full = accuracy_floor(scene, SENSOR, pts, nrm, directions=256, refine=3)
    for name in ("sigma_mm", "distance_mm", "theta_deg", "direction"):
        np.testing.assert_array_equal(getattr(fast, name), getattr(full, name))
    # the free normals are the sensor's optimum, at no angle; the slot's walls are not
    best = math.sqrt(var_d(SENSOR.best_standoff_mm) + SENSOR.var_alpha[0] + SENSOR.var_beta[0])
    assert np.all(fast.sigma_mm[6:] == best) and np.all(fast.theta_deg[6:] == 0.0)
    assert np.all(fast.sigma_mm[:6] > best * 1.01)


def test_normal_attains_floor_holds_for_nrcc_not_for_flat_incidence_laws():
    """With Var_alpha, Var_beta constant, cos(theta) alone lowers (6) away from the normal: (7) fails."""
    import dataclasses

    from scanplan.formulations.accuracy_floor import normal_attains_floor

    assert normal_attains_floor(SENSOR, incidence_table(SENSOR))
    flat = dataclasses.replace(SENSOR, var_alpha=(SENSOR.var_alpha[0], 0.0), var_beta=(SENSOR.var_beta[0], 0.0))
    assert not normal_attains_floor(flat, incidence_table(flat))
    plate = box([-50, -50, -5], [50, 50, 0])
    fl = accuracy_floor(scene_of(plate), flat, np.zeros((1, 3)), np.array([[0.0, 0.0, 1.0]]), directions=256, refine=3)
    # sigma is the same on every free line, the distance least at the edge of the cone
    assert fl.sigma_mm[0] == pytest.approx(math.sqrt(var_d(flat.best_standoff_mm) + flat.var_alpha[0] + flat.var_beta[0]))
    top = cone_half_angle_deg(flat)
    assert top - fl.spacing_deg < fl.theta_deg[0] <= top
    edge = math.sqrt(2 / math.pi) * fl.sigma_mm[0] * math.cos(math.radians(top))
    assert edge <= fl.distance_mm[0] < edge * 1.001


@pytest.mark.parametrize("theta", [0.0, 12.0, 30.0, 38.0, 44.0])
def test_floor_pose_measures_its_point_along_the_line_with_the_least_variance(theta):
    rng = np.random.default_rng(int(theta * 10))
    normal = rng.normal(size=3)
    normal /= np.linalg.norm(normal)
    point = rng.uniform(-50.0, 50.0, size=3)
    a1, a2 = tangent_frames(normal[None])
    azimuth = rng.uniform(0.0, 2 * math.pi)
    lateral = math.cos(azimuth) * a1[0] + math.sin(azimuth) * a2[0]
    u = math.cos(math.radians(theta)) * normal + math.sin(math.radians(theta)) * lateral
    pose = floor_pose(SENSOR, point, normal, u)
    m = measure(SENSOR, pose, point[None], normal[None])
    d_star = SENSOR.best_standoff_mm
    assert np.allclose(pose[:3], point + d_star * u, atol=1e-9)  # on the line, at the best stand-off
    assert m.in_view[0] and abs(m.offset_mm[0]) < 1e-9 and abs(m.sweep_deg[0]) < 1e-7  # the fan's central ray
    assert abs(m.alpha_deg[0]) <= SENSOR.alpha_max_deg + 1e-6 and abs(m.beta_deg[0]) <= SENSOR.beta_max_deg + 1e-6
    # the roll attains equation (3): a scalar minimiser over the roll as the second method
    assert m.variance_mm2[0] == pytest.approx(var_d(d_star) + g_reference(theta), rel=1e-4)
    # and the point lies on the pose's laser plane
    t, offset = laser_plane(pose)
    assert t @ point == pytest.approx(offset, abs=1e-9)
