"""Ordering of a plan's trajectories: the QP's bound and tour against brute force, the ordered plan.

Truth here is independent of the ordering code: every tour of small instances
enumerated (all permutations and all directions), the sweep of intervals on a
line (whose optimality follows from a covering argument), weak duality for
arbitrary multipliers, and the plan's travel recomputed by
:func:`scanplan.simulation.scan_time_s` from the ordered viewpoints.
"""

from __future__ import annotations

import itertools
import json
import subprocess
import sys
import warnings

import numpy as np
import pytest

from scanplan.errors import PlanFileError, PlanningError
from scanplan.formulations.ordering_qp import (
    QP_SOLVERS,
    OrderingQP,
    candidate_arcs,
    lower_bound,
    node_units,
    order_nodes,
    relax,
    unit_pairs,
    violated_subtours,
)
from scanplan.formulations.tour_search import flip, local_search, path_cost
from scanplan.ordering import OrderOptions, order_plan, scan_segments, transition_costs
from scanplan.plan import Plan, read_plan
from scanplan.sensor import load_sensor
from scanplan.simulation import scan_time_s

SENSOR = load_sensor("nrcc")


def segments_instance(rng, n: int, *, spread: float = 100.0, length: float = 30.0):
    """Random trajectories as straight scans: forward starts and ends, (n, 3) each."""
    a = rng.uniform(0.0, spread, (n, 3))
    b = a + rng.normal(0.0, length, (n, 3))
    return a, b


def node_arrays(a, b, fa=None, fb=None):
    """Node starts/ends (depot first, then forwards and reversed of each) and their frames."""
    n = a.shape[0]
    starts, ends = np.zeros((2 * n + 1, 3)), np.zeros((2 * n + 1, 3))
    starts[1::2], ends[1::2], starts[2::2], ends[2::2] = a, b, b, a
    fa = np.tile(np.eye(3), (n, 1, 1)) if fa is None else fa
    fb = np.tile(np.eye(3), (n, 1, 1)) if fb is None else fb
    fs, fe = np.tile(np.eye(3), (2 * n + 1, 1, 1)), np.tile(np.eye(3), (2 * n + 1, 1, 1))
    fs[1::2], fe[1::2], fs[2::2], fe[2::2] = fa, fb, fb, fa
    return starts, ends, fs, fe


def random_rotations(rng, n):
    from scipy.spatial.transform import Rotation

    return Rotation.random(n, random_state=int(rng.integers(1 << 31))).as_matrix()


def brute_force(cost: np.ndarray) -> float:
    """The cheapest open path over every order and every direction."""
    n = cost.shape[0] // 2
    if n == 0:
        return 0.0
    perms = np.array(list(itertools.permutations(range(n))))
    best = np.inf
    for dirs in itertools.product((1, 2), repeat=n):
        nodes = 2 * np.arange(n) + np.array(dirs)
        paths = np.column_stack([np.zeros(len(perms), dtype=int), nodes[perms]])
        best = min(best, float(cost[paths[:, :-1], paths[:, 1:]].sum(axis=1).min()))
    return best


def instances():
    """30 random instances, n = 1..7 (1 to 3 once each, then 2 to 7), with and without home and turn costs."""
    rng = np.random.default_rng(20261213)
    out = []
    for k in range(30):
        n = int(rng.integers(2, 8)) if k >= 3 else k + 1
        a, b = segments_instance(rng, n)
        fa, fb = random_rotations(rng, n), random_rotations(rng, n)
        starts, ends, fs, fe = node_arrays(a, b, fa, fb)
        home = rng.uniform(0.0, 100.0, 3) if k % 3 == 0 else None
        turn = 20.0 if k % 4 == 1 else None
        out.append(transition_costs(starts, ends, fs, fe, travel_speed_mm_s=50.0, turn_speed_deg_s=turn, home_mm=home))
    return out


INSTANCES = instances()


@pytest.fixture(scope="module", params=QP_SOLVERS)
def solved(request):
    rows = []
    for cost in INSTANCES:
        sol = OrderingQP(cost).solve(solver=request.param)
        rows.append((cost, sol, relax(cost, solver=request.param), order_nodes(cost, solver=request.param),
                     brute_force(cost)))
    return rows


def test_bound_below_optimum_below_tour(solved):
    for cost, sol, rounds, tour, best in solved:
        scale = 1e-7 * max(1.0, best)
        assert sol.status == "optimal" and rounds.status == "optimal"
        assert sol.bound_s <= rounds.bound_s <= best + scale
        assert best <= tour.cost_s + scale
        assert tour.cost_s == pytest.approx(path_cost(tour.path, cost), abs=1e-12)
        assert tour.cost_s <= tour.file_order_cost_s + 1e-12


