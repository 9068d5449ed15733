"""The viewpoint program on problems with known optima (tests/problems.py).

Certificates, not golden numbers: recomputed constraint violations, a KKT
residual from central differences with non-negative multipliers (which must be
large at a perturbed pose), symmetry lines, and analytic optima where the
paper's model gives one (Var(d) is least at 185 mm; on a concave sphere or
cylinder of radius 185 mm every ray can be along its normal).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

import problems as pr
from scanplan.errors import PlanningError, SolverError
from scanplan.formulations import HalfSpaceCut, PointClearanceCut, Reach, ViewpointNLP, normal_offset_pose
from scanplan.sensor import Sensor, load_sensor

SOLVERS = ["ipopt", "fatrop"]
KKT_TOL = 5e-6  # um^2 per unit step (205 mm or 1 rad)


@pytest.fixture(scope="module")
def nrcc() -> Sensor:
    return load_sensor("nrcc")


def solve(sensor, problem, solver="ipopt", **kwargs):
    nlp = ViewpointNLP(sensor, problem.n, objective=problem.objective, solver=solver, **kwargs)
    return nlp.solve(problem.targets, problem.normals, reach=problem.reach, cuts=problem.cuts, init=problem.init)


def distance_to_line(point, line_point, line_dir):
    rel = point - line_point
    return float(np.linalg.norm(rel - (rel @ line_dir) * line_dir))


@pytest.mark.parametrize("solver, abs_form", [("ipopt", "epigraph"), ("fatrop", "epigraph"), ("ipopt", "smooth")])
@pytest.mark.parametrize("problem", pr.optimal_problems(), ids=lambda p: p.name)
def test_known_optima(nrcc, problem, solver, abs_form):
    sol = solve(nrcc, problem, solver, abs_form=abs_form)
    assert sol.status == "optimal", (sol.return_status, dict(sol.violations))
    assert sol.max_violation <= 1e-5
    eps = 0.0 if abs_form == "epigraph" else 0.01
    epi = abs_form == "epigraph"
    cert = pr.kkt_residual(nrcc, problem, sol.pose, eps_deg=eps, epigraph=epi)
    assert cert.min_slack >= -1e-5
    assert cert.residual <= KKT_TOL, cert
    # the certificate fails away from the optimum: at every feasible pose 0.5 mm sideways
    feasible = 0
    for shift in ([0.5, 0, 0], [-0.5, 0, 0], [0, 0.5, 0], [0, -0.5, 0]):
        moved = np.array(sol.pose)
        moved[:3] += shift
        away = pr.kkt_residual(nrcc, problem, moved, eps_deg=eps, epigraph=epi)
        if away.min_slack >= -1e-5:
            feasible += 1
            assert away.residual > 100 * KKT_TOL, (shift, away)
    assert feasible >= 1
    if problem.axis is not None:
        point, normal = problem.axis
        assert distance_to_line(sol.position_mm, point, normal) <= 1e-4
        assert (sol.position_mm - point) @ normal > 0
    if problem.aligned:
        assert sol.frame[:, 2] @ -problem.axis[1] >= 1 - 1e-10
    if problem.d_mm is not None:
        np.testing.assert_allclose(sol.d_mm, problem.d_mm, atol=1e-4)
        np.testing.assert_allclose(sol.alpha_deg, 0.0, atol=1e-3)
        np.testing.assert_allclose(sol.beta_deg, 0.0, atol=1e-3)
    if problem.objective_mm2 is not None:
        assert sol.objective == pytest.approx(problem.objective_mm2, rel=1e-8)
    # the reported objective is the program's, recomputed from the paper's model
    m_var = pr.var_total(sol.d_mm, sol.alpha_deg, sol.beta_deg, eps)
    assert sol.objective == pytest.approx(m_var.sum(), rel=1e-12)


def test_plane_optimum_is_at_the_minimum_of_var_d(nrcc):
    sol = solve(nrcc, pr.plane_single())
    assert sol.d_mm[0] == pytest.approx(185.0, abs=1e-4)  # -a1 / (2 a2)
    assert abs(sol.alpha_deg[0]) < 1e-6 and abs(sol.beta_deg[0]) < 1e-6
    assert sol.sigma_mm[0] == pytest.approx(np.sqrt(pr.var_total(185.0, 0.0, 0.0)), rel=1e-9)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_moved_plane_gives_the_same_pose_in_its_frame(nrcc, seed):
    base = pr.plane_line()
    rot = Rotation.random(random_state=seed).as_matrix()
    shift = np.random.default_rng(seed).normal(size=3) * 500
    moved = pr.transformed(base, rot, shift)
    a = solve(nrcc, base)
    b = solve(nrcc, moved)
    assert a.status == b.status == "optimal"
    np.testing.assert_allclose(rot.T @ (b.position_mm - shift), a.position_mm, atol=1e-5)
    np.testing.assert_allclose(rot.T @ b.frame[:, 2], a.frame[:, 2], atol=1e-6)  # boresight
    # the laser plane is the same (its normal, the travel axis, up to sign)
    assert abs((rot.T @ b.frame[:, 0]) @ a.frame[:, 0]) == pytest.approx(1.0, abs=1e-10)
    np.testing.assert_allclose(np.sort(b.d_mm), np.sort(a.d_mm), atol=1e-6)
    assert b.objective == pytest.approx(a.objective, rel=1e-10)


@pytest.mark.parametrize("solver", SOLVERS)
def test_too_wide_stripe_is_infeasible_and_names_the_constraint(nrcc, solver):
    problem = pr.wide_stripe()
    sol = solve(nrcc, problem, solver)
    assert sol.status == "infeasible"
    assert sol.worst_violation in problem.violated
    assert sol.violations[sol.worst_violation] > 1e-2
    assert sol.max_violation == max(sol.violations.values())


def test_a_stripe_just_narrower_than_the_fan_at_240_is_feasible(nrcc):
    # the fan covers 2 * 240 * sin(8 deg) = 66.8 mm of a plane with both end rays at 240 mm
    sol = solve(nrcc, pr.wide_stripe(width_mm=64.0))
    assert sol.status == "optimal"
    sol = solve(nrcc, pr.wide_stripe(width_mm=69.0))
    assert sol.status == "infeasible"


def test_incidence_infeasibility_is_named(nrcc):
    # two targets on a line whose normals differ by 100 degrees in the plane of the line
    tilt = np.radians(50.0)
    targets = np.array([[-10.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    normals = np.array([[-np.sin(tilt), 0.0, np.cos(tilt)], [np.sin(tilt), 0.0, np.cos(tilt)]])
    for abs_form in ("epigraph", "smooth"):
        sol = ViewpointNLP(nrcc, 2, abs_form=abs_form).solve(targets, normals)
        assert sol.status == "infeasible"
        assert sol.violations["incidence_alpha"] > 1.0


def test_worst_case_objective(nrcc):
    exact = pr.sphere_cap(pr.D_BEST, 6.0, 7, concave=True)
    sol = ViewpointNLP(nrcc, exact.n, objective="worst").solve(exact.targets, exact.normals)
    assert sol.status == "optimal"
    assert sol.objective == pytest.approx(pr.var_d(185.0) + pr.C_ALPHA + pr.C_BETA, rel=1e-8)
    # on the cylinder strip the worst-case pose has a smaller worst and a larger total than the sum pose
    strip = pr.cylinder_strip()
    sum_sol = ViewpointNLP(nrcc, strip.n).solve(strip.targets, strip.normals)
    worst_sol = ViewpointNLP(nrcc, strip.n, objective="worst").solve(strip.targets, strip.normals)
    assert worst_sol.status == "optimal"
    v_sum = sum_sol.sigma_mm**2
    v_worst = worst_sol.sigma_mm**2
    assert v_worst.max() <= v_sum.max() + 1e-12
    assert v_worst.sum() >= v_sum.sum() - 1e-12
    assert worst_sol.objective == pytest.approx(v_worst.max(), rel=1e-12)
    assert distance_to_line(worst_sol.position_mm, *strip.axis) <= 1e-4


def test_cuts_fill_slots_without_rebuilding(nrcc):
    problem = pr.plane_single()
    nlp = ViewpointNLP(nrcc, 1, cut_slots=2)
    nlp.build()
    assert nlp.n_builds == 1
    results = []
    for x_min in (20.0, 30.0):
        cut = HalfSpaceCut(np.array([1.0, 0.0, 0.0]), x_min)
        results.append(nlp.solve(problem.targets, problem.normals, cuts=[cut]))
    assert nlp.n_builds == 1
    for x_min, sol in zip((20.0, 30.0), results):
        assert sol.status == "optimal"
        assert sol.position_mm[0] == pytest.approx(x_min, abs=1e-4)  # the cut is active
    three = [HalfSpaceCut(np.array([1.0, 0.0, 0.0]), 10.0 * i) for i in range(1, 4)]
    sol = nlp.solve(problem.targets, problem.normals, cuts=three)
    assert nlp.n_builds == 2 and sol.position_mm[0] == pytest.approx(30.0, abs=1e-4)
    # the clearance kind has slots from the start: no build
    clear = PointClearanceCut(np.array([0.0, 0.0, 100.0]), 0, 5.0, side=np.array([0.0, 1.0, 0.0]))
    sol = nlp.solve(problem.targets, problem.normals, cuts=[clear])
    assert nlp.n_builds == 2 and sol.status == "optimal"
    sol = nlp.solve(problem.targets, problem.normals)
    assert nlp.n_builds == 2
    assert sol.status == "optimal" and sol.d_mm[0] == pytest.approx(185.0, abs=1e-4)  # neutral slots


def test_a_solve_does_not_depend_on_the_solves_before_it(nrcc):
    # after a solve with many cuts, a solve with one gives what a fresh program gives, to the bit
    problem = pr.plane_line()
    one = [HalfSpaceCut(np.array([1.0, 0.0, 0.0]), 12.5)]
    many = [HalfSpaceCut(np.array([1.0, 0.0, 0.0]), 2.5 * i) for i in range(1, 10)]
    fresh = ViewpointNLP(nrcc, problem.n).solve(problem.targets, problem.normals, cuts=one)
    used = ViewpointNLP(nrcc, problem.n)
    used.solve(problem.targets, problem.normals, cuts=many)
    again = used.solve(problem.targets, problem.normals, cuts=one)
    assert fresh.status == again.status == "optimal"
    np.testing.assert_array_equal(again.pose, fresh.pose)
    assert again.objective == fresh.objective and again.iterations == fresh.iterations


def test_permanent_and_per_solve_cuts_combine(nrcc):
    problem = pr.plane_single()
    nlp = ViewpointNLP(nrcc, 1, cuts=[HalfSpaceCut(np.array([1.0, 0.0, 0.0]), 25.0)])
    sol = nlp.solve(problem.targets, problem.normals, cuts=[HalfSpaceCut(np.array([0.0, 1.0, 0.0]), 25.0)])
    assert sol.status == "optimal"
    np.testing.assert_allclose(sol.position_mm[:2], [25.0, 25.0], atol=1e-4)


def test_clearance_cut_keeps_the_sight_line_off_the_witness(nrcc):
    problem = pr.plane_clearance(height_mm=100.0, margin_mm=10.0, side=(0.0, 1.0, 0.0))
    sol = solve(nrcc, problem)
    assert sol.status == "optimal"
    c, q, w = sol.position_mm, problem.targets[0], problem.cuts[0].witness
    lam = (w - c) @ (q - c) / ((q - c) @ (q - c))
    gap = c + lam * (q - c) - w
    assert gap[1] == pytest.approx(10.0, abs=1e-4)  # passes on +y, exactly at the margin
    assert np.linalg.norm(gap) >= 10.0 - 1e-5


def test_warm_start_from_elsewhere_reaches_the_same_optimum(nrcc):
    problem = pr.cylinder_strip()
    ref = solve(nrcc, problem)
    start = np.array(ref.pose)
    start[:3] += [8.0, -5.0, 10.0]
    start[3] += 6.0
    start[5] -= 4.0
    sol = ViewpointNLP(nrcc, problem.n).solve(problem.targets, problem.normals, init=start[:6])
    assert sol.status == "optimal"
    np.testing.assert_allclose(sol.position_mm, ref.position_mm, atol=1e-4)
    assert sol.objective == pytest.approx(ref.objective, rel=1e-9)


def test_sqpmethod_agrees_with_ipopt_where_it_converges(nrcc):
    for problem in (pr.plane_line(), pr.cylinder_strip(), pr.plane_halfspace()):
        a = solve(nrcc, problem, "ipopt", abs_form="smooth")
        b = solve(nrcc, problem, "sqpmethod", abs_form="smooth")
        assert a.status == b.status == "optimal"
        assert b.objective == pytest.approx(a.objective, rel=1e-9)
        np.testing.assert_allclose(b.position_mm, a.position_mm, atol=1e-3)


def test_iteration_limit_is_a_status(nrcc):
    problem = pr.cylinder_strip()
    sol = solve(nrcc, problem, options={"ipopt.max_iter": 1})
    assert sol.status == "iteration_limit" and sol.return_status == "Maximum_Iterations_Exceeded"
    sol = solve(nrcc, problem, "fatrop", options={"fatrop.max_iter": 1})
    assert sol.status == "iteration_limit"


def test_controlled_sweep_takes_the_narrowest_fan(nrcc):
    from dataclasses import replace

    sensor = replace(nrcc, name="swept", sweep_min_deg=4.0)
    problem = pr.plane_line(width_mm=30.0, n=11)
    sol = ViewpointNLP(sensor, problem.n).solve(problem.targets, problem.normals)
    assert sol.status == "optimal"
    assert 4.0 <= sol.pose[6] < sensor.fov_deg
    assert sol.pose[6] / 2 == pytest.approx(np.max(np.abs(sol.sweep_deg)), abs=1e-4)  # the fan is tight


def test_normal_offset_pose(nrcc):
    problem = pr.cylinder_strip()
    pose = normal_offset_pose(nrcc, problem.targets, problem.normals)
    frame = Rotation.from_euler("ZYZ", pose[3:6], degrees=True).as_matrix()
    np.testing.assert_allclose(frame[:, 2], [0.0, 0.0, -1.0], atol=1e-12)  # against the mean normal
    assert abs(frame[:, 1] @ [1.0, 0.0, 0.0]) == pytest.approx(1.0)  # sweep along the arc
    centroid = problem.targets.mean(axis=0)
    np.testing.assert_allclose(pose[:3], centroid + [0.0, 0.0, 185.0], atol=1e-9)
    # inside a reach sphere: moved out along the normal
    pose = normal_offset_pose(nrcc, problem.targets, problem.normals, Reach(np.zeros(3), 300.0))
    assert np.linalg.norm(pose[:3]) == pytest.approx(300.0)


def test_boundary_validation(nrcc):
    nlp = ViewpointNLP(nrcc, 3)
    pts = np.zeros((3, 3))
    up = np.tile([0, 0, 1.0], (3, 1))
    with pytest.raises(PlanningError, match=r"targets: expected \(3, 3\), got \(2, 3\)"):
        nlp.solve(pts[:2], up[:2])
    with pytest.raises(PlanningError, match="unit vectors"):
        nlp.solve(pts, 2 * up)
    with pytest.raises(PlanningError, match="objective"):
        ViewpointNLP(nrcc, 3, objective="mean")
    with pytest.raises(PlanningError, match="solver"):
        ViewpointNLP(nrcc, 3, solver="snopt")
    with pytest.raises(PlanningError, match="box_min_mm <= box_max_mm"):
        Reach(box_min_mm=np.ones(3), box_max_mm=np.zeros(3))
    with pytest.raises(PlanningError, match="target_index"):
        nlp.solve(pts, up, cuts=[PointClearanceCut(np.zeros(3), 5, 1.0)])
    with pytest.raises(SolverError, match="could not build"):
        ViewpointNLP(nrcc, 3, options={"ipopt.no_such_option": 1}).build()
