"""Array kernels of B-spline refinement: the exact product of two B-splines.

Truth: geomdl (an independent NURBS evaluator) evaluates both factors and the
product; the product's value must be the pointwise product of theirs.
"""

from __future__ import annotations

import numpy as np

from scanplan.geometry.bspline_kernels import multiply_bsplines
from scanplan.geometry.nurbs import NurbsCurve

from geomdl_reference import gd_curve_points


def test_multiply_bsplines_is_the_pointwise_product():
    rng = np.random.default_rng(20240611)
    knots = np.array([0, 0, 0, 0.3, 0.6, 0.6, 1, 1, 1.0])
    n = knots.size - 3
    a = rng.normal(size=(n, 3))
    b = rng.uniform(0.5, 2.0, n)
    t = np.linspace(0.0, 1.0, 61)
    q, kq, c = multiply_bsplines(2, knots, a, b)
    assert q == 4
    fa = gd_curve_points(NurbsCurve(2, knots, a, np.ones(n)), t)
    fb = gd_curve_points(NurbsCurve(2, knots, np.column_stack([b, b]), np.ones(n)), t)[:, 0]
    fc = gd_curve_points(NurbsCurve(q, kq, c, np.ones(c.shape[0])), t)
    assert np.abs(fc - fa * fb[:, None]).max() < 1e-12
    # continuity kept: simple knot 0.3 (C1 factors) -> multiplicity 3 in degree 4
    assert np.count_nonzero(kq == 0.3) == 3 and np.count_nonzero(kq == 0.6) == 4
