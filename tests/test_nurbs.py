"""Tests of the vectorized NURBS evaluator against geomdl, finite differences and
closed-form geometry (spheres, cones, circles)."""

from __future__ import annotations

import time

import numpy as np
import pytest
from geomdl import NURBS, helpers
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial import cKDTree

from scanplan.errors import GeometryError
from scanplan.geometry.curve_sets import curve_points_many
from scanplan.geometry.nurbs import (
    NurbsCurve,
    NurbsSurface,
    basis_function_derivatives,
    curve_derivatives,
    curve_points,
    find_span,
    surface_derivatives,
    surface_grid_derivatives,
    surface_normals,
    surface_points,
)
from scanplan.geometry.projection import closest_point_on_curve, closest_point_on_surface
from scanplan.geometry.tangents import normals_from_tangents, surface_tangents

S2 = np.sqrt(0.5)


# ---------------------------------------------------------------------------
# builders
# ---------------------------------------------------------------------------


def random_knots(rng: np.random.Generator, degree: int, lo: float = 0.0, hi: float = 1.0) -> np.ndarray:
    """Clamped knot vector with 0-4 distinct interior knots of multiplicity 1..degree."""
    distinct = np.sort(rng.uniform(lo, hi, rng.integers(0, 5)))
    distinct = distinct[np.diff(np.r_[lo, distinct]) > 1e-3 * (hi - lo)]
    distinct = distinct[hi - distinct > 1e-3 * (hi - lo)]
    inner = np.repeat(distinct, rng.integers(1, degree + 1, distinct.size))
    return np.r_[np.full(degree + 1, lo), inner, np.full(degree + 1, hi)]


def random_surface(rng: np.random.Generator, max_degree: int = 5) -> NurbsSurface:
    p, q = rng.integers(1, max_degree + 1, 2)
    ku, kv = random_knots(rng, p), random_knots(rng, q)
    n_u, n_v = ku.size - p - 1, kv.size - q - 1
    ctrl = rng.normal(size=(n_u, n_v, 3))
    return NurbsSurface(p, q, ku, kv, ctrl, rng.uniform(0.3, 3.0, (n_u, n_v)))


def random_curve(rng: np.random.Generator, dim: int, max_degree: int = 5) -> NurbsCurve:
    p = int(rng.integers(1, max_degree + 1))
    knots = random_knots(rng, p)
    n = knots.size - p - 1
    return NurbsCurve(p, knots, rng.normal(size=(n, dim)), rng.uniform(0.3, 3.0, n))


def gentle_surface(rng: np.random.Generator) -> NurbsSurface:
    """A bumpy but fold-free cubic patch over [0, 100] x [0, 80] mm."""
    n_u, n_v = 7, 6
    gx, gy = np.meshgrid(np.linspace(0, 100, n_u), np.linspace(0, 80, n_v), indexing="ij")
    ctrl = np.stack([gx, gy, rng.normal(scale=12.0, size=gx.shape)], axis=-1)
    ctrl[..., :2] += rng.normal(scale=3.0, size=(n_u, n_v, 2))
    ku = np.r_[0, 0, 0, 0, 0.3, 0.6, 0.6, 1, 1, 1, 1]
    kv = np.r_[0, 0, 0, 0, 0.5, 0.5, 1, 1, 1, 1]
    return NurbsSurface(3, 3, ku, kv, ctrl, rng.uniform(0.6, 1.6, (n_u, n_v)))


def circle_u():
    """Rational quadratic full unit circle: (9, 2) points, weights, knots."""
    pts = np.array([[1, 0], [1, 1], [0, 1], [-1, 1], [-1, 0], [-1, -1], [0, -1], [1, -1], [1, 0]], float)
    w = np.array([1, S2, 1, S2, 1, S2, 1, S2, 1])
    knots = np.r_[0, 0, 0, 0.25, 0.25, 0.5, 0.5, 0.75, 0.75, 1, 1, 1]
    return pts, w, knots


def revolve(profile_rz: np.ndarray, profile_w: np.ndarray, knots_v: np.ndarray, degree_v: int, centre):
    """Surface of revolution about the z axis through ``centre``: u around, v along the profile."""
    pts, w, ku = circle_u()
    ctrl = np.empty((9, len(profile_rz), 3))
    ctrl[..., 0] = pts[:, None, 0] * profile_rz[None, :, 0]
    ctrl[..., 1] = pts[:, None, 1] * profile_rz[None, :, 0]
    ctrl[..., 2] = profile_rz[None, :, 1]
    return NurbsSurface(2, degree_v, ku, knots_v, ctrl + np.asarray(centre), w[:, None] * profile_w[None, :])


def sphere(radius: float, centre=(0.0, 0.0, 0.0)) -> NurbsSurface:
    r = radius
    profile = np.array([[0, -r], [r, -r], [r, 0], [r, r], [0, r]], float)
    return revolve(profile, np.array([1, S2, 1, S2, 1]), np.r_[0, 0, 0, 0.5, 0.5, 1, 1, 1], 2, centre)


def cone(radius: float, height: float) -> NurbsSurface:
    """Apex at (0, 0, height) for v = 0, base circle of ``radius`` at z = 0 for v = 1."""
    profile = np.array([[0.0, height], [radius, 0.0]])
    return revolve(profile, np.ones(2), np.r_[0, 0, 1, 1], 1, (0.0, 0.0, 0.0))


