"""Triangulation of faces to a chordal tolerance: the metric's bound and the tolerance reached.

Truth: the chord bound of :func:`surface_metric` checked by brute force on
random short chords of a torus patch (an exact rational surface), and the
distance from dense random points of every triangle to the torus, computed
from the torus's implicit equation.
"""

from __future__ import annotations

import numpy as np
import pytest

from scanplan.errors import GeometryError
from scanplan.geometry import conversion
from scanplan.geometry.face_triangulation import chordal_deviation, surface_metric, triangulate_face
from scanplan.geometry.nurbs import surface_points
from scanplan.geometry.trim import TrimmedDomain

MAJOR, MINOR = 40.0, 10.0


def torus():
    s = conversion.torus_patch([0, 0, 0], [0, 0, 1], [1, 0, 0], MAJOR, MINOR, (0, np.pi), (-np.pi / 2, np.pi))
    return s, TrimmedDomain.rectangle(*s.domain)


def torus_distance(xyz):
    return np.abs(np.hypot(np.hypot(xyz[:, 0], xyz[:, 1]) - MAJOR, xyz[:, 2]) - MINOR)


def test_a_metric_chord_of_length_l_deviates_by_at_most_l_squared_over_8():
    s, dom = torus()
    metric = surface_metric(s, dom)
    rng = np.random.default_rng(11)
    u0, u1, v0, v1 = s.domain
    a = rng.uniform([u0, v0], [u1, v1], (2000, 2))
    step = rng.normal(size=(2000, 2)) * 0.05 * np.array([u1 - u0, v1 - v0])
    b = np.clip(a + step, [u0, v0], [u1, v1])
    mid = 0.5 * (a + b)
    pa, pb, pm = (surface_points(s, x[:, 0], x[:, 1]) for x in (a, b, mid))
    dev = np.linalg.norm(pm - 0.5 * (pa + pb), axis=1)
    length = np.linalg.norm((b - a) * metric.scale, axis=1)
    # the bound uses the second derivatives at sample lines, hence a small allowance
    assert np.all(dev <= 1.05 * length**2 / 8 + 1e-12)
    assert np.all((metric.relative > 0) & (metric.relative <= 1))


@pytest.mark.parametrize("tol", [0.2, 0.02])
def test_triangulate_face_reaches_the_tolerance(tol):
    s, dom = torus()
    tri, xyz = triangulate_face(s, dom, tol)
    np.testing.assert_allclose(xyz, surface_points(s, tri.uv[:, 0], tri.uv[:, 1]), atol=1e-12)
    assert torus_distance(xyz).max() < 1e-9
    assert chordal_deviation(s, tri.uv, xyz, tri.triangles).max() <= 0.9 * tol
    rng = np.random.default_rng(4)
    bary = rng.dirichlet(np.ones(3), (tri.triangles.shape[0], 16))  # (t, 16, 3)
    pts = np.einsum("tkj,tjd->tkd", bary, xyz[tri.triangles]).reshape(-1, 3)
    assert torus_distance(pts).max() <= tol


def test_chordal_deviation_is_zero_on_a_plane_and_the_sagitta_on_a_cylinder_ring():
    plane = conversion.plane_patch([0, 0, 0], [1, 0, 0], [0, 1, 0], (0, 30), (0, 40))
    uv = np.array([[0.0, 0.0], [30.0, 0.0], [0.0, 40.0]])
    xyz = surface_points(plane, uv[:, 0], uv[:, 1])
    assert chordal_deviation(plane, uv, xyz, np.array([[0, 1, 2]]))[0] < 1e-12
    # a triangle in the ring z = 0 of a quarter cylinder (one A7.1 segment, whose middle
    # parameter is the middle angle): the largest deviation is the quarter chord's sagitta,
    # at the midpoint of the edge from angle 0 to angle pi / 2
    r = 25.0
    cyl = conversion.cylinder_patch([0, 0, 0], [0, 0, 1], [1, 0, 0], r, (0, np.pi / 2), (0, 10))
    uv = np.array([[0.0, 0.0], [np.pi / 2, 0.0], [np.pi / 4, 0.0]])
    xyz = surface_points(cyl, uv[:, 0], uv[:, 1])
    dev = chordal_deviation(cyl, uv, xyz, np.array([[0, 1, 2]]))[0]
    assert dev == pytest.approx(r * (1 - np.cos(np.pi / 4)), rel=1e-12)


def test_triangulate_face_refuses_a_non_positive_tolerance():
    s, dom = torus()
    with pytest.raises(GeometryError, match="tolerance_mm"):
        triangulate_face(s, dom, 0.0)