def test_tour_is_a_tour(solved):
    for cost, _, _, tour, _ in solved:
        n = cost.shape[0] // 2
        assert tour.path[0] == 0 and tour.path.size == n + 1
        assert sorted(node_units(cost.shape[0])[tour.path[1:]]) == list(range(1, n + 1))


def test_tour_optimal_on_most_instances(solved):
    # the QP's rounding plus 2-opt/Or-opt found the optimum on all 30 when written; "most" asks 80 %
    hits = sum(abs(tour.cost_s - best) <= 1e-7 * max(1.0, best) for _, _, _, tour, best in solved)
    assert hits >= 0.8 * len(solved)


def test_relaxation_is_feasible_for_its_constraints(solved):
    for cost, sol, _, _, _ in solved:
        n_nodes = cost.shape[0]
        units = node_units(n_nodes)
        x = sol.x
        assert np.all(x >= -1e-9) and np.all(x <= 1 + 1e-9)
        # to OSQP's tolerances (1e-5; Clarabel's are 1e-8), summed over a node's or a unit's arcs once
        # x is clipped to [0, 1]
        atol = 1e-3
        np.testing.assert_allclose(x.sum(axis=1), x.sum(axis=0), atol=atol)  # (4)
        into_unit = np.bincount(units, weights=x.sum(axis=0), minlength=units[-1] + 1)
        np.testing.assert_allclose(into_unit, 1.0, atol=atol)  # (5)
        assert np.all(x[units[:, None] == units[None, :]] == 0)
        if n_nodes >= 5:  # (7) with three units or more
            both = np.zeros((units[-1] + 1,) * 2)
            np.add.at(both, (units[:, None].repeat(n_nodes, 1), units[None, :].repeat(n_nodes, 0)), x + x.T)
            np.fill_diagonal(both, 0)
            assert both.max() <= 1 + atol


def test_weak_duality_for_any_multipliers():
    rng = np.random.default_rng(7)
    for cost in INSTANCES[:12]:
        best = brute_force(cost)
        n_nodes = cost.shape[0]
        n_units = n_nodes // 2 + 1
        for _ in range(20):
            pi = rng.normal(0.0, 1.0, n_nodes)
            rho = rng.normal(0.5, 1.0, n_units)
            nu = np.abs(rng.normal(0.0, 0.3, (n_units, n_units))) if n_units >= 3 else np.zeros((n_units, n_units))
            assert lower_bound(cost, pi, rho, nu, mu=0.01, c_ref=1.0) <= best + 1e-9


def test_candidate_arcs_keep_a_valid_bound():
    rng = np.random.default_rng(3)
    for _ in range(4):
        a, b = segments_instance(rng, 7)
        cost = transition_costs(*node_arrays(a, b)[:2], travel_speed_mm_s=50.0)
        best = brute_force(cost)
        qp = OrderingQP(cost, arcs=candidate_arcs(cost, 2))
        assert qp.arcs.shape[0] < (2 * 7 + 1) * 14 - 14
        assert qp.solve().bound_s <= best + 1e-7
        priced = relax(cost, full_arcs_limit=3, candidate_units=2)
        assert priced.arcs >= qp.arcs.shape[0] and priced.bound_s <= best + 1e-7
        assert 2 <= priced.rounds <= 8  # priced at least once, within the round limit


def test_disconnected_successors_give_a_subtour_row():
    # n = 4: the depot with trajectory 0, and trajectories 1, 2, 3 in a cycle of their own
    x = np.zeros((9, 9))
    x[0, 1] = x[1, 0] = 1.0
    x[3, 5] = x[5, 7] = x[7, 3] = 1.0
    rows = violated_subtours(x)
    assert rows.shape == (1, 9)
    assert rows[0].tolist() == [False, False, False, True, True, True, True, True, True]
    x[1, 0], x[1, 3], x[7, 3], x[7, 0] = 0.0, 1.0, 0.0, 1.0  # one tour: nothing to add
    assert violated_subtours(x).shape == (0, 9)


