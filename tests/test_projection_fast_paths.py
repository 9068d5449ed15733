"""Closest points: flat parallelograms in closed form, several surfaces at once, against Newton and brute force."""

from __future__ import annotations

import numpy as np
import pytest

from scanplan.geometry.nurbs import NurbsSurface, surface_points
from scanplan.geometry import projection
from scanplan.geometry.projection import _affine_patch, closest_point_on_surface


def parallelogram(rng: np.random.Generator) -> NurbsSurface:
    """A random flat degree (1, 1) patch over a random domain, 2 x 2 equal weights."""
    p00 = rng.normal(scale=20.0, size=3)
    a, b = rng.normal(scale=30.0, size=(2, 3))
    ctrl = np.array([[p00, p00 + b], [p00 + a, p00 + a + b]])
    u0, v0 = rng.uniform(-5, 5, 2)
    u1, v1 = u0 + rng.uniform(0.5, 4), v0 + rng.uniform(0.5, 4)
    return NurbsSurface(1, 1, [u0, u0, u1, u1], [v0, v0, v1, v1], ctrl, np.full((2, 2), rng.uniform(0.5, 2.0)))


def elevated_in_u(s: NurbsSurface) -> NurbsSurface:
    """The same surface and parametrization written with degree 2 in u."""
    p = s.control_points
    ctrl = np.stack([p[0], 0.5 * (p[0] + p[1]), p[1]])
    u0, u1 = s.domain[:2]
    return NurbsSurface(2, 1, [u0, u0, u0, u1, u1, u1], s.knots_v, ctrl, np.full((3, 2), s.weights[0, 0]))


def brute_force(s: NurbsSurface, pts: np.ndarray, box, n: int = 301) -> np.ndarray:
    u = np.linspace(box[0], box[1], n)
    v = np.linspace(box[2], box[3], n)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    grid = surface_points(s, uu.ravel(), vv.ravel())
    return np.sqrt(((pts[:, None, :] - grid[None]) ** 2).sum(-1)).min(axis=1)


@pytest.mark.parametrize("seed", range(4))
def test_parallelogram_closed_form_matches_newton_and_brute_force(seed, monkeypatch):
    rng = np.random.default_rng(4100 + seed)
    s = parallelogram(rng)
    assert _affine_patch(s) is not None
    elevated = elevated_in_u(s)
    np.testing.assert_allclose(_affine_patch(elevated)[1], _affine_patch(s)[1], rtol=1e-12)
    u0, u1, v0, v1 = s.domain
    # points on the patch, above and below it, and far outside its edges and corners
    uv = np.c_[rng.uniform(u0 - 0.6 * (u1 - u0), u1 + 0.6 * (u1 - u0), 300),
               rng.uniform(v0 - 0.6 * (v1 - v0), v1 + 0.6 * (v1 - v0), 300)]
    ctrl = s.control_points
    a = (ctrl[1, 0] - ctrl[0, 0]) / (u1 - u0)
    b = (ctrl[0, 1] - ctrl[0, 0]) / (v1 - v0)
    normal = np.cross(a, b) / np.linalg.norm(np.cross(a, b))
    pts = ctrl[0, 0] + np.outer(uv[:, 0] - u0, a) + np.outer(uv[:, 1] - v0, b)
    pts += normal * rng.uniform(-20, 20, (300, 1))
    for box in (None, (u0 + 0.3 * (u1 - u0), u0 + 0.6 * (u1 - u0), v0 + 0.1 * (v1 - v0), v0 + 0.9 * (v1 - v0))):
        got_uv, got_xyz, got_d = closest_point_on_surface(s, pts, bounds=box)
        with monkeypatch.context() as m:  # the same surface through the Newton iteration
            m.setattr(projection, "_affine_patch", lambda surface: None)
            ref_uv, _, ref_d = closest_point_on_surface(elevated, pts, bounds=box)
        el_uv, _, el_d = closest_point_on_surface(elevated, pts, bounds=box)  # closed form at degree 2
        assert np.abs(el_uv - got_uv).max() < 1e-12 * (1 + np.abs(got_uv).max())
        scale = max(u1 - u0, v1 - v0)
        assert np.abs(got_uv - ref_uv).max() < 1e-8 * scale
        assert np.abs(got_d - ref_d).max() < 1e-8 * np.linalg.norm(np.ptp(ctrl.reshape(-1, 3), axis=0))
        brute = brute_force(s, pts, box or s.domain)
        assert np.all(got_d <= brute + 1e-9)
        np.testing.assert_allclose(got_xyz, surface_points(s, got_uv[:, 0], got_uv[:, 1]), atol=1e-12, rtol=0)
        lo, hi = (np.array([box[0], box[2]]), np.array([box[1], box[3]])) if box else \
            (np.array([u0, v0]), np.array([u1, v1]))
        assert np.all((got_uv >= lo) & (got_uv <= hi))


