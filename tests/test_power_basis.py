"""Exact B-splines of IGES 112 power-form splines, against scipy's piecewise polynomials."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import BSpline, PPoly

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import curve_points
from scanplan.geometry.power_basis import polynomial_spline

TOL = 1e-9


def iges_coefficients(pp: list[PPoly]) -> tuple[np.ndarray, np.ndarray]:
    """scipy PPoly (highest power first, local s) to IGES (A, B, C, D) per segment and axis."""
    breaks = pp[0].x
    coef = np.stack([p.c[::-1].T for p in pp], axis=1)  # (N, dim, k)
    return breaks, coef


@pytest.mark.parametrize("degree", [1, 2, 3])
def test_polynomial_spline_of_a_smooth_spline_keeps_simple_knots(degree):
    rng = np.random.default_rng(degree)
    inner = np.array([0.4, 1.1, 2.0, 2.3])
    knots = np.concatenate([[0.0] * (degree + 1), inner, [3.0] * (degree + 1)])
    ctrl = rng.normal(scale=10.0, size=(knots.size - degree - 1, 3))
    pps = [PPoly.from_spline(BSpline(knots, ctrl[:, k], degree)) for k in range(3)]
    keep = np.diff(pps[0].x) > 0
    pps = [PPoly(p.c[:, keep], np.concatenate([p.x[:-1][keep], [p.x[-1]]])) for p in pps]
    breaks, coef = iges_coefficients(pps)
    curve = polynomial_spline(breaks, coef, degree)
    assert curve.degree == degree
    np.testing.assert_allclose(curve.knots, knots, atol=1e-12)  # C^(p-1): simple knots
    t = np.linspace(0.0, 3.0, 301)
    truth = np.column_stack([p(t) for p in pps])
    assert np.abs(curve_points(curve, t) - truth).max() < TOL * 10


def test_polynomial_spline_with_corners_and_zero_padding():
    # cubic pieces meeting with C0 at t = 1 and C1 at t = 2, IGES 4-coefficient form, 2-D
    breaks = np.array([0.0, 1.0, 2.0, 4.0])
    coef = np.zeros((3, 2, 4))
    coef[0] = [[0, 1, 0, 1], [0, 0, 1, 0]]  # x = s + s^3, y = s^2
    coef[1] = [[2, 0, 1, 0], [1, 2, 0, 0]]  # slope jumps in x at t = 1 (4 -> 0): C0
    coef[2, :, 0] = [3, 3]  # x(s=1) = 3, y = 3
    coef[2, :, 1] = [2, 2]  # matching first derivatives: C1
    curve = polynomial_spline(breaks, coef, 3)
    assert np.count_nonzero(curve.knots == 1.0) == 3 and np.count_nonzero(curve.knots == 2.0) == 2
    t = np.linspace(0, 4, 81)
    i = np.clip(np.searchsorted(breaks, t, side="right") - 1, 0, 2)
    s = t - breaks[i]
    truth = np.einsum("mdk,mk->md", coef[i], s[:, None] ** np.arange(4))
    assert np.abs(curve_points(curve, t) - truth).max() < 1e-10
    # a single quadratic piece given with four coefficients (D = 0) is degree 2
    quad = polynomial_spline(breaks[:2], np.concatenate([coef[:1, :, :3], np.zeros((1, 2, 1))], axis=2), 2)
    assert quad.degree == 2
    np.testing.assert_allclose(curve_points(quad, [0.5])[0], [0.5, 0.25], atol=1e-14)
    with pytest.raises(GeometryError, match="jumps"):
        bad = coef.copy()
        bad[1, 0, 0] += 0.5
        polynomial_spline(breaks, bad, 3)
    with pytest.raises(GeometryError, match="above degree"):
        polynomial_spline(breaks, coef, 2)
