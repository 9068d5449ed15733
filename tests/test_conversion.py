"""Exact NURBS of analytic curves and surfaces, checked against the analytic shapes.

Truth is the analytic geometry itself (distance to an axis equals the radius,
the ellipse equation, the textbook parametrizations) and geomdl as an
independent NURBS evaluator.
"""

from __future__ import annotations

import numpy as np
import pytest

from scanplan.errors import GeometryError
from scanplan.geometry import conversion as cv
from scanplan.geometry.nurbs import (
    NurbsCurve,
    NurbsSurface,
    curve_derivatives,
    curve_points,
    surface_derivatives,
    surface_points,
)

from scanplan.geometry.projection import closest_point_on_curve

from geomdl_reference import gd_curve_points, gd_surface_points

TOL = 1e-9


def tilted_frame() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    z = np.array([1.0, -2.0, 2.0]) / 3.0
    x = np.array([2.0, 2.0, 1.0]) / 3.0
    return x, np.cross(z, x), z


def samples(lo: float, hi: float, n: int = 200, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.concatenate([[lo, hi], rng.uniform(lo, hi, n)])


def uv_samples(surface: NurbsSurface, n: int = 300, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    u0, u1, v0, v1 = surface.domain
    rng = np.random.default_rng(seed)
    u = np.concatenate([[u0, u1, u0, u1], rng.uniform(u0, u1, n)])
    v = np.concatenate([[v0, v0, v1, v1], rng.uniform(v0, v1, n)])
    return u, v


def assert_c1_across_knots(curve: NurbsCurve, eps: float = 1e-7) -> None:
    """First derivatives agree on both sides of every interior knot."""
    inner = np.unique(curve.knots[curve.degree + 1 : -curve.degree - 1])
    if inner.size == 0:
        return
    left = curve_derivatives(curve, inner - eps, 2)
    right = curve_derivatives(curve, inner + eps, 2)
    scale = np.linalg.norm(left[:, 2], axis=1).max() + 1.0
    assert np.abs(left[:, 1] - right[:, 1]).max() < 10 * eps * scale


# ---------------------------------------------------------------------------
# Circles and their parameter maps
# ---------------------------------------------------------------------------

SWEEPS = [0.3, np.pi / 2, np.pi / 2 + 1e-3, np.pi, 1.5 * np.pi, 2 * np.pi - 0.01, 2 * np.pi]


@pytest.mark.parametrize("sweep", SWEEPS)
def test_circular_arc_lies_on_the_circle_and_spans_the_angles(sweep):
    x, y, z = tilted_frame()
    centre, r, a0 = np.array([10.0, -4.0, 7.0]), 23.5, -0.7
    arc = cv.circular_arc(centre, x, y, r, a0, a0 + sweep)
    n = cv.arc_segment_count(sweep)
    assert n == int(np.ceil(sweep / (np.pi / 2) - 1e-9))
    assert arc.control_points.shape == (2 * n + 1, 3) and arc.degree == 2
    assert arc.domain == pytest.approx((a0, a0 + sweep), abs=1e-15)
    t = samples(*arc.domain)
    pts = gd_curve_points(arc, t)
    rel = pts - centre
    assert np.abs(np.linalg.norm(rel, axis=1) - r).max() < TOL * r
    assert np.abs(rel @ z).max() < TOL * r
    # ends at the requested angles
    ends = centre + r * (np.cos([a0, a0 + sweep])[:, None] * x + np.sin([a0, a0 + sweep])[:, None] * y)
    np.testing.assert_allclose(pts[:2], ends, atol=TOL * r)
    # the parameter map gives the angle of every point
    angle = cv.nurbs_parameter_to_angle(t, a0, a0 + sweep)
    expected = centre + r * (np.cos(angle)[:, None] * x + np.sin(angle)[:, None] * y)
    assert np.abs(pts - expected).max() < TOL * r
    np.testing.assert_allclose(cv.angle_to_nurbs_parameter(angle, a0, a0 + sweep), t, atol=1e-12)
    # knots are the segment-boundary angles, where parameter and angle coincide
    inner = np.unique(arc.knots[3:-3])
    np.testing.assert_allclose(cv.nurbs_parameter_to_angle(inner, a0, a0 + sweep), inner, atol=1e-14)
    assert_c1_across_knots(arc)
    # counter-clockwise about z
    d = curve_derivatives(arc, t, 1)[:, 1]
    assert np.all(np.cross(rel, d) @ z > 0)


def test_circular_arc_in_parameter_space_and_bad_input():
    arc = cv.circular_arc([1.0, 2.0], [0.0, 3.0], [-1.0, 0.5], 0.5, 0.0, np.pi)
    assert arc.dim == 2
    pts = curve_points(arc, samples(*arc.domain))
    assert np.abs(np.linalg.norm(pts - [1.0, 2.0], axis=1) - 0.5).max() < TOL
    np.testing.assert_allclose(pts[0], [1.0, 2.5], atol=1e-12)  # angle 0 along x_axis
    np.testing.assert_allclose(curve_points(arc, [np.pi / 2])[0], [0.5, 2.0], atol=1e-12)
    with pytest.raises(GeometryError, match="at most 2 pi"):
        cv.circular_arc([0, 0, 0], [1, 0, 0], [0, 1, 0], 1.0, 0.0, 7.0)
    with pytest.raises(GeometryError, match="parallel"):
        cv.circular_arc([0, 0, 0], [1, 0, 0], [2, 0, 0], 1.0, 0.0, 1.0)
    with pytest.raises(GeometryError, match="positive"):
        cv.circular_arc([0, 0, 0], [1, 0, 0], [0, 1, 0], -1.0, 0.0, 1.0)


@pytest.mark.parametrize("sweep", [1e-3, 0.5 * np.pi, 2.0, np.pi, 4.0, 1.5 * np.pi, 2.0 * np.pi])
def test_circular_arc_about_the_coordinate_axes_is_circular_arc_bit_for_bit(sweep):
    rng = np.random.default_rng(int(sweep * 1000))
    for dim in (2, 3):
        center = rng.normal(size=dim) * 50.0
        a0 = float(rng.uniform(0.0, 2.0 * np.pi))
        e1, e2 = np.eye(dim)[0], np.eye(dim)[1]
        ref = cv.circular_arc(center, e1, e2, 3.5, a0, a0 + sweep)
        arc = cv.circular_arc_xy(center, 3.5, a0, a0 + sweep)
        for name in ("knots", "control_points", "weights"):
            np.testing.assert_array_equal(getattr(arc, name), getattr(ref, name))
    for args in (([0.0, 0.0, np.inf], 1.0, 0.0, 1.0), ([0.0, 0.0], 0.0, 0.0, 1.0), ([0.0, 0.0], 1.0, 0.0, 7.0)):
        with pytest.raises(GeometryError) as expected:
            cv.circular_arc(args[0], np.eye(len(args[0]))[0], np.eye(len(args[0]))[1], *args[1:])
        with pytest.raises(GeometryError) as got:
            cv.circular_arc_xy(*args)
        assert str(got.value) == str(expected.value)


def test_ellipse_arc_satisfies_the_ellipse_equation():
    x, y, _ = tilted_frame()
    centre, a, b = np.array([1.0, 2.0, 3.0]), 7.0, 2.5
    arc = cv.ellipse_arc(centre, x, y, a, b, 0.4, 4.0)
    t = samples(*arc.domain)
    rel = curve_points(arc, t) - centre
    assert np.abs((rel @ x / a) ** 2 + (rel @ y / b) ** 2 - 1).max() < TOL
    ecc = cv.nurbs_parameter_to_angle(t, 0.4, 4.0)  # eccentric angle
    np.testing.assert_allclose(rel @ x, a * np.cos(ecc), atol=TOL * a)
    np.testing.assert_allclose(rel @ y, b * np.sin(ecc), atol=TOL * a)
    assert_c1_across_knots(arc)


# ---------------------------------------------------------------------------
# Analytic patches
# ---------------------------------------------------------------------------


def start_for(angles: tuple[float, float]) -> float:
    """An ``angle_start`` that puts a partial sweep in the middle of ``[start, start + 2 pi)``."""
    return angles[0] - 0.5 * (2 * np.pi - (angles[1] - angles[0]))


def check_patch(surface, point_of, to_analytic, maps, ranges):
    """Shared checks for a patch with analytic point function and inverse.

    ``maps`` are per direction either None (NURBS parameter = analytic) or the
    (angle0, angle1) of a circular direction; ``ranges`` the requested ranges.
    """
    assert surface.domain == pytest.approx((*ranges[0], *ranges[1]), abs=1e-14)
    u, v = uv_samples(surface)
    pts = surface_points(surface, u, v)
    assert np.abs(gd_surface_points(surface, u[:40], v[:40]) - pts[:40]).max() < 1e-10

    def to_analytic_params(x, m):
        return x if m is None else cv.nurbs_parameter_to_angle(x, *m)

    def to_nurbs_params(x, m):
        return x if m is None else cv.angle_to_nurbs_parameter(x, *m)

    a, b = to_analytic_params(u, maps[0]), to_analytic_params(v, maps[1])
    # NURBS point = analytic point at the mapped parameters (covers the residual test too)
    scale = max(1.0, np.abs(pts).max())
    assert np.abs(pts - point_of(a, b)).max() < TOL * scale
    # corners at the requested parameters
    ends = point_of(np.array([ranges[0][0], ranges[0][1]]), np.array([ranges[1][0], ranges[1][1]]))
    np.testing.assert_allclose(pts[[0, 3]], ends, atol=TOL * scale)
    # inverse parametrization round trip, through the angle maps
    back = to_analytic(pts)
    uu, vv = to_nurbs_params(back[:, 0], maps[0]), to_nurbs_params(back[:, 1], maps[1])
    interior = np.linalg.norm(np.cross(*surface_derivatives(surface, u, v, 1)[:, [1, 0], [0, 1]].transpose(1, 0, 2)),
                              axis=1) > 1e-9 * scale**2
    for got, want, m in ((uu, u, maps[0]), (vv, v, maps[1])):
        diff = got - want
        if m is not None and m[1] - m[0] == pytest.approx(2 * np.pi):  # a full turn: the seam is 0 or 2 pi
            diff = np.mod(diff + np.pi, 2 * np.pi) - np.pi
        assert np.abs(diff[interior]).max() < 1e-9
    return pts


def outward(surface, u, v, centre_of):
    d = surface_derivatives(surface, u, v, 1)
    n = np.cross(d[:, 1, 0], d[:, 0, 1])
    return np.einsum("ij,ij->i", n, d[:, 0, 0] - centre_of(d[:, 0, 0]))


def test_plane_patch():
    o, du, dv = np.array([1.0, 2.0, 3.0]), np.array([2.0, 0.0, 1.0]), np.array([0.5, 1.0, 0.0])
    surf = cv.plane_patch(o, du, dv, (-1.0, 3.0), (0.5, 2.0))
    check_patch(surf, lambda a, b: o + a[:, None] * du + b[:, None] * dv,
                lambda p: cv.plane_parameters(p, o, du, dv), (None, None), ((-1.0, 3.0), (0.5, 2.0)))
    with pytest.raises(GeometryError, match="parallel"):
        cv.plane_patch(o, du, 2 * du, (0, 1), (0, 1))


@pytest.mark.parametrize("angles", [(0.2, 1.0), (-1.0, 2.5), (0.0, 2 * np.pi)])
def test_cylinder_patch(angles):
    x, y, z = tilted_frame()
    o, r, heights = np.array([5.0, -3.0, 2.0]), 12.0, (-4.0, 30.0)
    surf = cv.cylinder_patch(o, 2 * z, x + 0.3 * z, r, angles, heights)  # ref_dir not orthogonal

    def point(a, h):
        return o + r * (np.cos(a)[:, None] * x + np.sin(a)[:, None] * y) + h[:, None] * z

    pts = check_patch(surf, point, lambda p: cv.cylinder_parameters(p, o, z, x, angle_start=start_for(angles)),
                      (angles, None), (angles, heights))
    rel = pts - o
    assert np.abs(np.linalg.norm(rel - np.outer(rel @ z, z), axis=1) - r).max() < TOL * r
    u, v = uv_samples(surf, 50)
    assert np.all(outward(surf, u, v, lambda p: o + np.outer((p - o) @ z, z)) > 0)
    # C1 across the knot lines of the circular direction
    for k in np.unique(surf.knots_u[3:-3]):
        dl = surface_derivatives(surf, np.array([k - 1e-8]), np.array([1.0]), 1)[0, 1, 0]
        dr = surface_derivatives(surf, np.array([k + 1e-8]), np.array([1.0]), 1)[0, 1, 0]
        assert np.abs(dl - dr).max() < 1e-5


def test_cone_patch_with_and_without_apex():
    x, y, z = tilted_frame()
    o, half = np.array([0.0, 1.0, 2.0]), 0.35
    for r0, heights in ((4.0, (-2.0, 9.0)), (0.0, (0.0, 5.0))):
        surf = cv.cone_patch(o, z, x, r0, half, (0.5, 4.0), heights)

        def point(a, h, r0=r0):
            rad = r0 + h * np.tan(half)
            return o + rad[:, None] * (np.cos(a)[:, None] * x + np.sin(a)[:, None] * y) + h[:, None] * z

        check_patch(surf, point, lambda p: cv.cone_parameters(p, o, z, x, start_for((0.5, 4.0))), ((0.5, 4.0), None), ((0.5, 4.0), heights))
    with pytest.raises(GeometryError, match="radius must stay"):
        cv.cone_patch(o, z, x, 1.0, half, (0.0, 1.0), (-10.0, 1.0))
    with pytest.raises(GeometryError, match="half_angle"):
        cv.cone_patch(o, z, x, 1.0, 2.0, (0.0, 1.0), (0.0, 1.0))


@pytest.mark.parametrize("lat", [(-np.pi / 2, np.pi / 2), (-0.3, 1.1), (0.2, np.pi / 2)])
def test_sphere_patch(lat):
    x, y, z = tilted_frame()
    c, r, lon = np.array([-3.0, 4.0, 1.0]), 8.0, (1.0, 1.0 + 2 * np.pi)
    surf = cv.sphere_patch(c, r, z, x, lon, lat)

    def point(a, b):
        return c + r * (np.cos(b) * np.cos(a))[:, None] * x + r * (np.cos(b) * np.sin(a))[:, None] * y \
            + r * np.sin(b)[:, None] * z

    pts = check_patch(surf, point, lambda p: cv.sphere_parameters(p, c, z, x, angle_start=1.0), (lon, lat), (lon, lat))
    assert np.abs(np.linalg.norm(pts - c, axis=1) - r).max() < TOL * r
    u, v = uv_samples(surf, 50)
    v = np.clip(v, lat[0] + 1e-3, lat[1] - 1e-3)  # away from the poles
    assert np.all(outward(surf, u, v, lambda p: c) > 0)
    with pytest.raises(GeometryError, match="latitudes"):
        cv.sphere_patch(c, r, z, x, lon, (-2.0, 0.0))


def test_torus_patch():
    x, y, z = tilted_frame()
    c, big, small = np.array([1.0, 1.0, 1.0]), 10.0, 3.0
    major, minor = (0.0, 2 * np.pi), (-1.0, 3.5)
    surf = cv.torus_patch(c, z, x, big, small, major, minor)

    def point(a, b):
        rad = big + small * np.cos(b)
        return c + rad[:, None] * (np.cos(a)[:, None] * x + np.sin(a)[:, None] * y) + small * np.sin(b)[:, None] * z

    pts = check_patch(surf, point, lambda p: cv.torus_parameters(p, c, z, x, big, minor_angle_start=start_for(minor)),
                      (major, minor), (major, minor))
    rel = pts - c
    h = rel @ z
    rho = np.linalg.norm(rel - np.outer(h, z), axis=1)
    assert np.abs(np.hypot(rho - big, h) - small).max() < TOL * big


def test_revolution_surface_of_a_cubic_and_of_an_arc():
    rng = np.random.default_rng(5)
    x, y, z = tilted_frame()
    a = np.array([2.0, 0.0, -1.0])
    # a non-planar cubic generatrix
    gen = NurbsCurve(3, [0, 0, 0, 0, 0.5, 1, 1, 1, 1], a + rng.normal(scale=5.0, size=(5, 3)) + 8 * x, np.ones(5))
    surf = cv.revolution_surface(gen, a, z, 0.5, 3.0)
    assert surf.domain[:2] == gen.domain and surf.domain[2:] == pytest.approx((0.5, 3.0))
    u, v = uv_samples(surf)
    pts = surface_points(surf, u, v)
    angle = cv.nurbs_parameter_to_angle(v, 0.5, 3.0)
    expected = cv.rotate_about_axis(gd_curve_points(gen, u), a, z, angle)
    assert np.abs(pts - expected).max() < TOL * 10
    # turning back by the angle lands on the generatrix
    np.testing.assert_allclose(cv.rotate_about_axis(pts, a, z, -angle), curve_points(gen, u), atol=1e-9)
    # a rational generatrix: an arc in a meridian half-plane gives a torus piece
    arc = cv.circular_arc(a + 6 * x, x, z, 2.0, -1.0, 2.0)
    torus = cv.revolution_surface(arc, a, z, 0.0, 2 * np.pi)
    pts = surface_points(torus, *uv_samples(torus))
    params = cv.revolution_parameters(pts, a, z, x)
    assert np.abs(np.hypot(params[:, 2] - 6.0, params[:, 1]) - 2.0).max() < TOL
    # Rodrigues rotation agrees with an explicit frame rotation
    p = np.array([[3.0, 4.0, 5.0]])
    rel = p[0] - a
    q = cv.rotate_about_axis(p, a, z, 0.7)[0] - a
    assert q @ z == pytest.approx(rel @ z)
    assert np.arctan2(q @ y, q @ x) - np.arctan2(rel @ y, rel @ x) == pytest.approx(0.7)


def test_extrusion_surface():
    arc = cv.circular_arc([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 5.0, 0.0, 4.0)
    d = np.array([1.0, 2.0, 7.0])
    surf = cv.extrusion_surface(arc, d, (-1.0, 2.0))
    u, v = uv_samples(surf)
    expected = gd_curve_points(arc, u) + v[:, None] * d
    assert np.abs(surface_points(surf, u, v) - expected).max() < TOL
    with pytest.raises(GeometryError, match="3-D"):
        cv.extrusion_surface(cv.line_segment([0, 0], [1, 1]), d)


def test_ruled_surface_between_curves_of_different_degree_and_knots():
    a = cv.circular_arc([0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], 5.0, 0.0, 1.2)  # one segment
    b = cv.circular_arc([0.0, 0.0, 10.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], 3.0, -1.0, 3.5)  # three segments
    rng = np.random.default_rng(3)
    c = NurbsCurve(3, [2, 2, 2, 2, 2.4, 2.9, 3, 3, 3, 3], rng.normal(size=(6, 3)) + [0, 0, -4], np.ones(6))
    line = cv.line_segment([10.0, 0.0, 0.0], [10.0, 5.0, 3.0])
    for first, second in ((a, b), (a, c), (c, line), (line, cv.line_segment([0, 0, 0], [1, 1, 1]))):
        surf = cv.ruled_surface(first, second)
        assert surf.domain == (0.0, 1.0, 0.0, 1.0) and surf.degree_v == 1
        u, v = uv_samples(surf, 120)
        pa = gd_curve_points(first, first.domain[0] + u * (first.domain[1] - first.domain[0]))
        pb = gd_curve_points(second, second.domain[0] + u * (second.domain[1] - second.domain[0]))
        expected = (1 - v)[:, None] * pa + v[:, None] * pb
        assert np.abs(surface_points(surf, u, v) - expected).max() < TOL * 10
    # two polynomial curves stay at their common degree
    assert cv.ruled_surface(c, line).degree_u == 3


def test_inverse_parametrizations_wrap_angles():
    x, y, z = np.eye(3)
    pts = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 2.0], [-1.0, 0.0, -1.0]])
    out = cv.cylinder_parameters(pts, np.zeros(3), z, x, angle_start=-np.pi / 2)
    np.testing.assert_allclose(out, [[-np.pi / 2, 0.0], [0.0, 2.0], [np.pi, -1.0]], atol=1e-15)
    out = cv.cylinder_parameters(pts, np.zeros(3), z, x, angle_start=0.0)
    np.testing.assert_allclose(out[:, 0], [1.5 * np.pi, 0.0, np.pi], atol=1e-15)
    lat = cv.sphere_parameters(np.array([[0.0, 0.0, 3.0], [1.0, 0.0, -1.0]]), np.zeros(3), z, x)[:, 1]
    np.testing.assert_allclose(lat, [np.pi / 2, -np.pi / 4], atol=1e-15)
    with pytest.raises(GeometryError, match="parallel"):
        cv.cylinder_parameters(pts, np.zeros(3), z, 3 * z)
    with pytest.raises(GeometryError, match=r"\(m, 3\)"):
        cv.sphere_parameters(np.zeros((4, 2)), np.zeros(3), z, x)


