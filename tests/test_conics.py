"""Exact NURBS of conic arcs: parabolas, hyperbolas and IGES 104 implicit conics.

Truth is the analytic geometry itself (the implicit conic equations and the
textbook parametrizations) and geomdl as an independent NURBS evaluator.
"""

from __future__ import annotations

import numpy as np
import pytest

from scanplan.errors import GeometryError
from scanplan.geometry import conics
from scanplan.geometry.conversion import nurbs_parameter_to_angle
from scanplan.geometry.nurbs import curve_derivatives, curve_points

from geomdl_reference import gd_curve_points
from test_conversion import samples, tilted_frame

TOL = 1e-9


def test_parabola_and_hyperbola_arcs():
    x, y, _ = tilted_frame()
    v, f = np.array([0.0, 1.0, -2.0]), 1.75
    par = conics.parabola_arc(v, x, y, f, -3.0, 5.0)
    t = samples(-3.0, 5.0)
    rel = curve_points(par, t) - v
    # the NURBS parameter is t itself: V + t^2 / (4 f) X + t Y
    np.testing.assert_allclose(rel, (t**2 / (4 * f))[:, None] * x + t[:, None] * y, atol=1e-12)
    assert np.all(par.weights == 1.0)
    c, a, b = np.array([5.0, 0.0, 1.0]), 2.0, 3.0
    hyp = conics.hyperbola_arc(c, x, y, a, b, -1.2, 2.1)
    s = samples(-1.2, 2.1)
    rel = gd_curve_points(hyp, s) - c
    assert np.abs((rel @ x / a) ** 2 - (rel @ y / b) ** 2 - 1).max() < TOL
    assert np.all(rel @ x > 0)
    # documented parameter map: tanh((t - t_mid)/2) = tanh((t1 - t0)/4) (2 u - 1)
    u = (s + 1.2) / 3.3
    th = 0.45 + 2 * np.arctanh(np.tanh(3.3 / 4) * (2 * u - 1))
    np.testing.assert_allclose(rel @ y, b * np.sinh(th), atol=1e-9)


# ---------------------------------------------------------------------------
# IGES 104 conics
# ---------------------------------------------------------------------------


def conic_coefficients(quad: np.ndarray, centre: np.ndarray, rot: float, k: float) -> tuple[float, ...]:
    """Coefficients of ``(p - c)^T R Q R^T (p - c) = k`` expanded, times a random scale."""
    r = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
    m = r @ quad @ r.T
    lin = -2 * m @ centre
    f = centre @ m @ centre - k
    return tuple(3.7 * np.array([m[0, 0], 2 * m[0, 1], m[1, 1], lin[0], lin[1], f]))


def implicit(coef: tuple[float, ...], pts: np.ndarray) -> np.ndarray:
    a, b, c, d, e, f = coef
    x, y = pts[:, 0], pts[:, 1]
    return a * x * x + b * x * y + c * y * y + d * x + e * y + f


def test_classify_conic():
    assert conics.classify_conic(1, 0, 1) == "ellipse"
    assert conics.classify_conic(1, 3, 1) == "hyperbola"
    assert conics.classify_conic(1, 2, 1) == "parabola"
    assert conics.classify_conic(0, 0, 2) == "parabola"
    assert conics.classify_conic(2, -1, 3) == "ellipse"
    assert conics.classify_conic(0, 1, 0) == "hyperbola"
    with pytest.raises(GeometryError):
        conics.classify_conic(0, 0, 0)


