"""Adaptive curve discretization against analytic chord errors."""

import numpy as np
import pytest

from scanplan.errors import GeometryError
from scanplan.geometry.discretize import adaptive_parameters, adaptive_parameters_many, adaptive_samples_many


def circle(radius):
    return lambda t: radius * np.stack([np.cos(t), np.sin(t)], axis=1)


@pytest.mark.parametrize("tol", [1e-1, 1e-2, 1e-4])
def test_circle_chord_error_within_tolerance_and_near_minimal(tol):
    r = 50.0
    t = adaptive_parameters(circle(r), [0.0, 2 * np.pi], tol)
    # exact sagitta of each chord of a circle
    sagitta = r * (1 - np.cos(np.diff(t) / 2))
    assert sagitta.max() <= tol
    # a uniform polygon needs n with r (1 - cos(pi / n)) <= tol; bisection at most doubles it
    n_min = np.pi / np.arccos(1 - tol / r)
    assert t.size - 1 <= 2 * n_min + 8


def test_breaks_are_kept_and_line_needs_no_refinement():
    t = adaptive_parameters(lambda s: np.stack([s, 2 * s, -s], axis=1), [0.0, 0.3, 1.0], 1e-9, per_interval=1)
    assert np.allclose(t, [0.0, 0.3, 1.0])


def test_kink_inside_an_interval_is_resolved():
    f = lambda s: np.stack([s, np.abs(s - 0.37)], axis=1)
    t = adaptive_parameters(f, [0.0, 1.0], 1e-6)
    p = f(t)
    mid = f(0.5 * (t[:-1] + t[1:]))
    assert np.abs(0.5 * (p[:-1] + p[1:]) - mid).max() <= 1e-6 + 1e-12


def test_bad_input_is_a_geometry_error():
    with pytest.raises(GeometryError):
        adaptive_parameters(circle(1.0), [1.0, 1.0], 1e-3)
    with pytest.raises(GeometryError):
        adaptive_parameters(circle(1.0), [0.0, 1.0], 0.0)
    with pytest.raises(GeometryError):
        adaptive_parameters(circle(1.0), [0.0, 1.0], 1e-12, max_points=100)


def test_curves_refined_together_get_the_parameters_each_gets_alone():
    """One evaluation a round for several curves changes no curve's polyline."""
    curves = [circle(50.0), lambda s: np.stack([s, np.abs(s - 0.37)], axis=1), circle(0.3)]
    breaks = [[0.0, np.pi, 2 * np.pi], [0.0, 1.0], [0.5, 2.0]]
    calls = []

    def evaluate(t, owner):
        calls.append(t.size)
        out = np.empty((t.size, 2))
        for i, f in enumerate(curves):
            out[owner == i] = f(t[owner == i])
        return out

    together = adaptive_parameters_many(evaluate, breaks, 1e-4)
    alone = [adaptive_parameters(f, b, 1e-4) for f, b in zip(curves, breaks)]
    assert len(together) == 3
    for a, b in zip(together, alone):
        np.testing.assert_array_equal(a, b)
    # one call a round: as many as the curve that needs the most rounds makes alone
    alone_calls = []
    for f, b in zip(curves, breaks):
        count = []
        adaptive_parameters(lambda t, f=f, count=count: count.append(1) or f(t), b, 1e-4)
        alone_calls.append(len(count))
    assert len(calls) == max(alone_calls)
    assert len(calls) < sum(alone_calls)


def test_many_checks_every_curve():
    with pytest.raises(GeometryError):
        adaptive_parameters_many(lambda t, o: circle(1.0)(t), [[0.0, 1.0], [2.0, 2.0]], 1e-3)
    with pytest.raises(GeometryError):  # the point budget holds per curve
        adaptive_parameters_many(lambda t, o: circle(1.0)(t), [[0.0, 1.0], [0.0, 6.0]], 1e-12, max_points=100)
    assert adaptive_parameters_many(lambda t, o: circle(1.0)(t), [], 1e-3) == []


@pytest.mark.parametrize("breaks", [[[0.0, np.pi, 2 * np.pi]], [[0.0, np.pi], [0.5, 2.0], [1.0, 1.5, 4.0]]])
def test_samples_are_the_points_of_the_parameters(breaks):
    """The points kept while refining are those ``evaluate`` gives at the parameters returned."""
    radii = np.array([50.0, 0.3, 7.0])

    def evaluate(t, owner):
        return radii[owner, None] * np.stack([np.cos(t), np.sin(t)], axis=1)

    ts, points = adaptive_samples_many(evaluate, breaks, 1e-4)
    assert [t.size for t in ts] == [p.shape[0] for p in points]
    for i, (t, p, expected) in enumerate(zip(ts, points, adaptive_parameters_many(evaluate, breaks, 1e-4))):
        np.testing.assert_array_equal(t, expected)
        np.testing.assert_array_equal(p, evaluate(t, np.full(t.size, i)))
    assert adaptive_samples_many(evaluate, [], 1e-3) == ([], [])