def test_solvers_agree_on_the_relaxation():
    # (3)-(8) is strictly convex: one optimum, which the interior-point and the ADMM solver must both find
    for cost in INSTANCES[3:15]:
        inner = OrderingQP(cost).solve(solver="clarabel")
        admm = OrderingQP(cost).solve(solver="osqp", eps=1e-7)
        assert inner.status == admm.status == "optimal"
        assert inner.objective == pytest.approx(admm.objective, rel=1e-5, abs=1e-6)
        np.testing.assert_allclose(inner.x, admm.x, atol=1e-3)
        assert inner.bound_s == pytest.approx(admm.bound_s, rel=1e-3, abs=1e-6)


@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_unfinished_solve_is_a_status_with_a_valid_bound(solver):
    cost = next(c for c in INSTANCES if c.shape[0] >= 11)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the status says it, not a warning
        sol = OrderingQP(cost).solve(solver=solver, max_iter=1)
    assert sol.status == "iteration_limit"
    assert sol.bound_s <= brute_force(cost) + 1e-9


def test_unknown_solver_is_refused():
    cost = INSTANCES[5]
    with pytest.raises(PlanningError, match="clarabel, osqp"):
        OrderingQP(cost).solve(solver="gurobi")
    with pytest.raises(PlanningError, match="max_iter"):
        OrderingQP(cost).solve(max_iter=0)
    with pytest.raises(PlanningError, match="qp_solver"):
        OrderOptions(qp_solver="OSQP")


def test_collinear_intervals_are_swept():
    # disjoint intervals on a line, scanned along it: any path's motion covers the span, so the
    # transitions cost at least the sum of the gaps, which the sweep attains
    rng = np.random.default_rng(11)
    axis = np.array([0.6, 0.0, 0.8])
    for n in (3, 5, 8, 12, 20):
        bounds = np.sort(rng.uniform(0.0, 1000.0, 2 * n)).reshape(n, 2)
        flipped = rng.random(n) < 0.5
        shuffle = rng.permutation(n)
        lo, hi = bounds[shuffle, 0], bounds[shuffle, 1]
        a = np.where(flipped, hi, lo)[:, None] * axis
        b = np.where(flipped, lo, hi)[:, None] * axis
        cost = transition_costs(*node_arrays(a, b)[:2], travel_speed_mm_s=50.0)
        tour = order_nodes(cost)
        gaps = float(np.sum(bounds[1:, 0] - bounds[:-1, 1])) / 50.0
        assert tour.cost_s == pytest.approx(gaps, rel=1e-9, abs=1e-9)


def test_local_search_never_worsens():
    rng = np.random.default_rng(5)
    a, b = segments_instance(rng, 15)
    cost = transition_costs(*node_arrays(a, b)[:2], travel_speed_mm_s=50.0)
    for _ in range(5):
        start = np.r_[0, 2 * rng.permutation(15) + rng.integers(1, 3, 15)]
        assert path_cost(local_search(start, cost), cost) <= path_cost(start, cost) + 1e-12


def _improving_moves(path, cost, tol=1e-9):
    """Every 2-opt and Or-opt move with flips (formulations/tour_search.md section 2) that shortens ``path``, by enumeration."""
    p = [int(v) for v in path]
    n = len(p) - 1
    base = path_cost(np.array(p), cost)
    found = []
    for i in range(1, n + 1):
        for j in range(i, n + 1):
            q = p[:i] + [int(flip(v)) for v in reversed(p[i:j + 1])] + p[j + 1:]
            if path_cost(np.array(q), cost) < base - tol:
                found.append(("2-opt", i, j))
        for length in (1, 2, 3):
            if i + length - 1 > n:
                break
            seg, rest = p[i:i + length], p[:i] + p[i + length:]
            for k in range(len(rest)):
                for run in (seg, [int(flip(v)) for v in reversed(seg)]):
                    q = rest[:k + 1] + run + rest[k + 1:]
                    if q != p and path_cost(np.array(q), cost) < base - tol:
                        found.append(("or-opt", i, length, k))
    return found


@pytest.mark.parametrize("home", [False, True])
def test_local_search_ends_where_no_move_helps(home):
    """No 2-opt or Or-opt move, enumerated one by one, shortens the path local search returns."""
    rng = np.random.default_rng(21 + home)
    for n in (1, 2, 3, 9, 14, 23):
        a, b = segments_instance(rng, n)
        cost = transition_costs(*node_arrays(a, b)[:2], travel_speed_mm_s=50.0,
                                home_mm=rng.uniform(0.0, 100.0, 3) if home else None)
        start = np.r_[0, 2 * rng.permutation(n) + rng.integers(1, 3, n)]
        out = local_search(start, cost)
        assert sorted(node_units(cost.shape[0])[out]) == list(range(n + 1)) and out[0] == 0
        assert path_cost(out, cost) <= path_cost(start, cost) + 1e-12
        assert _improving_moves(out, cost) == [], n


