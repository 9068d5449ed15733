"""The exact model-space image S(B(t)) of a parameter-space curve.

Truth: geomdl (an independent NURBS evaluator) evaluates the surface at the
curve's points; straight edges and plane patches give known images. The
surfaces and trim curves are the designed hood's (data/parts/make_parts.py).
"""

from __future__ import annotations

import numpy as np
import pytest

from scanplan.errors import GeometryError
from scanplan.geometry.composition import curve_on_surface

from designed_parts import make_parts
from geomdl_reference import gd_surface_points


def gd_surface_points_at(surface, uv):
    return gd_surface_points(surface, uv[:, 0], uv[:, 1])


@pytest.mark.parametrize("piece", range(4))
def test_curve_on_surface_matches_geomdl(piece):
    surface = make_parts.hood_surface()
    outer, hole = make_parts.hood_outline()
    curve = [hole[0], hole[1], outer[2], make_parts.line((10.0, 140.0), (190.0, 12.0))][piece]
    image = curve_on_surface(surface, curve)
    t0, t1 = curve.domain
    t = np.linspace(t0, t1, 301)
    np.testing.assert_allclose(image.points(t), gd_surface_points_at(surface, curve.points(t)), rtol=0, atol=1e-9)
    # degree (p + q) d: 12 for the rational quadratic arcs, 6 for the line
    assert image.degree == (12 if piece < 3 else 6)


def test_curve_on_surface_keeps_straight_images_straight():
    surface = make_parts.hood_surface()
    plane = make_parts.plane_patch((1.0, 2.0, 3.0), (40.0, 10.0, 5.0), (-5.0, 30.0, 2.0))
    # the hood's front edge is a straight line in space (linear precision, unit weights there)
    edge = curve_on_surface(surface, make_parts.line((0.0, 0.0), (200.0, 0.0)))
    assert edge.degree == 1
    np.testing.assert_allclose(edge.points(np.array(edge.domain)), [[0, 0, 30], [200, 0, 60]], atol=1e-12)
    # a circle on a plane patch maps to an ellipse of the same degree, weights and knots
    circle = make_parts.arc((20.0, 15.0), 8.0, 0.0, 360.0)
    image = curve_on_surface(plane, circle)
    assert image.degree == 2 and np.array_equal(image.weights, circle.weights)
    t = np.linspace(*circle.domain, 101)
    uv = circle.points(t)
    np.testing.assert_allclose(image.points(t), gd_surface_points_at(plane, uv), rtol=0, atol=1e-12)


def test_curve_on_surface_rejects_bad_input():
    surface = make_parts.hood_surface()
    with pytest.raises(GeometryError, match="2D"):
        curve_on_surface(surface, make_parts.line((0.0, 0.0, 0.0), (1.0, 1.0, 1.0)))
    with pytest.raises(GeometryError, match="tolerance"):
        curve_on_surface(surface, make_parts.line((0.0, 0.0), (1.0, 1.0)), tolerance_mm=0.0)
