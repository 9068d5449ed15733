"""Exact refinement of NURBS curves and surfaces: the geometry must not move.

Reference geometry comes from geomdl (an independent NURBS implementation),
evaluated on the untouched input; the refined objects are evaluated with geomdl
too, and with scanplan's own evaluator in the property tests.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsCurve, NurbsSurface, curve_derivatives, curve_points
from scanplan.geometry.refine import (
    curve_from_polyline,
    elevate_degree,
    elevate_degree_surface,
    extract_curve,
    extract_surface,
    insert_knot,
    insert_knot_surface,
    make_compatible,
    refine_knots,
    refine_knots_surface,
    refinement_matrix,
    remove_knots,
    reparametrize,
    reparametrize_surface,
    reverse_curve,
    reverse_surface,
    split_curve,
    swap_uv,
)

from geomdl_reference import gd_curve_points, gd_surface_points

def random_curve(rng: np.random.Generator, degree: int, interior: list[float], dim: int = 3,
                 rational: bool = True) -> NurbsCurve:
    knots = np.concatenate([[0.0] * (degree + 1), interior, [1.0] * (degree + 1)])
    n = knots.size - degree - 1
    weights = rng.uniform(0.4, 2.5, n) if rational else np.ones(n)
    return NurbsCurve(degree, knots, rng.normal(scale=20.0, size=(n, dim)), weights)


def random_surface(rng: np.random.Generator) -> NurbsSurface:
    ku = np.array([0, 0, 0, 0.3, 0.3, 0.7, 1, 1, 1.0])
    kv = np.array([-1, -1, -1, -1, 0.5, 2, 2, 2, 2.0])
    n_u, n_v = ku.size - 3, kv.size - 4
    return NurbsSurface(2, 3, ku, kv, rng.normal(scale=10.0, size=(n_u, n_v, 3)),
                        rng.uniform(0.5, 2.0, (n_u, n_v)))


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


CURVE_CASES = [
    (1, [0.25, 0.5], 2),
    (2, [0.2, 0.2, 0.6], 3),
    (3, [0.1, 0.4, 0.4, 0.75], 3),
    (4, [0.5], 2),
]

T = np.linspace(0.0, 1.0, 61)


# ---------------------------------------------------------------------------
# Curves
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("degree, interior, dim", CURVE_CASES)
def test_insert_knot_keeps_geometry(rng, degree, interior, dim):
    curve = random_curve(rng, degree, interior, dim)
    ref = gd_curve_points(curve, T)
    for t, times in ((0.33, 1), (0.33, degree), (interior[0], 1)):
        s = int(np.count_nonzero(curve.knots == t))
        if s + times > degree:
            continue
        new = insert_knot(curve, t, times)
        assert new.control_points.shape[0] == curve.control_points.shape[0] + times
        assert np.count_nonzero(new.knots == t) == s + times
        assert np.abs(gd_curve_points(new, T) - ref).max() < 1e-10


def test_insert_knot_matches_boehm_on_a_bezier_segment():
    # Boehm / de Casteljau: inserting 1/2 into a quadratic Bezier gives the midpoints
    p = np.array([[0.0, 0.0], [2.0, 4.0], [4.0, 0.0]])
    curve = NurbsCurve(2, [0, 0, 0, 1, 1, 1], p, np.ones(3))
    new = insert_knot(curve, 0.5, 1)
    expected = np.array([p[0], 0.5 * (p[0] + p[1]), 0.5 * (p[1] + p[2]), p[2]])
    np.testing.assert_allclose(new.control_points, expected, atol=1e-14)


def test_insert_knot_refuses_multiplicity_above_degree(rng):
    curve = random_curve(rng, 2, [0.2, 0.2, 0.6])
    with pytest.raises(GeometryError, match="exceed"):
        insert_knot(curve, 0.2, 1)
    with pytest.raises(GeometryError, match="outside the domain"):
        insert_knot(curve, 1.5)
    with pytest.raises(GeometryError, match="NurbsCurve"):
        insert_knot("not a curve", 0.5)


@pytest.mark.parametrize("degree, interior, dim", CURVE_CASES)
def test_refine_knots_keeps_geometry_and_matches_successive_insertion(rng, degree, interior, dim):
    curve = random_curve(rng, degree, interior, dim)
    new_knots = [0.05] * min(2, degree) + [0.62, 0.9]
    refined = refine_knots(curve, new_knots)
    assert refined.knots.size == curve.knots.size + len(new_knots)
    np.testing.assert_array_equal(refined.knots, np.sort(np.concatenate([curve.knots, new_knots])))
    assert np.abs(gd_curve_points(refined, T) - gd_curve_points(curve, T)).max() < 1e-10
    one_by_one = curve
    for t in new_knots:
        one_by_one = insert_knot(one_by_one, t)
    np.testing.assert_allclose(refined.control_points, one_by_one.control_points, atol=1e-11)


def test_refinement_matrix_maps_homogeneous_points(rng):
    curve = random_curve(rng, 3, [0.3, 0.6])
    tmat = refinement_matrix(3, curve.knots, [0.1, 0.45, 0.45])
    np.testing.assert_allclose(tmat.sum(axis=1), 1.0, atol=1e-14)
    assert np.all(tmat >= -1e-15)
    refined = refine_knots(curve, [0.1, 0.45, 0.45])
    pw = np.column_stack([curve.control_points * curve.weights[:, None], curve.weights])
    qw = tmat @ pw
    np.testing.assert_allclose(qw[:, 3], refined.weights, rtol=1e-12)
    np.testing.assert_allclose(qw[:, :3] / qw[:, 3:], refined.control_points, atol=1e-10)


def test_remove_knots_undoes_refinement_and_refuses_a_needed_knot(rng):
    curve = random_curve(rng, 3, [0.3, 0.6, 0.6])
    refined = refine_knots(curve, [0.1, 0.3, 0.45, 0.45, 0.8])
    back = remove_knots(refined, curve.knots)
    np.testing.assert_allclose(back.control_points, curve.control_points, atol=1e-9)
    np.testing.assert_allclose(back.weights, curve.weights, rtol=1e-10)
    with pytest.raises(GeometryError, match="does not lie"):
        remove_knots(curve, np.delete(curve.knots, 5))  # drops one of the double knots at 0.6
    with pytest.raises(GeometryError, match="not contained"):
        remove_knots(curve, np.sort(np.append(np.delete(curve.knots, [4, 5]), 0.5)))


@pytest.mark.parametrize("degree, interior, dim", CURVE_CASES)
@pytest.mark.parametrize("times", [1, 2])
def test_elevate_degree_keeps_geometry_and_continuity(rng, degree, interior, dim, times):
    curve = random_curve(rng, degree, interior, dim)
    up = elevate_degree(curve, times)
    assert up.degree == degree + times
    assert up.domain == curve.domain
    values, counts = np.unique(curve.knots[degree + 1 : -degree - 1], return_counts=True)
    up_values, up_counts = np.unique(up.knots[up.degree + 1 : -up.degree - 1], return_counts=True)
    np.testing.assert_array_equal(up_values, values)
    np.testing.assert_array_equal(up_counts, counts + times)  # continuity C^(p - m) kept
    assert np.abs(gd_curve_points(up, T) - gd_curve_points(curve, T)).max() < 1e-9


def test_elevate_degree_of_a_line_is_the_classic_formula():
    # degree 1 -> 2 on a single segment: middle control point at the midpoint
    curve = NurbsCurve(1, [0, 0, 1, 1], [[0.0, 0.0, 0.0], [3.0, 6.0, 9.0]], np.ones(2))
    up = elevate_degree(curve, 1)
    np.testing.assert_allclose(up.control_points, [[0, 0, 0], [1.5, 3, 4.5], [3, 6, 9]], atol=1e-14)


def test_elevate_degree_of_an_unclamped_curve(rng):
    for degree, knots in ((2, np.arange(8.0)), (3, np.array([0, 0.5, 1, 2, 3, 3.5, 4, 6, 7, 8.0]))):
        n = knots.size - degree - 1
        curve = NurbsCurve(degree, knots, rng.normal(size=(n, 2)), rng.uniform(0.5, 2, n))
        up = elevate_degree(curve, 2)
        assert up.domain == curve.domain
        t = np.linspace(*curve.domain, 41)
        assert np.abs(gd_curve_points(up, t) - gd_curve_points(curve, t)).max() < 1e-10
        piece = extract_curve(curve, *curve.domain)
        assert np.abs(gd_curve_points(piece, t) - gd_curve_points(curve, t)).max() < 1e-10


@pytest.mark.parametrize("degree, interior, dim", CURVE_CASES)
def test_extract_curve_is_the_exact_piece(rng, degree, interior, dim):
    curve = random_curve(rng, degree, interior, dim)
    for t0, t1 in ((0.13, 0.87), (0.0, interior[0]), (interior[-1], 1.0), (0.4, 0.41)):
        piece = extract_curve(curve, t0, t1)
        assert piece.domain == (t0, t1)
        p = piece.degree
        assert np.all(piece.knots[: p + 1] == t0) and np.all(piece.knots[-p - 1 :] == t1)
        t = np.linspace(t0, t1, 31)
        assert np.abs(gd_curve_points(piece, t) - gd_curve_points(curve, t)).max() < 1e-10
        # clamped ends interpolate the end control points
        np.testing.assert_allclose(piece.control_points[[0, -1]], gd_curve_points(curve, [t0, t1]), atol=1e-10)


def test_split_curve_gives_two_pieces_meeting_at_the_split(rng):
    curve = random_curve(rng, 3, [0.3, 0.6])
    left, right = split_curve(curve, 0.45)
    assert left.domain == (0.0, 0.45) and right.domain == (0.45, 1.0)
    np.testing.assert_allclose(left.control_points[-1], right.control_points[0], atol=1e-12)
    tl, tr = np.linspace(0, 0.45, 20), np.linspace(0.45, 1, 20)
    assert np.abs(gd_curve_points(left, tl) - gd_curve_points(curve, tl)).max() < 1e-10
    assert np.abs(gd_curve_points(right, tr) - gd_curve_points(curve, tr)).max() < 1e-10
    with pytest.raises(GeometryError, match="strictly inside"):
        split_curve(curve, 1.0)


def test_reparametrize_and_reverse(rng):
    curve = random_curve(rng, 3, [0.3, 0.3, 0.6])
    moved = reparametrize(curve, -5.0, 15.0)
    assert moved.domain == (-5.0, 15.0)
    assert np.abs(gd_curve_points(moved, -5.0 + 20.0 * T) - gd_curve_points(curve, T)).max() < 1e-10
    back = reverse_curve(curve)
    assert back.domain == curve.domain
    assert np.abs(gd_curve_points(back, 1.0 - T) - gd_curve_points(curve, T)).max() < 1e-10
    # derivative flips sign under reversal
    d0 = curve_derivatives(curve, np.array([0.2]), 1)[0, 1]
    d1 = curve_derivatives(back, np.array([0.8]), 1)[0, 1]
    np.testing.assert_allclose(d1, -d0, rtol=1e-10)
    with pytest.raises(GeometryError, match="increasing"):
        reparametrize(curve, 1.0, 1.0)


def test_make_compatible_gives_one_degree_and_one_knot_vector(rng):
    a = random_curve(rng, 2, [0.5, 0.5])  # rational quadratic with a double knot
    b = NurbsCurve(3, [2, 2, 2, 2, 2.7, 3.1, 5, 5, 5, 5], rng.normal(size=(6, 3)), np.ones(6))
    c = random_curve(rng, 1, [0.25, 0.5], rational=False)
    out = make_compatible([a, b, c])
    assert {x.degree for x in out} == {3}
    for x in out[1:]:
        np.testing.assert_array_equal(x.knots, out[0].knots)
    assert all(x.domain == (0.0, 1.0) for x in out)
    # geometry unchanged, parameter mapped affinely onto [0, 1]
    assert np.abs(gd_curve_points(out[0], T) - gd_curve_points(a, T)).max() < 1e-9
    assert np.abs(gd_curve_points(out[1], T) - gd_curve_points(b, 2 + 3 * T)).max() < 1e-9
    assert np.abs(gd_curve_points(out[2], T) - gd_curve_points(c, T)).max() < 1e-9
    with pytest.raises(GeometryError, match="one dimension"):
        make_compatible([a, random_curve(rng, 2, [], dim=2)])


def test_curve_from_polyline():
    pts = np.array([[0.0, 0.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 0.0], [3.0, 4.0, 12.0]])
    curve = curve_from_polyline(pts)
    assert curve.degree == 1 and curve.domain == (0.0, 17.0)  # chord lengths 5 and 12
    np.testing.assert_allclose(gd_curve_points(curve, [0.0, 5.0, 17.0, 2.5]),
                               [[0, 0, 0], [3, 4, 0], [3, 4, 12], [1.5, 2, 0]], atol=1e-12)
    explicit = curve_from_polyline(pts[[0, 1, 3]], parameters=[0.0, 1.0, 2.0])
    np.testing.assert_allclose(gd_curve_points(explicit, [1.5]), [[3, 4, 6]], atol=1e-12)
    with pytest.raises(GeometryError, match="strictly increasing"):
        curve_from_polyline(pts[[0, 1, 3]], parameters=[0.0, 1.0, 1.0])


@settings(max_examples=40, deadline=None)
@given(
    values=st.lists(st.floats(1e-3, 1.0 - 1e-3), min_size=1, max_size=3),
    seed=st.integers(0, 2**31 - 1),
)
def test_refinement_property(values, seed):
    rng = np.random.default_rng(seed)
    curve = random_curve(rng, 3, [0.3, 0.7])
    t = np.linspace(0, 1, 101)
    ref = curve_points(curve, t)
    refined = refine_knots(curve, np.unique(values))
    assert np.abs(curve_points(refined, t) - ref).max() < 1e-9
    lo, hi = sorted([values[0], values[-1]])
    if hi - lo > 1e-6:
        piece = extract_curve(curve, lo, hi)
        tt = np.linspace(lo, hi, 50)
        assert np.abs(curve_points(piece, tt) - curve_points(curve, tt)).max() < 1e-9


# ---------------------------------------------------------------------------
# Surfaces
# ---------------------------------------------------------------------------


def _grid(surface: NurbsSurface, n: int = 9) -> tuple[np.ndarray, np.ndarray]:
    u0, u1, v0, v1 = surface.domain
    u, v = np.meshgrid(np.linspace(u0, u1, n), np.linspace(v0, v1, n), indexing="ij")
    return u.ravel(), v.ravel()


def test_surface_knot_insertion_and_refinement(rng):
    surface = random_surface(rng)
    u, v = _grid(surface)
    ref = gd_surface_points(surface, u, v)
    for new in (
        insert_knot_surface(surface, 0.5, 2, "u"),
        insert_knot_surface(surface, 0.5, 1, "v"),
        refine_knots_surface(surface, [0.1, 0.1, 0.8], "u"),
        refine_knots_surface(surface, [-0.5, 1.0, 1.0, 1.0], "v"),
    ):
        assert np.abs(gd_surface_points(new, u, v) - ref).max() < 1e-10
    assert insert_knot_surface(surface, 0.5, 2, "u").control_points.shape[:2] == (8, 5)
    with pytest.raises(GeometryError, match="direction"):
        insert_knot_surface(surface, 0.5, 1, "w")
    with pytest.raises(GeometryError, match="exceed"):
        insert_knot_surface(surface, 0.3, 1, "u")


def test_surface_degree_elevation(rng):
    surface = random_surface(rng)
    u, v = _grid(surface)
    ref = gd_surface_points(surface, u, v)
    up_u = elevate_degree_surface(surface, 1, "u")
    up_v = elevate_degree_surface(surface, 2, "v")
    assert (up_u.degree_u, up_u.degree_v, up_v.degree_u, up_v.degree_v) == (3, 3, 2, 5)
    assert np.abs(gd_surface_points(up_u, u, v) - ref).max() < 1e-9
    assert np.abs(gd_surface_points(up_v, u, v) - ref).max() < 1e-9


def test_extract_surface_is_the_exact_subpatch(rng):
    surface = random_surface(rng)
    patch = extract_surface(surface, 0.2, 0.65, -0.4, 1.5)
    assert patch.domain == (0.2, 0.65, -0.4, 1.5)
    u, v = _grid(patch)
    assert np.abs(gd_surface_points(patch, u, v) - gd_surface_points(surface, u, v)).max() < 1e-10
    with pytest.raises(GeometryError, match="outside"):
        extract_surface(surface, 0.2, 1.2, -0.4, 1.5)


def test_surface_reparametrize_reverse_swap(rng):
    surface = random_surface(rng)
    u, v = _grid(surface)
    ref = gd_surface_points(surface, u, v)
    moved = reparametrize_surface(surface, (10.0, 12.0), None)
    assert moved.domain == (10.0, 12.0, -1.0, 2.0)
    assert np.abs(gd_surface_points(moved, 10.0 + 2.0 * u, v) - ref).max() < 1e-10
    flipped = reverse_surface(surface, "v")
    assert np.abs(gd_surface_points(flipped, u, 1.0 - v) - ref).max() < 1e-10
    flipped_u = reverse_surface(surface, "u")
    assert np.abs(gd_surface_points(flipped_u, 1.0 - u, v) - ref).max() < 1e-10
    swapped = swap_uv(surface)
    assert np.abs(gd_surface_points(swapped, v, u) - ref).max() < 1e-10
