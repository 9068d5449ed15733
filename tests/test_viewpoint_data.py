"""The viewpoint program's data: reach, cuts (equations 18 to 21) and the solution record.

Truth: distances computed independently (least-squares foot points on the
sight line, plain plane distances), checked against the cuts' constraint values
evaluated on floats and against their violations.
"""

from __future__ import annotations

import numpy as np
import pytest

from scanplan.errors import PlanningError
from scanplan.formulations.viewpoint_data import HalfSpaceCut, PointClearanceCut, Reach, Solution
from scanplan.frames import frame_from_axes

L = 200.0  # the program's length scale, mm
FRAME = frame_from_axes(np.array([0.0, 0.0, -1.0]), np.array([0.0, 1.0, 0.0]))


def foot_on_line(w, c, q):
    """The point of the line through c and q nearest to w, by least squares."""
    lam = np.linalg.lstsq((q - c)[:, None], w - c, rcond=None)[0][0]
    return c + lam * (q - c)


def test_reach_violations_are_the_distances_into_the_sphere_and_out_of_the_box():
    reach = Reach(np.array([1.0, 2.0, 3.0]), 50.0, np.array([-100.0, -100.0, 0.0]), np.array([100.0, 100.0, 400.0]))
    inside = np.array([1.0, 2.0, 33.0])  # 30 mm from the centre
    assert reach.violations(inside) == pytest.approx((20.0, 0.0))
    outside = np.array([1.0, 130.0, 3.0])  # out of the sphere, 30 mm beyond the box in y
    assert reach.violations(outside) == pytest.approx((0.0, 30.0))
    assert Reach().violations(np.array([1e6, -1e6, 0.0])) == (0.0, 0.0)


def test_half_space_cut_value_is_the_signed_plane_distance():
    cut = HalfSpaceCut(np.array([0.0, 3.0, 4.0]), 10.0)  # normalised to (0, 0.6, 0.8)
    rng = np.random.default_rng(0)
    for c in rng.uniform(-100, 100, (20, 3)):
        dist = 0.6 * c[1] + 0.8 * c[2] - 10.0
        g = HalfSpaceCut.constraint(c, FRAME, cut.params(np.zeros((1, 3))), L)
        assert g * L == pytest.approx(dist, abs=1e-9)
        assert cut.violation_mm(c, FRAME, np.zeros((1, 3))) == pytest.approx(max(-dist, 0.0), abs=1e-9)


@pytest.mark.parametrize("sided", [False, True])
def test_clearance_cut_sign_and_violation_follow_the_distance_to_the_sight_line(sided):
    rng = np.random.default_rng(1 + sided)
    targets = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]])
    margin = 5.0
    for _ in range(40):
        c = rng.uniform(-50, 50, 3) + [0.0, 0.0, 200.0]
        w = rng.uniform(-20, 20, 3) + [0.0, 0.0, 80.0]
        q = targets[1]
        gap = foot_on_line(w, c, q) - w
        side = gap / np.linalg.norm(gap) if sided else None
        cut = PointClearanceCut(w, 1, margin, side)
        dist = float(np.linalg.norm(gap))  # with that side, the sided distance is the distance itself
        g = PointClearanceCut.constraint(c, FRAME, cut.params(targets), L)
        if abs(dist - margin) > 1e-6:
            assert np.sign(g) == np.sign(dist - margin)
        assert cut.violation_mm(c, FRAME, targets) == pytest.approx(max(margin - dist, 0.0), abs=1e-9)
        if sided:
            assert g * L == pytest.approx(dist - margin, abs=1e-9)


def test_clearance_cut_near_its_boundary_reads_distance_minus_margin_over_the_scale():
    # (21a) divided by 2 m L^3: at distance m + e from a line of length L, g = e / L to first order
    c, q = np.array([0.0, 0.0, L]), np.zeros(3)
    margin, e = 5.0, 1e-4
    w = np.array([margin + e, 0.0, 0.5 * L])
    g = PointClearanceCut.constraint(c, FRAME, PointClearanceCut(w, 0, margin).params(q[None]), L)
    assert g == pytest.approx(e / L, rel=1e-3)


@pytest.mark.parametrize("kind", [HalfSpaceCut, PointClearanceCut])
def test_neutral_slots_hold_for_every_pose(kind):
    rng = np.random.default_rng(3)
    for c in rng.uniform(-1000, 1000, (50, 3)):
        assert kind.constraint(c, FRAME, kind.neutral_params(L), L) >= 0


def test_solution_names_its_worst_violation():
    pose = np.array([1.0, 2.0, 3.0, 0.0, 180.0, 0.0, 16.0])
    empty = np.zeros(0)
    sol = Solution("infeasible", pose, 1.0, empty, empty, empty, empty, empty, empty,
                   {"standoff": 0.5, "fov": 2.0, "cuts": 0.0}, 3, 0.01, "ipopt", "Infeasible_Problem_Detected")
    assert not sol.optimal
    assert sol.max_violation == 2.0 and sol.worst_violation == "fov"
    np.testing.assert_array_equal(sol.position_mm, [1.0, 2.0, 3.0])
    np.testing.assert_allclose(sol.frame @ sol.frame.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(sol.frame[:, 2], [0.0, 0.0, -1.0], atol=1e-12)  # theta = 180: looking down


def test_bad_data_is_refused():
    with pytest.raises(PlanningError, match="box_min_mm <= box_max_mm"):
        Reach(box_min_mm=np.ones(3), box_max_mm=np.zeros(3))
    with pytest.raises(PlanningError, match="radius_mm"):
        Reach(radius_mm=-1.0)
    with pytest.raises(PlanningError, match="non-zero"):
        HalfSpaceCut(np.zeros(3), 1.0)
    with pytest.raises(PlanningError, match="offset_mm"):
        HalfSpaceCut(np.ones(3), np.nan)
    with pytest.raises(PlanningError, match="target_index"):
        PointClearanceCut(np.zeros(3), True, 1.0)
    with pytest.raises(PlanningError, match="margin_mm"):
        PointClearanceCut(np.zeros(3), 0, 0.0)
    with pytest.raises(PlanningError, match="target_index"):
        PointClearanceCut(np.zeros(3), 2, 1.0).params(np.zeros((2, 3)))