def test_conic_ellipse_runs_counter_clockwise_from_start_to_end():
    centre, rot, a, b = np.array([3.0, -1.0]), 0.6, 5.0, 2.0
    coef = conic_coefficients(np.diag([1 / a**2, 1 / b**2]), centre, rot, 1.0)
    r = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])

    def point(th):
        return centre + r @ np.array([a * np.cos(th), b * np.sin(th)])

    for th0, th1 in ((0.3, 2.0), (2.0, 0.3), (-2.5, 2.9)):
        arc = conics.conic_arc_from_implicit(*coef, 4.0, point(th0), point(th1))
        t = samples(*arc.domain)
        pts = curve_points(arc, t)
        assert np.abs(pts[:, 2] - 4.0).max() == 0.0
        assert np.abs(implicit(coef, pts[:, :2])).max() < 1e-9 * 3.7
        np.testing.assert_allclose(pts[:2, :2], [point(th0), point(th1)], atol=1e-9)
        d = curve_derivatives(arc, t, 1)[:, 1, :2]
        rel = pts[:, :2] - centre
        assert np.all(rel[:, 0] * d[:, 1] - rel[:, 1] * d[:, 0] > 0)  # counter-clockwise
        # the arc is the counter-clockwise piece: its midpoint lies at the mean eccentric angle
        sweep = np.mod(th1 - th0, 2 * np.pi)
        mid = nurbs_parameter_to_angle([np.mean(arc.domain)], *arc.domain)[0]
        assert mid - arc.domain[0] == pytest.approx(sweep / 2, abs=1e-9)
        np.testing.assert_allclose(curve_points(arc, [arc.domain[0] + sweep / 2])[0, :2],
                                   point(th0 + sweep / 2), atol=1e-9)
    full = conics.conic_arc_from_implicit(*coef, 0.0, point(1.0), point(1.0))
    assert full.domain[1] - full.domain[0] == pytest.approx(2 * np.pi)


def test_conic_hyperbola_both_branches():
    centre, rot, a, b = np.array([-2.0, 1.0]), -0.4, 1.5, 0.8
    coef = conic_coefficients(np.diag([1 / a**2, -1 / b**2]), centre, rot, 1.0)
    r = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])

    def point(t, branch):
        return centre + r @ np.array([branch * a * np.cosh(t), b * np.sinh(t)])

    for branch, (t0, t1) in ((1, (-1.0, 1.5)), (-1, (0.8, -2.0))):
        arc = conics.conic_arc_from_implicit(*coef, -1.0, point(t0, branch), point(t1, branch))
        s = samples(*arc.domain)
        pts = curve_points(arc, s)[:, :2]
        assert np.abs(implicit(coef, pts)).max() < 1e-9 * 3.7 * np.abs(pts).max() ** 2
        np.testing.assert_allclose(pts[:2], [point(t0, branch), point(t1, branch)], atol=1e-9)
        # stays on the branch of the end points
        assert np.all(branch * ((pts - centre) @ r[:, 0]) > 0)
    with pytest.raises(GeometryError, match="different branches"):
        conics.conic_arc_from_implicit(*coef, 0.0, point(0.0, 1), point(0.0, -1))
    # the degenerate hyperbola x^2 - y^2 = 0 is a pair of lines
    with pytest.raises(GeometryError, match="degenerate"):
        conics.conic_arc_from_implicit(1, 0, -1, 0, 0, 0, 0.0, (1.0, 1.0), (2.0, 2.0))


def test_conic_parabola_rotated():
    # y' = x'^2 / 4 (focal length 1) rotated by 0.9 and moved to (2, 3)
    rot, vertex = 0.9, np.array([2.0, 3.0])
    r = np.array([[np.cos(rot), -np.sin(rot)], [np.sin(rot), np.cos(rot)]])
    m = r @ np.diag([0.25, 0.0]) @ r.T
    axis = r @ np.array([0.0, 1.0])
    lin = -2 * m @ vertex - axis
    coef = (m[0, 0], 2 * m[0, 1], m[1, 1], lin[0], lin[1], vertex @ m @ vertex + axis @ vertex)
    assert conics.classify_conic(*coef[:3]) == "parabola"

    def point(s):
        return vertex + r @ np.array([s, s * s / 4])

    for s0, s1 in ((-3.0, 2.0), (4.0, -1.0)):
        arc = conics.conic_arc_from_implicit(*coef, 2.5, point(s0), point(s1))
        pts = curve_points(arc, samples(*arc.domain))[:, :2]
        assert np.abs(implicit(coef, pts)).max() < 1e-9 * np.abs(pts).max()
        np.testing.assert_allclose(pts[:2], [point(s0), point(s1)], atol=1e-9)
        assert np.all(arc.weights == 1.0)
    with pytest.raises(GeometryError, match="off the parabola"):
        conics.conic_arc_from_implicit(*coef, 0.0, point(0.0) + [0.0, 0.1], point(1.0))