def test_twisted_or_rational_patches_take_the_newton_iteration():
    rng = np.random.default_rng(17)
    s = parallelogram(rng)
    twisted_ctrl = s.control_points.copy()
    twisted_ctrl[1, 1] += [0.0, 0.0, 3.0]
    twisted = NurbsSurface(1, 1, s.knots_u, s.knots_v, twisted_ctrl, s.weights)
    rational = NurbsSurface(1, 1, s.knots_u, s.knots_v, s.control_points, [[1.0, 2.0], [1.0, 1.0]])
    for other in (twisted, rational):
        assert _affine_patch(other) is None
        u0, u1, v0, v1 = other.domain
        pts = surface_points(other, rng.uniform(u0, u1, 50), rng.uniform(v0, v1, 50))
        pts += rng.normal(scale=2.0, size=pts.shape)
        _, _, dist = closest_point_on_surface(other, pts)
        assert np.all(dist <= brute_force(other, pts, other.domain) + 1e-9)


def _surfaces(rng: np.random.Generator, creased: bool) -> list[NurbsSurface]:
    """Random rational surfaces of mixed degrees; with ``creased``, double knots (C0 lines) in u."""
    out = []
    for i in range(8):
        p, q = (2, int(rng.integers(1, 4))) if creased else tuple(int(d) for d in rng.integers(1, 4, 2))
        inner_u = [0.3, 0.3, 0.7, 0.7] if creased and i % 2 else list(np.sort(rng.uniform(0.1, 0.9, rng.integers(0, 3))))
        ku = np.r_[np.zeros(p + 1), inner_u, np.ones(p + 1)] * (1 + i)
        kv = np.r_[np.zeros(q + 1), np.sort(rng.uniform(0.1, 0.9, rng.integers(0, 3))), np.ones(q + 1)] - i
        n_u, n_v = ku.size - p - 1, kv.size - q - 1
        grid = np.stack(np.meshgrid(np.linspace(0, 10, n_u), np.linspace(0, 10, n_v), indexing="ij"), -1)
        ctrl = np.concatenate([grid, 3.0 * rng.normal(size=(n_u, n_v, 1))], -1)
        out.append(NurbsSurface(p, q, ku, kv, ctrl, rng.uniform(0.5, 2.0, (n_u, n_v))))
    return out


@pytest.mark.parametrize("order", [0, 1, 2])
def test_surface_set_evaluates_as_each_surface_alone(order):
    from scanplan.geometry.nurbs import surface_derivatives
    from scanplan.geometry.surface_sets import SurfaceSet

    rng = np.random.default_rng(52 + order)
    surfaces = _surfaces(rng, creased=False) + _surfaces(rng, creased=True)
    index = rng.integers(0, len(surfaces), 3000)
    lo = np.array([s.domain for s in surfaces])[index]
    u = rng.uniform(lo[:, 0] - 0.1, lo[:, 1] + 0.1)  # beyond the domains too (clamped)
    v = rng.uniform(lo[:, 2] - 0.1, lo[:, 3] + 0.1)
    got = SurfaceSet(tuple(surfaces)).derivatives(index, u, v, order)
    for i, s in enumerate(surfaces):
        rows = index == i
        np.testing.assert_array_equal(got[rows], surface_derivatives(s, u[rows], v[rows], order))


@pytest.mark.parametrize("creased", [False, True])
def test_closest_points_on_surfaces_equal_separate_calls(creased):
    from scanplan.geometry.projection import closest_points_on_surfaces

    rng = np.random.default_rng(90 + creased)
    surfaces = _surfaces(rng, creased) + [parallelogram(rng) for _ in range(3)]
    points, boxes = [], []
    for i, s in enumerate(surfaces):
        u0, u1, v0, v1 = s.domain
        near = surface_points(s, rng.uniform(u0, u1, 60), rng.uniform(v0, v1, 60))
        points.append(near + rng.normal(scale=1.5, size=near.shape))
        boxes.append(None if i % 2 else (u0, 0.5 * (u0 + u1), v0 + 0.2 * (v1 - v0), v1))
    together = closest_points_on_surfaces(surfaces, points, boxes)
    for s, pts, box, got in zip(surfaces, points, boxes, together):
        alone = closest_point_on_surface(s, pts, bounds=box)
        for a, b in zip(got, alone):
            np.testing.assert_array_equal(a, b)
        assert np.all(got[2] <= brute_force(s, pts, box or s.domain, 151) + 1e-9)


def test_points_on_a_surface_come_out_the_same_from_any_start():
    """A coincident point takes its last Newton step: the foot to second order, wherever the iteration began."""
    rng = np.random.default_rng(61)
    for s in _surfaces(rng, creased=False):
        u0, u1, v0, v1 = s.domain
        uv = np.c_[rng.uniform(u0, u1, 200), rng.uniform(v0, v1, 200)]
        pts = surface_points(s, uv[:, 0], uv[:, 1])
        near = np.clip(uv + rng.normal(scale=0.02, size=uv.shape) * [u1 - u0, v1 - v0], [u0, v0], [u1, v1])
        far = np.clip(uv + rng.normal(scale=0.1, size=uv.shape) * [u1 - u0, v1 - v0], [u0, v0], [u1, v1])
        (uv_near, _, d_near), (uv_far, _, d_far) = (closest_point_on_surface(s, pts, x) for x in (near, far))
        both = (d_near <= 1e-12) & (d_far <= 1e-12)  # the same foot found from both starts
        assert both.mean() > 0.9
        np.testing.assert_allclose(uv_near[both], uv_far[both], rtol=0, atol=1e-13 * max(u1 - u0, v1 - v0))