def test_circle_of_arc_and_closest_arc_parameters_against_newton():
    """circle_of_arc recovers the frame of any circular_arc (2-D and 3-D, after a rigid motion),
    refuses an ellipse and a reweighted arc, and circular_arc_parameters gives the closest
    points that the Newton search finds, ends included."""
    rng = np.random.default_rng(3)
    for dim in (2, 3, 3, 3):
        center = rng.normal(size=dim) * 50.0
        x_axis, y_axis = rng.normal(size=dim), rng.normal(size=dim)
        a0 = rng.uniform(-4.0, 4.0)
        a1 = a0 + rng.uniform(0.2, 2.0 * np.pi)
        arc = cv.circular_arc(center, x_axis, y_axis, rng.uniform(1.0, 100.0), a0, a1)
        circle = cv.circle_of_arc(arc)
        assert circle is not None
        pts = curve_points(arc, rng.uniform(a0 - 1.0, a1 + 1.0, 300)) + rng.normal(size=(300, dim))
        t = cv.circular_arc_parameters(pts, circle, a0, a1)
        t_newton, _, d_newton = closest_point_on_curve(arc, pts)
        d = np.linalg.norm(curve_points(arc, t) - pts, axis=1)
        assert np.all(d <= d_newton + 1e-9)
        np.testing.assert_allclose(t, t_newton, atol=1e-8)
    ellipse = cv.ellipse_arc(np.zeros(3), [1.0, 0, 0], [0, 1.0, 0], 2.0, 1.0, 0.0, 2.0)
    assert cv.circle_of_arc(ellipse) is None
    bent = NurbsCurve(arc.degree, arc.knots, arc.control_points, arc.weights * np.linspace(1.0, 1.1, arc.weights.size))
    assert cv.circle_of_arc(bent) is None