def test_unit_pairs_combine_the_nodes_of_each_pair_of_units():
    rng = np.random.default_rng(6)
    for n in (1, 2, 7):
        m = rng.random((2 * n + 1, 2 * n + 1))
        units = node_units(2 * n + 1)
        for combine, start in ((np.add, 0.0), (np.minimum, np.inf)):
            expected = np.full((n + 1, n + 1), start)
            for u in range(2 * n + 1):
                for v in range(2 * n + 1):
                    expected[units[u], units[v]] = combine(expected[units[u], units[v]], m[u, v])
            assert np.array_equal(unit_pairs(m, combine), expected)


def test_costs_must_be_symmetric_under_reversal():
    cost = next(c for c in INSTANCES if c.shape[0] >= 7).copy()
    cost[1, 4] += 1.0
    with pytest.raises(PlanningError, match="flip"):
        OrderingQP(cost)
    with pytest.raises(PlanningError, match="square"):
        OrderingQP(np.zeros((4, 4)))


# ----------------------------------------------------------------------------- plans


@pytest.fixture(scope="module")
def plans():
    from scanplan.cad.part import load_part
    from scanplan.planning.baseline import naive_plan
    from scanplan.planning.options import PlanOptions
    from scanplan.planning.part import plan_part

    out = {}
    for name in ("BoredCube.igs", "cube_cylinder.igs", "sunglasses_lens.igs"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            part = load_part(f"data/parts/{name}")
        out[name] = plan_part(part, SENSOR, PlanOptions())
        out[name + " naive"] = naive_plan(part, SENSOR, PlanOptions(reach="none"))
    return out


def _segment_set(plan: Plan) -> list:
    a, b, _ = scan_segments(plan)
    return sorted(tuple(np.round(np.r_[np.minimum(p, q), np.maximum(p, q)], 6)) for p, q in zip(a, b))


def test_ordering_never_increases_travel_on_bundled_plans(plans):
    for name, plan in plans.items():
        ordered = order_plan(plan, SENSOR)
        seq = ordered.sequence
        assert seq["travel_mm"] <= seq["file_order_travel_mm"] + 1e-6, name
        # scan times recomputed from the viewpoints, in their order, by the simulation's estimate
        assert seq["scan_time_s"] == pytest.approx(scan_time_s(ordered, SENSOR), rel=1e-9)
        assert seq["file_order_scan_time_s"] == pytest.approx(scan_time_s(plan, SENSOR), rel=1e-9)
        assert scan_time_s(ordered, SENSOR) <= scan_time_s(plan, SENSOR) + 1e-9
        assert seq["bound_s"] <= seq["tour_cost_s"] + 1e-9 and 0.0 <= seq["gap"] <= 1.0


def test_ordered_plan_is_the_same_scans_renumbered(plans):
    plan = plans["cube_cylinder.igs"]
    ordered = order_plan(plan, SENSOR)
    assert _segment_set(ordered) == _segment_set(plan)
    assert [vp.index for vp in ordered.viewpoints] == list(range(len(plan.viewpoints)))
    assert [t.id for t in ordered.trajectories] == list(range(len(plan.trajectories)))
    seen = []
    for t, rec in zip(ordered.trajectories, ordered.sequence["trajectories"]):
        source = plan.trajectories[rec["source_id"]]
        old = [plan.viewpoints[i] for i in source.viewpoints]
        new = [ordered.viewpoints[i] for i in t.viewpoints]
        if rec["reversed"]:
            old = old[::-1]
        assert [v.position_mm for v in new] == [v.position_mm for v in old]
        for v_new, v_old in zip(new, old):
            want = (v_old.scan_end_mm, v_old.scan_start_mm) if rec["reversed"] else (v_old.scan_start_mm, v_old.scan_end_mm)
            assert (v_new.scan_start_mm, v_new.scan_end_mm) == want
            assert v_new.trajectory_id == t.id
        assert [v.station for v in new] == list(range(len(new)))
        seen.extend(t.viewpoints)
    assert seen == list(range(len(ordered.viewpoints)))
    assert sorted(r["source_id"] for r in ordered.sequence["trajectories"]) == [t.id for t in plan.trajectories]


def test_ordered_plan_round_trips_and_is_deterministic(plans, tmp_path):
    plan = plans["sunglasses_lens.igs"]
    ordered = order_plan(plan, SENSOR, options=OrderOptions(home_mm=(0.0, 0.0, 400.0)))
    path = tmp_path / "ordered.json"
    ordered.write_json(path)
    back = read_plan(path)
    assert back == ordered and back.schema_version == "1.2" and back.sequence["qp_solver"] == "clarabel"
    assert back.to_json() == path.read_text()
    assert order_plan(plan, SENSOR, options=OrderOptions(home_mm=(0.0, 0.0, 400.0))).to_json() == path.read_text()
    assert order_plan(back, SENSOR).trajectories == order_plan(back, SENSOR).trajectories


def test_plan_versions(plans):
    plan = plans["BoredCube.igs"]
    d = json.loads(plan.to_json())
    assert d["schema_version"] == "1.0" and "sequence" not in d
    assert Plan.from_json_dict(d) == plan
    ordered = json.loads(order_plan(plan, SENSOR).to_json())
    ordered["schema_version"] = "1.0"
    with pytest.raises(PlanFileError, match="sequence"):
        Plan.from_json_dict(ordered)
    ordered["schema_version"] = "1.1"  # a 1.1 sequence does not record the QP's solver
    with pytest.raises(PlanFileError, match="sequence/qp_solver"):
        Plan.from_json_dict(ordered)
    older = {**ordered, "sequence": {k: v for k, v in ordered["sequence"].items() if k != "qp_solver"}}
    back = Plan.from_json_dict(older)  # read, and written back as it was
    assert back.schema_version == "1.1" and json.loads(back.to_json()) == older
    ordered["schema_version"] = "1.2"
    with pytest.raises(PlanFileError, match="sequence/qp_solver"):
        Plan.from_json_dict({**older, "schema_version": "1.2"})
    ordered["sequence"]["qp_solver"] = "gurobi"
    with pytest.raises(PlanFileError, match="sequence/qp_solver"):
        Plan.from_json_dict(ordered)
    ordered["sequence"]["qp_solver"] = "osqp"
    ordered["sequence"]["gap"] = "small"
    with pytest.raises(PlanFileError, match="sequence/gap"):
        Plan.from_json_dict(ordered)


def test_viewpoint_outside_trajectories_is_refused(plans):
    from dataclasses import replace

    plan = plans["BoredCube.igs"]
    broken = replace(plan, trajectories=plan.trajectories[1:])
    with pytest.raises(PlanningError, match="exactly one"):
        order_plan(broken, SENSOR)


def test_scene_moves_are_collision_free(plans, tmp_path):
    from scanplan.cad.part import load_part
    from scanplan.planning.moves import check_path
    from scanplan.visibility.scene import BoxObject, Scene

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part("data/parts/BoredCube.igs")
    table = BoxObject("table", np.array([300.0, 300.0, 20.0]), np.array([0.0, 0.0, -10.5]), np.eye(3))
    scene = Scene.from_part(part, (table,))
    ordered = order_plan(plans["BoredCube.igs"], SENSOR, scene=scene)
    seq = ordered.sequence
    a, b, _ = scan_segments(ordered)
    assert seq["collision_checked"] and len(seq["moves"]) == len(ordered.viewpoints) - 1
    for move in seq["moves"]:
        k = move["after_viewpoint"]
        v0, v1 = ordered.viewpoints[k], ordered.viewpoints[k + 1]
        ends = [np.r_[b[k], v0.phi_deg, v0.theta_deg, v0.psi_deg, v0.gamma_deg],
                np.r_[a[k + 1], v1.phi_deg, v1.theta_deg, v1.psi_deg, v1.gamma_deg]]
        path = np.vstack([ends[0], np.array(move["waypoints"]).reshape(-1, 7), ends[1]])
        free, _, _ = check_path(scene, SENSOR, path, step_mm=1.0)
        assert free == move["free"] and free
    straight = sum(float(np.linalg.norm(a[k + 1] - b[k])) for k in range(len(a) - 1))
    assert seq["travel_mm"] == pytest.approx(sum(m["length_mm"] for m in seq["moves"]), rel=1e-9)
    assert seq["travel_mm"] >= straight - 1e-6  # detours only lengthen the straight moves


def test_cli_order(plans, tmp_path):
    src = tmp_path / "plan.json"
    plans["BoredCube.igs"].write_json(src)
    out = tmp_path / "ordered.json"
    done = subprocess.run([sys.executable, "-m", "scanplan", "order", str(src), "-o", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert read_plan(out).sequence is not None
    bad = subprocess.run([sys.executable, "-m", "scanplan", "order", str(tmp_path / "missing.json"), "-o", str(out)],
                         capture_output=True, text=True, timeout=300)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1