def to_geomdl_surface(s: NurbsSurface) -> NURBS.Surface:
    g = NURBS.Surface()
    g.degree_u, g.degree_v = s.degree_u, s.degree_v
    n_u, n_v = s.weights.shape
    # geomdl takes weighted points (xw, yw, zw, w), v running fastest, u the slow index
    g.set_ctrlpts(s.homogeneous.reshape(-1, 4).tolist(), n_u, n_v)
    g.knotvector_u, g.knotvector_v = s.knots_u.tolist(), s.knots_v.tolist()
    return g


def to_geomdl_curve(c: NurbsCurve) -> NURBS.Curve:
    g = NURBS.Curve()
    g.degree = c.degree
    g.ctrlptsw = c.homogeneous.tolist()
    g.knotvector = c.knots.tolist()
    return g


def sample_params(rng: np.random.Generator, knots: np.ndarray, degree: int, m: int) -> np.ndarray:
    """Random parameters plus every distinct knot (domain ends included)."""
    lo, hi = knots[degree], knots[-degree - 1]
    return np.r_[rng.uniform(lo, hi, m), np.unique(knots[degree : knots.size - degree])]


def span_interiors(knots: np.ndarray, degree: int, per_span: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Parameters strictly inside non-empty spans and the width of their span."""
    edges = np.unique(knots[degree : knots.size - degree])
    frac = np.linspace(0.2, 0.8, per_span)
    t = (edges[:-1, None] + frac[None] * np.diff(edges)[:, None]).ravel()
    return t, np.repeat(np.diff(edges), per_span)


def rel_err(got: np.ndarray, ref: np.ndarray) -> float:
    return float(np.max(np.abs(got - ref)) / max(1.0, np.max(np.abs(ref))))


# ---------------------------------------------------------------------------
# spans and basis functions
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(8))
def test_find_span_and_basis_match_geomdl(seed):
    rng = np.random.default_rng(seed)
    p = int(rng.integers(1, 7))
    knots = random_knots(rng, p)
    n = knots.size - p - 1
    t = sample_params(rng, knots, p, 40)
    span = find_span(knots, p, t)
    ref_span = [helpers.find_span_linear(p, knots.tolist(), n, float(x)) for x in t]
    np.testing.assert_array_equal(span, ref_span)
    assert np.all((knots[span] <= t) & (knots[span] < knots[span + 1]))
    ders = basis_function_derivatives(knots, p, span, t, p + 1)
    assert ders.shape == (t.size, p + 2, p + 1)
    for i in range(t.size):
        ref = np.array(helpers.basis_function_ders(p, knots.tolist(), int(span[i]), float(t[i]), p))
        np.testing.assert_allclose(ders[i, : p + 1], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())
    np.testing.assert_allclose(ders[:, 0].sum(axis=1), 1.0, atol=1e-13)  # partition of unity
    np.testing.assert_allclose(ders[:, 1:].sum(axis=2), 0.0, atol=1e-9 * np.abs(ders).max())
    np.testing.assert_array_equal(ders[:, p + 1], 0.0)  # above the degree


@pytest.mark.parametrize("seed", range(8))
def test_first_derivatives_alone_match_geomdl_and_the_full_recursion(seed):
    """Order 1 takes its own shorter path: against geomdl, and bit for bit the first two rows of order 2."""
    rng = np.random.default_rng(100 + seed)
    p = int(rng.integers(1, 7))
    knots = random_knots(rng, p)
    t = sample_params(rng, knots, p, 60)
    span = find_span(knots, p, t)
    first = basis_function_derivatives(knots, p, span, t, 1)
    np.testing.assert_array_equal(first, basis_function_derivatives(knots, p, span, t, 2)[:, :2])
    for i in range(t.size):
        ref = np.array(helpers.basis_function_ders(p, knots.tolist(), int(span[i]), float(t[i]), 1))
        np.testing.assert_allclose(first[i], ref, rtol=1e-9, atol=1e-9 * np.abs(ref).max())


def test_find_span_ends_clamping_and_repeated_knots():
    knots = np.array([0, 0, 0, 1, 2, 2, 3, 4, 4, 4], float)  # p = 2, n = 7, double knot at 2
    span = find_span(knots, 2, [-5.0, 0.0, 0.5, 2.0, 3.999, 4.0, 9.0])
    np.testing.assert_array_equal(span, [2, 2, 2, 5, 6, 6, 6])
    # unclamped end where the knot before U[n] repeats U[n]: last non-empty span is 3
    odd = np.array([0, 0, 0, 1, 2, 2, 3, 3], float)  # p = 2, n = 5, domain [0, 2]
    np.testing.assert_array_equal(find_span(odd, 2, [2.0, 1.5, 7.0]), [3, 3, 3])


# ---------------------------------------------------------------------------
# evaluation against geomdl
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(12))
def test_surface_derivatives_match_geomdl(seed):
    rng = np.random.default_rng(100 + seed)
    s = random_surface(rng)
    g = to_geomdl_surface(s)
    u = sample_params(rng, s.knots_u, s.degree_u, 25)
    v = sample_params(rng, s.knots_v, s.degree_v, 25)
    m = min(u.size, v.size)
    u, v = rng.permutation(u)[:m], rng.permutation(v)[:m]
    ours = surface_derivatives(s, u, v, 2)
    assert ours.shape == (m, 3, 3, 3)
    ref = np.array([g.derivatives(float(a), float(b), order=2) for a, b in zip(u, v)])
    for k in range(3):
        for l in range(3 - k):
            assert rel_err(ours[:, k, l], ref[:, k, l]) < 1e-9, (k, l)
    scale = np.abs(ref[:, 0, 0]).max()
    np.testing.assert_allclose(surface_points(s, u, v), ref[:, 0, 0], rtol=0, atol=1e-9 * scale)
    np.testing.assert_array_equal(s.points(u, v), surface_points(s, u, v))
    np.testing.assert_array_equal(s.derivatives(u, v, 2), ours)


@pytest.mark.parametrize("dim", [2, 3])
@pytest.mark.parametrize("seed", range(8))
def test_curve_derivatives_match_geomdl(seed, dim):
    rng = np.random.default_rng(200 + seed)
    c = random_curve(rng, dim)
    g = to_geomdl_curve(c)
    t = sample_params(rng, c.knots, c.degree, 30)
    order = c.degree + 1  # rational derivatives above the degree do not vanish
    ours = curve_derivatives(c, t, order)
    assert ours.shape == (t.size, order + 1, dim)
    ref = np.array([g.derivatives(float(x), order=order) for x in t])
    for k in range(order + 1):
        assert rel_err(ours[:, k], ref[:, k]) < 1e-9, k
    np.testing.assert_array_equal(curve_points(c, t), ours[:, 0])
    np.testing.assert_array_equal(c.points(t), ours[:, 0])
    np.testing.assert_array_equal(c.derivatives(t, order), ours)


def test_high_degree_curve_matches_geomdl():
    rng = np.random.default_rng(7)
    p = 9
    knots = np.r_[np.zeros(p + 1), 0.4, 0.4, 0.7, np.ones(p + 1)]
    n = knots.size - p - 1
    c = NurbsCurve(p, knots, rng.normal(size=(n, 3)), rng.uniform(0.5, 2.0, n))
    t = sample_params(rng, knots, p, 50)
    ref = np.array([to_geomdl_curve(c).derivatives(float(x), order=2) for x in t])
    ours = curve_derivatives(c, t, 2)
    for k in range(3):
        assert rel_err(ours[:, k], ref[:, k]) < 1e-9, k


def test_large_inputs_evaluated_in_blocks_match_small_calls():
    rng = np.random.default_rng(4)
    s, c = random_surface(rng, 3), random_curve(rng, 3, 3)
    u, v = rng.uniform(0, 1, 40_000), rng.uniform(0, 1, 40_000)
    big = surface_derivatives(s, u, v, 1)
    starts = range(0, u.size, 999)
    small = np.concatenate([surface_derivatives(s, u[i : i + 999], v[i : i + 999], 1) for i in starts])
    np.testing.assert_array_equal(big, small)
    small_c = np.concatenate([curve_derivatives(c, u[i : i + 999], 2) for i in range(0, u.size, 999)])
    np.testing.assert_array_equal(curve_derivatives(c, u, 2), small_c)


def test_parameters_outside_domain_are_clamped():
    rng = np.random.default_rng(3)
    s = random_surface(rng)
    outside = surface_points(s, [-1.0, 2.0], [5.0, -3.0])
    np.testing.assert_array_equal(outside, surface_points(s, [0.0, 1.0], [1.0, 0.0]))


# ---------------------------------------------------------------------------
# finite differences and analytic invariances
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(6))
def test_surface_derivatives_match_finite_differences(seed):
    rng = np.random.default_rng(300 + seed)
    s = random_surface(rng)
    tu, wu = span_interiors(s.knots_u, s.degree_u)
    tv, wv = span_interiors(s.knots_v, s.degree_v)
    iu, iv = rng.integers(0, tu.size, 40), rng.integers(0, tv.size, 40)
    u, v, hu, hv = tu[iu], tv[iv], 1e-5 * wu[iu], 1e-5 * wv[iv]
    d = surface_derivatives(s, u, v, 2)
    fd_u = (surface_derivatives(s, u + hu, v, 1) - surface_derivatives(s, u - hu, v, 1)) / (
        2 * hu[:, None, None, None]
    )
    fd_v = (surface_derivatives(s, u, v + hv, 1) - surface_derivatives(s, u, v - hv, 1)) / (
        2 * hv[:, None, None, None]
    )
    # d/du of (S, S_v, S_u) gives (S_u, S_uv, S_uu); d/dv of (S, S_u, S_v) gives (S_v, S_uv, S_vv)
    for got, ref in (
        (d[:, 1, 0], fd_u[:, 0, 0]),
        (d[:, 1, 1], fd_u[:, 0, 1]),
        (d[:, 2, 0], fd_u[:, 1, 0]),
        (d[:, 0, 1], fd_v[:, 0, 0]),
        (d[:, 1, 1], fd_v[:, 1, 0]),
        (d[:, 0, 2], fd_v[:, 0, 1]),
    ):
        assert rel_err(got, ref) < 1e-5


@pytest.mark.parametrize("seed", range(4))
def test_curve_derivatives_match_finite_differences(seed):
    rng = np.random.default_rng(400 + seed)
    c = random_curve(rng, 3)
    t, w = span_interiors(c.knots, c.degree)
    h = 1e-5 * w
    d = curve_derivatives(c, t, 2)
    fd = (curve_derivatives(c, t + h, 1) - curve_derivatives(c, t - h, 1)) / (2 * h)[:, None, None]
    assert rel_err(d[:, 1], fd[:, 0]) < 1e-5
    assert rel_err(d[:, 2], fd[:, 1]) < 1e-5


seeds = st.integers(min_value=0, max_value=2**32 - 1)


@settings(max_examples=25, deadline=None)
@given(seed=seeds, scale=st.floats(0.1, 50.0), shift=st.floats(-20.0, 20.0), w=st.floats(0.01, 100.0))
def test_reparametrization_and_weight_scaling(seed, scale, shift, w):
    """U -> a U + b scales the k-th derivatives by a^-k; scaling all weights changes nothing."""
    rng = np.random.default_rng(seed)
    s = random_surface(rng, 4)
    moved = NurbsSurface(
        s.degree_u, s.degree_v, scale * s.knots_u + shift, s.knots_v, s.control_points, w * s.weights
    )
    u, v = rng.uniform(0, 1, 20), rng.uniform(0, 1, 20)
    ref = surface_derivatives(s, u, v, 2)
    got = surface_derivatives(moved, scale * u + shift, v, 2)
    factor = scale ** -np.arange(3.0)
    expect = ref * factor[None, :, None, None]
    np.testing.assert_allclose(got, expect, rtol=1e-8, atol=1e-8 * np.abs(ref).max())


@settings(max_examples=25, deadline=None)
@given(seed=seeds)
def test_affine_transform_commutes_with_evaluation(seed):
    rng = np.random.default_rng(seed)
    s = random_surface(rng, 4)
    c = random_curve(rng, 2, 4)
    mat = np.eye(4)
    mat[:3, :3] = rng.normal(size=(3, 3))
    mat[:3, 3] = rng.normal(size=3) * 10
    u, v = rng.uniform(0, 1, 15), rng.uniform(0, 1, 15)
    expect = surface_derivatives(s, u, v, 1) @ mat[:3, :3].T
    expect[:, 0, 0] += mat[:3, 3]
    got = s.transformed(mat).derivatives(u, v, 1)
    np.testing.assert_allclose(got, expect, rtol=1e-9, atol=1e-9 * np.abs(expect).max())
    mat2 = np.eye(3)
    mat2[:2] = rng.normal(size=(2, 3))
    np.testing.assert_allclose(
        c.transformed(mat2).points(u), c.points(u) @ mat2[:2, :2].T + mat2[:2, 2], rtol=1e-9, atol=1e-9
    )
    np.testing.assert_array_equal(s.transformed(mat).weights, s.weights)


def test_curve_checks_name_the_bad_part():
    knots, ctrl, w = np.array([0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0]), np.zeros((4, 3)), np.ones(4)
    for bad_w in ([1.0, 0.0, 1.0, 1.0], [1.0, np.nan, 1.0, 1.0], [1.0, np.inf, 1.0, 1.0], [-1.0, 1.0, 1.0, 1.0]):
        with pytest.raises(GeometryError, match="finite and weights positive"):
            NurbsCurve(2, knots, ctrl, bad_w)
    for bad in (np.nan, np.inf, -np.inf):
        for at in (0, 3, 6):
            k = knots.copy()
            k[at] = bad
            with pytest.raises(GeometryError, match="finite and non-decreasing"):
                NurbsCurve(2, k, ctrl, w)
        c = ctrl.copy()
        c[2, 1] = bad
        with pytest.raises(GeometryError, match="finite and weights positive"):
            NurbsCurve(2, knots, c, w)
    with pytest.raises(GeometryError, match="finite and non-decreasing"):
        NurbsCurve(2, knots[[0, 1, 2, 4, 3, 5, 6]], ctrl, w)
    with pytest.raises(GeometryError, match="empty parameter range"):
        NurbsCurve(1, [0.0, 1.0], np.zeros((0, 3)), np.zeros(0))


def test_with_control_points_keeps_knots_and_weights_and_checks_the_points():
    rng = np.random.default_rng(7)
    c = random_curve(rng, 3, 5)
    flat = c.with_control_points(c.control_points[:, :2])
    assert flat.knots is c.knots and flat.weights is c.weights and flat.degree == c.degree
    assert flat.dim == 2 and not flat.control_points.flags.writeable
    t = np.linspace(*c.domain, 9)
    full = NurbsCurve(c.degree, c.knots, c.control_points[:, :2], c.weights)
    np.testing.assert_array_equal(flat.points(t), full.points(t))
    bad = c.control_points.copy()
    bad[1, 0] = np.inf
    with pytest.raises(GeometryError, match="finite"):
        c.with_control_points(bad)
    n = c.control_points.shape[0]
    with pytest.raises(GeometryError, match=rf"\({n}, 2\) or \({n}, 3\)"):
        c.with_control_points(c.control_points[:-1])


def test_transformed_rejects_projective_matrix():
    s = sphere(1.0)
    bad = np.eye(4)
    bad[3, 0] = 0.5
    with pytest.raises(GeometryError, match="affine"):
        s.transformed(bad)
    with pytest.raises(GeometryError, match=r"\(4, 4\)"):
        s.transformed(np.eye(3))


# ---------------------------------------------------------------------------
# grid evaluation
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_grid_equals_scattered(seed):
    rng = np.random.default_rng(500 + seed)
    s = random_surface(rng)
    us = np.r_[sample_params(rng, s.knots_u, s.degree_u, 7), -0.5]
    vs = np.r_[sample_params(rng, s.knots_v, s.degree_v, 5), 1.5]
    grid = surface_grid_derivatives(s, us, vs, 2)
    assert grid.shape == (us.size, vs.size, 3, 3, 3)
    uu, vv = np.meshgrid(us, vs, indexing="ij")
    scattered = surface_derivatives(s, uu.ravel(), vv.ravel(), 2).reshape(grid.shape)
    for k in range(3):
        for l in range(3):
            assert rel_err(grid[:, :, k, l], scattered[:, :, k, l]) < 1e-12


# ---------------------------------------------------------------------------
# normals
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(4))
def test_normals_unit_and_orthogonal(seed):
    rng = np.random.default_rng(600 + seed)
    s = random_surface(rng)
    u, v = rng.uniform(0, 1, 500), rng.uniform(0, 1, 500)
    n = surface_normals(s, u, v)
    d = surface_derivatives(s, u, v, 1)
    su, sv = d[:, 1, 0], d[:, 0, 1]
    np.testing.assert_allclose(np.linalg.norm(n, axis=1), 1.0, atol=1e-12)
    lengths = np.linalg.norm(su, axis=1) * np.linalg.norm(sv, axis=1)
    ok = np.linalg.norm(np.cross(su, sv), axis=1) > 1e-6 * lengths
    assert np.max(np.abs(np.einsum("md,md->m", n, su))[ok] / np.linalg.norm(su, axis=1)[ok]) < 1e-12
    assert np.max(np.abs(np.einsum("md,md->m", n, sv))[ok] / np.linalg.norm(sv, axis=1)[ok]) < 1e-12
    assert np.all(np.einsum("md,md->m", n, np.cross(su, sv))[ok] > 0)  # orientation S_u x S_v
    np.testing.assert_array_equal(s.normals(u, v), n)


def test_sphere_normals_including_poles_and_seam():
    centre = np.array([5.0, -2.0, 1.0])
    s = sphere(3.0, centre)
    rng = np.random.default_rng(1)
    u = np.r_[rng.uniform(0, 1, 200), 0.0, 0.3, 1.0, 0.0, 0.7, 1.0, 0.0, 1.0]
    v = np.r_[rng.uniform(0, 1, 200), 0.0, 0.0, 0.0, 1.0, 1.0, 1.0, 0.5, 0.5]
    p = surface_points(s, u, v)
    np.testing.assert_allclose(np.linalg.norm(p - centre, axis=1), 3.0, atol=1e-12)
    n = surface_normals(s, u, v)
    assert np.all(np.isfinite(n))
    np.testing.assert_allclose(n, (p - centre) / 3.0, atol=1e-9)
    np.testing.assert_allclose(n[-8:-5], [[0, 0, -1]] * 3, atol=1e-12)  # south pole
    np.testing.assert_allclose(n[-5:-2], [[0, 0, 1]] * 3, atol=1e-12)  # north pole


def test_cone_apex_normal_is_the_generator_limit():
    s = cone(2.0, 3.0)
    u = np.linspace(0, 1, 17)
    apex = surface_normals(s, u, np.zeros_like(u))
    along = surface_normals(s, u, np.full_like(u, 0.6))  # the normal is constant along a generator
    assert np.all(np.isfinite(apex))
    np.testing.assert_allclose(apex, along, atol=1e-9)
    np.testing.assert_allclose(surface_points(s, u, np.zeros_like(u)), [[0, 0, 3.0]] * u.size, atol=1e-12)


def test_collapsed_edge_of_a_random_patch_has_finite_normals():
    rng = np.random.default_rng(9)
    s = random_surface(rng, 3)
    ctrl = np.array(s.control_points)
    ctrl[:, -1] = ctrl[0, -1]  # the whole edge v = 1 shrinks to one point
    t = NurbsSurface(s.degree_u, s.degree_v, s.knots_u, s.knots_v, ctrl, s.weights)
    u = np.linspace(0, 1, 33)
    n_edge = surface_normals(t, u, np.ones_like(u))
    assert np.all(np.isfinite(n_edge))
    np.testing.assert_allclose(np.linalg.norm(n_edge, axis=1), 1.0, atol=1e-12)
    near = surface_normals(t, u, np.full_like(u, 1 - 1e-6))  # the limit from inside
    assert np.min(np.einsum("md,md->m", n_edge, near)) > 1 - 1e-4


# ---------------------------------------------------------------------------
# points and tangents laid out for ray refinement
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(10))
def test_surface_tangents_match_geomdl(seed):
    rng = np.random.default_rng(1300 + seed)
    s = random_surface(rng)
    if seed % 2:  # equal weights: the polynomial branch
        s = NurbsSurface(s.degree_u, s.degree_v, s.knots_u, s.knots_v, s.control_points, np.full(s.weights.shape, 2.5))
    g = to_geomdl_surface(s)
    u = sample_params(rng, s.knots_u, s.degree_u, 25)
    v = sample_params(rng, s.knots_v, s.degree_v, 25)
    m = min(u.size, v.size)
    u, v = rng.permutation(u)[:m], rng.permutation(v)[:m]
    got = surface_tangents(s, u, v)
    assert got.shape == (3, 3, m)
    ref = np.array([g.derivatives(float(a), float(b), order=1) for a, b in zip(u, v)])
    assert rel_err(got[0].T, ref[:, 0, 0]) < 1e-9
    assert rel_err(got[1].T, ref[:, 1, 0]) < 1e-9
    assert rel_err(got[2].T, ref[:, 0, 1]) < 1e-9


def test_surface_tangents_in_blocks_and_clamped_like_surface_derivatives():
    rng = np.random.default_rng(1400)
    s = random_surface(rng, 3)
    u = np.r_[rng.uniform(-0.2, 1.2, 20000), 0.0, 1.0]
    v = np.r_[rng.uniform(-0.2, 1.2, 20000), 1.0, 0.0]
    got = surface_tangents(s, u, v)
    ref = surface_derivatives(s, u, v, 1)
    for row, (k, l) in enumerate([(0, 0), (1, 0), (0, 1)]):
        np.testing.assert_allclose(got[row].T, ref[:, k, l], rtol=0, atol=1e-11 * np.abs(ref[:, k, l]).max())


def test_normals_from_tangents_equal_surface_normals_including_poles():
    s = sphere(3.0)
    rng = np.random.default_rng(2)
    u = np.r_[rng.uniform(0, 1, 300), 0.0, 0.4, 1.0, 0.2]
    v = np.r_[rng.uniform(0, 1, 300), 0.0, 0.0, 1.0, 1.0]  # the last four at the poles
    tan = surface_tangents(s, u, v)
    n = normals_from_tangents(s, u, v, tan[1], tan[2])
    np.testing.assert_allclose(n.T, surface_normals(s, u, v), atol=1e-12)
    np.testing.assert_allclose(n[:, -4:-2].T, [[0, 0, -1]] * 2, atol=1e-12)


# ---------------------------------------------------------------------------
# closest points
# ---------------------------------------------------------------------------


def brute_force_distance(s: NurbsSurface, pts: np.ndarray, box=(0.0, 1.0, 0.0, 1.0), n: int = 700):
    us, vs = np.linspace(box[0], box[1], n), np.linspace(box[2], box[3], n)
    dense = surface_grid_derivatives(s, us, vs, 0)[:, :, 0, 0].reshape(-1, 3)
    return cKDTree(dense).query(pts)[0]


def assert_optimal(s: NurbsSurface, pts, uv, xyz, dist, box):
    """First-order optimality: residual orthogonal to each tangent unless held by a bound."""
    d = surface_derivatives(s, uv[:, 0], uv[:, 1], 1)
    np.testing.assert_allclose(xyz, d[:, 0, 0], atol=1e-12)
    r = xyz - pts
    np.testing.assert_allclose(dist, np.linalg.norm(r, axis=1), atol=1e-12)
    for axis, tangent in enumerate((d[:, 1, 0], d[:, 0, 1])):
        g = np.einsum("md,md->m", tangent, r)
        cosine = np.abs(g) / (np.linalg.norm(tangent, axis=1) * np.linalg.norm(r, axis=1) + 1e-300)
        at_lo = uv[:, axis] <= box[2 * axis]
        at_hi = uv[:, axis] >= box[2 * axis + 1]
        held = (at_lo & (g > 0)) | (at_hi & (g < 0))
        assert np.all((cosine < 1e-7) | held | (dist < 1e-9))


@pytest.mark.parametrize("seed", range(3))
def test_closest_point_on_surface_against_brute_force(seed):
    rng = np.random.default_rng(700 + seed)
    s = gentle_surface(rng)
    pts = np.c_[rng.uniform(-20, 120, 400), rng.uniform(-20, 100, 400), rng.uniform(-40, 40, 400)]
    uv, xyz, dist = closest_point_on_surface(s, pts)
    brute = brute_force_distance(s, pts)
    assert np.all(dist <= brute + 1e-9)  # never worse than dense sampling
    assert np.all(brute - dist < 0.05)  # and no better than its sampling error (~0.2 mm spacing)
    assert_optimal(s, pts, uv, xyz, dist, s.domain)


def test_closest_point_from_mediocre_seeds_and_within_bounds():
    rng = np.random.default_rng(11)
    s = gentle_surface(rng)
    uv_true = rng.uniform(0.1, 0.9, (300, 2))
    base = surface_points(s, uv_true[:, 0], uv_true[:, 1])
    pts = base + surface_normals(s, uv_true[:, 0], uv_true[:, 1]) * rng.uniform(-2, 2, (300, 1))
    far = np.clip(uv_true + rng.choice([-0.35, 0.35], (300, 2)), 0, 1)
    uv, xyz, dist = closest_point_on_surface(s, pts, far)
    good = closest_point_on_surface(s, pts)[2]
    assert np.mean(np.abs(dist - good) < 1e-9) > 0.97  # a far seed may rarely find another local minimum
    assert_optimal(s, pts, uv, xyz, dist, s.domain)
    box = (0.2, 0.5, 0.3, 0.6)
    uvb, xyzb, distb = closest_point_on_surface(s, pts, bounds=box)
    assert np.all((uvb[:, 0] >= 0.2) & (uvb[:, 0] <= 0.5) & (uvb[:, 1] >= 0.3) & (uvb[:, 1] <= 0.6))
    brute = brute_force_distance(s, pts, box, 400)
    assert np.all(distb <= brute + 1e-9) and np.all(brute - distb < 0.05)
    assert_optimal(s, pts, uvb, xyzb, distb, box)


def test_closest_point_on_sphere_is_radial():
    centre = np.array([1.0, 2.0, 3.0])
    unit = sphere(10.0, centre)  # reparametrized to angles, as IGES analytic surfaces come
    ku, kv = 2 * np.pi * unit.knots_u, np.pi * unit.knots_v - np.pi / 2
    s = NurbsSurface(2, 2, ku, kv, unit.control_points, unit.weights)
    rng = np.random.default_rng(5)
    direction = rng.normal(size=(500, 3))
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    radius = rng.uniform(0.5, 30.0, (500, 1))
    pts = centre + direction * radius
    pts[:2] = centre + [[0, 0, 15.0], [0, 0, -4.0]]  # above and below the poles
    radius = np.linalg.norm(pts - centre, axis=1, keepdims=True)
    uv, xyz, dist = closest_point_on_surface(s, pts)
    np.testing.assert_allclose(xyz, centre + 10.0 * (pts - centre) / radius, atol=1e-7)
    np.testing.assert_allclose(dist, np.abs(radius[:, 0] - 10.0), atol=1e-9)
    assert np.all((uv >= [0, -np.pi / 2]) & (uv <= [2 * np.pi, np.pi / 2]))


def test_closest_point_on_a_c0_ridge():
    """A roof: a degree-1 profile (45 degree slopes, ridge at u = 0.5) swept along a rational line."""
    roof = np.array([[0.0, 0.0], [10.0, 10.0], [20.0, 0.0]])  # (x, z)
    y = np.array([0.0, 15.0, 30.0])
    ctrl = np.zeros((3, 3, 3))
    ctrl[..., 0], ctrl[..., 1], ctrl[..., 2] = roof[:, None, 0], y[None, :], roof[:, None, 1]
    s = NurbsSurface(1, 2, [0, 0, 0.5, 1, 1], [0, 0, 0, 1, 1, 1], ctrl, np.outer([1, 1, 1], [1, 2, 1]))
    rng = np.random.default_rng(8)
    h, off, along = rng.uniform(1, 5, 200), rng.uniform(-0.9, 0.9, 200), rng.uniform(2, 28, 200)
    pts = np.c_[10 + off * h, along, 10 + h]  # inside the ridge's normal cone: the ridge is nearest
    expect = np.hypot(off * h, h)
    _, xyz, dist = closest_point_on_surface(s, pts)
    np.testing.assert_allclose(dist, expect, atol=1e-8)
    np.testing.assert_allclose(xyz, np.c_[np.full(200, 10.0), along, np.full(200, 10.0)], atol=1e-7)
    seeds_off = np.c_[rng.choice([0.3, 0.5, 0.7], 200), rng.uniform(0, 1, 200)]  # off along the ridge
    _, _, dist2 = closest_point_on_surface(s, pts, seeds_off)
    np.testing.assert_allclose(dist2, expect, atol=1e-8)


@settings(max_examples=15, deadline=None)
@given(seed=seeds)
def test_closest_distance_is_invariant_under_rigid_motion(seed):
    rng = np.random.default_rng(seed)
    s = gentle_surface(rng)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    mat = np.eye(4)
    mat[:3, :3], mat[:3, 3] = q, rng.normal(size=3) * 50
    pts = np.c_[rng.uniform(0, 100, 30), rng.uniform(0, 80, 30), rng.uniform(-30, 30, 30)]
    _, _, dist = closest_point_on_surface(s, pts)
    _, xyz, moved = closest_point_on_surface(s.transformed(mat), pts @ q.T + mat[:3, 3])
    np.testing.assert_allclose(moved, dist, atol=1e-8)


@pytest.mark.parametrize("seed", range(3))
def test_closest_point_on_curve_against_brute_force(seed):
    rng = np.random.default_rng(800 + seed)
    c = random_curve(rng, 3)
    pts = rng.normal(size=(500, 3))
    t, xyz, dist = closest_point_on_curve(c, pts)
    dense = curve_points(c, np.linspace(0, 1, 200_001))
    brute = cKDTree(dense).query(pts)[0]
    assert np.all(dist <= brute + 1e-9) and np.all(brute - dist < 1e-3)
    d = curve_derivatives(c, t, 1)
    g = np.einsum("md,md->m", d[:, 1], xyz - pts)
    cosine = np.abs(g) / (np.linalg.norm(d[:, 1], axis=1) * dist + 1e-300)
    held = ((t <= 0) & (g > 0)) | ((t >= 1) & (g < 0))
    # at a C0 knot the optimum may sit on the kink: one-sided slopes of |C - P|^2 bracket 0
    values, counts = np.unique(c.knots[c.degree + 1 : -c.degree - 1], return_counts=True)
    kinks = values[counts >= c.degree]
    kink = kinks[np.argmin(np.abs(t[:, None] - kinks[None]), axis=1)] if kinks.size else t + 1.0
    near = np.abs(t - kink) < 1e-8

    def slope(s):
        return np.einsum("md,md->m", curve_derivatives(c, s, 1)[:, 1], curve_points(c, s) - pts)

    kink_ok = near & (slope(kink - 1e-9) <= 1e-6) & (slope(kink + 1e-9) >= -1e-6)
    assert np.all((cosine < 1e-7) | held | kink_ok)


def test_closest_point_on_circle_2d():
    pts, w, knots = circle_u()
    c = NurbsCurve(2, knots, 4.0 * pts, w)
    rng = np.random.default_rng(2)
    q = rng.normal(size=(300, 2)) * 6
    t, xy, dist = closest_point_on_curve(c, q)
    r = np.linalg.norm(q, axis=1)
    np.testing.assert_allclose(xy, 4.0 * q / r[:, None], atol=1e-8)
    np.testing.assert_allclose(dist, np.abs(r - 4.0), atol=1e-9)
    t2, _, d2 = closest_point_on_curve(c, q, bounds=(0.0, 0.25))
    assert np.all((t2 >= 0) & (t2 <= 0.25))
    angle = np.arctan2(q[:, 1], q[:, 0])
    ends = np.minimum(np.linalg.norm(q - [4.0, 0.0], axis=1), np.linalg.norm(q - [0.0, 4.0], axis=1))
    on_arc = (angle >= 0) & (angle <= np.pi / 2)  # radial foot inside the quarter arc, else an end
    np.testing.assert_allclose(d2, np.where(on_arc, np.abs(r - 4.0), ends), atol=1e-8)


# ---------------------------------------------------------------------------
# input validation
# ---------------------------------------------------------------------------


def test_bad_inputs_raise_geometry_error():
    s = sphere(1.0)
    with pytest.raises(GeometryError, match="equal shapes"):
        surface_derivatives(s, [0.1, 0.2], [0.1])
    with pytest.raises(GeometryError, match="finite"):
        surface_points(s, [np.nan], [0.1])
    with pytest.raises(GeometryError, match="order"):
        surface_derivatives(s, [0.1], [0.1], -1)
    with pytest.raises(GeometryError, match=r"\(m, 3\)"):
        closest_point_on_surface(s, np.zeros((4, 2)))
    with pytest.raises(GeometryError, match="uv0"):
        closest_point_on_surface(s, np.zeros((4, 3)), np.zeros((3, 2)))
    with pytest.raises(GeometryError, match="do not meet"):
        closest_point_on_surface(s, np.zeros((4, 3)), bounds=(2.0, 3.0, 0.0, 1.0))
    with pytest.raises(GeometryError, match="tol"):
        closest_point_on_surface(s, np.zeros((4, 3)), tol=0.0)
    empty = closest_point_on_surface(s, np.zeros((0, 3)))
    assert [a.shape for a in empty] == [(0, 2), (0, 3), (0,)]
    with pytest.raises(GeometryError, match="spans"):
        basis_function_derivatives(s.knots_u, 2, np.array([0]), np.array([0.1]), 1)


# ---------------------------------------------------------------------------
# speed (printed, not asserted)
# ---------------------------------------------------------------------------


def test_speed_against_geomdl_10k_scattered_first_derivatives(capsys):
    rng = np.random.default_rng(0)
    p = 3
    knots = np.r_[np.zeros(p + 1), np.linspace(0, 1, 6)[1:-1], np.ones(p + 1)]
    s = NurbsSurface(p, p, knots, knots, rng.normal(size=(8, 8, 3)), rng.uniform(0.5, 2.0, (8, 8)))
    u, v = rng.uniform(0, 1, 10_000), rng.uniform(0, 1, 10_000)
    ours_s = []
    for _ in range(7):
        start = time.perf_counter()
        ours = surface_derivatives(s, u, v, 1)
        ours_s.append(time.perf_counter() - start)
    g = to_geomdl_surface(s)
    start = time.perf_counter()
    ref = np.array([g.derivatives(float(a), float(b), order=1) for a, b in zip(u, v)])
    geomdl_s = time.perf_counter() - start
    for k, l in ((0, 0), (1, 0), (0, 1)):
        assert rel_err(ours[:, k, l], ref[:, k, l]) < 1e-9
    us = np.linspace(0, 1, 100)
    start = time.perf_counter()
    surface_grid_derivatives(s, us, us, 1)
    grid_s = time.perf_counter() - start
    with capsys.disabled():
        print(
            f"\n10k scattered S, S_u, S_v: scanplan {1e3 * np.median(ours_s):.1f} ms, "
            f"geomdl {1e3 * geomdl_s:.0f} ms ({geomdl_s / np.median(ours_s):.0f}x); "
            f"100 x 100 grid {1e3 * grid_s:.2f} ms"
        )


@pytest.mark.parametrize("seed", range(6))
def test_curve_points_many_equals_one_curve_at_a_time(seed):
    """Several curves of mixed degrees evaluated together give exactly what each gives alone,
    in one block and in several (``m`` above the block size)."""
    rng = np.random.default_rng(seed)
    curves = [random_curve(rng, 2, max_degree=4) for _ in range(int(rng.integers(1, 6)))]
    m = (200, 10_000)[seed % 2]
    index = rng.integers(0, len(curves), m)
    t = rng.uniform(-0.2, 1.2, m)  # some outside the domains: clamped per curve
    got = curve_points_many(curves, index, t)
    for i, c in enumerate(curves):
        sel = index == i
        np.testing.assert_array_equal(got[sel], curve_points(c, t[sel]))


def test_curve_points_many_rejects_bad_input():
    rng = np.random.default_rng(0)
    flat, space = random_curve(rng, 2), random_curve(rng, 3)
    with pytest.raises(GeometryError):
        curve_points_many([flat, space], np.array([0, 1]), np.array([0.1, 0.2]))
    with pytest.raises(GeometryError):
        curve_points_many([flat], np.array([1]), np.array([0.1]))
    with pytest.raises(GeometryError):
        curve_points_many([flat], np.array([0.0]), np.array([0.1]))
    assert curve_points_many([flat], np.zeros(0, dtype=int), np.zeros(0)).shape == (0, 2)
