"""Closest points of point chains by continuation, against the multi-start search and the exact curve on the surface."""

from __future__ import annotations

import numpy as np
import pytest

from scanplan.errors import GeometryError
from scanplan.geometry.chain_projection import _smooth_knots, closest_points_along_chains
from scanplan.geometry.conversion import cylinder_patch, torus_patch
from scanplan.geometry.nurbs import NurbsSurface, surface_derivatives, surface_points
from scanplan.geometry.projection import _c0_edges, closest_points_on_surfaces


def wavy_surface(rng: np.random.Generator) -> NurbsSurface:
    """A random bicubic B-spline over [0, 1]^2, a wavy sheet about 100 mm wide."""
    knots = np.r_[np.zeros(4), np.sort(rng.uniform(0.1, 0.9, 3)), np.ones(4)]
    u, v = np.meshgrid(np.linspace(0, 100, 7), np.linspace(0, 100, 7), indexing="ij")
    ctrl = np.stack([u, v, rng.normal(scale=8.0, size=u.shape)], axis=-1)
    return NurbsSurface(3, 3, knots, knots, ctrl, np.ones((7, 7)))


def chain_on(surface: NurbsSurface, rng: np.random.Generator, m: int = 300) -> tuple[np.ndarray, np.ndarray]:
    """Points along a smooth closed uv path inside the domain: (m, 2) uv and (m, 3) mm."""
    t = np.linspace(0, 2 * np.pi, m, endpoint=False)
    c = rng.uniform(0.4, 0.6, 2)
    uv = np.column_stack([c[0] + 0.3 * np.cos(t), c[1] + 0.25 * np.sin(2 * t + rng.uniform(0, 1))])
    return uv, surface_points(surface, uv[:, 0], uv[:, 1])


@pytest.mark.parametrize("seed", range(3))
def test_points_on_the_surface_find_their_own_parameters(seed):
    rng = np.random.default_rng(5200 + seed)
    surfaces = [wavy_surface(rng) for _ in range(2)]
    chains = [chain_on(s, rng) for s in surfaces]
    got = closest_points_along_chains(surfaces, [xyz for _, xyz in chains], accept_distance=1e-6)
    for s, (uv_true, xyz), (uv, found, dist) in zip(surfaces, chains, got):
        np.testing.assert_allclose(uv, uv_true, atol=1e-9)
        np.testing.assert_allclose(found, surface_points(s, uv[:, 0], uv[:, 1]), atol=1e-9)
        assert dist.max() <= 1e-6


def test_points_off_the_surface_take_the_multi_start_search():
    rng = np.random.default_rng(5300)
    s = wavy_surface(rng)
    uv_true, xyz = chain_on(s, rng)
    d = surface_derivatives(s, uv_true[:, 0], uv_true[:, 1], 1)
    normal = np.cross(d[:, 1, 0], d[:, 0, 1])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    # every other point 0.5 mm off the surface: far beyond the accepted distance
    lifted = xyz + np.where(np.arange(xyz.shape[0]) % 2 == 0, 0.5, 0.0)[:, None] * normal
    (uv, found, dist), = closest_points_along_chains([s], [lifted], accept_distance=1e-3)
    (uv_ref, found_ref, dist_ref), = closest_points_on_surfaces([s], [lifted])
    off = np.arange(xyz.shape[0]) % 2 == 0
    np.testing.assert_array_equal(uv[off], uv_ref[off])
    np.testing.assert_allclose(dist[off], 0.5, rtol=1e-6)  # the normal foot: the lifted point's own parameters
    np.testing.assert_allclose(uv[~off], uv_true[~off], atol=1e-9)
    assert np.linalg.norm(found - found_ref, axis=1).max() <= 2e-3


def seam_rectangle():
    """A cylinder and a closed rectangle loop in its uv whose two vertical sides lie on the seam."""
    s = cylinder_patch(np.zeros(3), np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), 10.0, (0.0, 2 * np.pi), (0.0, 30.0))
    u0, u1, v0, v1 = s.domain
    t = np.linspace(0, 1, 60, endpoint=False)
    uv = np.vstack([
        np.column_stack([u0 + t * (u1 - u0), np.full(60, v0)]),
        np.column_stack([np.full(60, u1), v0 + t * (v1 - v0)]),
        np.column_stack([u1 - t * (u1 - u0), np.full(60, v1)]),
        np.column_stack([np.full(60, u0), v1 - t * (v1 - v0)]),
        [[u0, v0]],  # closed, as the loader's loops are
    ])
    return s, uv, surface_points(s, uv[:, 0], uv[:, 1])


def test_seam_points_take_the_side_of_their_chain():
    s, uv_true, xyz = seam_rectangle()
    (uv, _, dist), = closest_points_along_chains([s], [xyz], accept_distance=1e-6)
    # the side u = u1 going up and the side u = u0 coming down: no jump across the seam
    np.testing.assert_allclose(uv, uv_true, atol=1e-9)
    assert dist.max() <= 1e-6  # the accepted distance


def test_without_continuity_a_closed_surface_takes_the_multi_start_search():
    s, _, xyz = seam_rectangle()
    (got, _, _), = closest_points_along_chains([s], [xyz], accept_distance=1e-6, seams_by_continuity=False)
    (ref, _, _), = closest_points_on_surfaces([s], [xyz])
    np.testing.assert_array_equal(got, ref)


def test_bad_arguments_raise():
    s = wavy_surface(np.random.default_rng(1))
    with pytest.raises(GeometryError):
        closest_points_along_chains([s], [np.zeros((3, 3))], accept_distance=0.0)
    with pytest.raises(GeometryError):
        closest_points_along_chains([s], [np.zeros((3, 3))], accept_distance=1e-3, stride=0)
    with pytest.raises(GeometryError):
        closest_points_along_chains([s], [], accept_distance=1e-3)


def test_the_knots_of_rational_circles_are_smooth_and_a_kink_is_not():
    torus = torus_patch(np.zeros(3), [0, 0, 1.0], [1.0, 0, 0], 40.0, 10.0, (0.0, 2 * np.pi), (-np.pi, np.pi))
    for knots, degree, pw in (
        (torus.knots_u, torus.degree_u, torus.homogeneous),
        (torus.knots_v, torus.degree_v, torus.homogeneous.transpose(1, 0, 2)),
    ):
        inner = _c0_edges(knots, degree, knots[0], knots[-1])[1:-1]
        assert inner.size >= 3  # the double knots between the circles' arcs
        assert _smooth_knots(knots, degree, pw, inner, 1e-10).all()
    # a folded sheet: degree 1 across the fold, which bends by 10 degrees
    bend = np.deg2rad(10.0)
    rows = np.array([[-50.0, 0.0, 0.0], [0.0, 0.0, 0.0], [50.0 * np.cos(bend), 0.0, 50.0 * np.sin(bend)]])
    ctrl = np.stack([rows, rows + [0.0, 30.0, 0.0]], axis=1)
    folded = NurbsSurface(1, 1, [0, 0, 0.5, 1, 1], [0, 0, 1, 1], ctrl, np.ones((3, 2)))
    assert not _smooth_knots(folded.knots_u, 1, folded.homogeneous, np.array([0.5]), 1e-10).any()
    # straight (no bend, even speed): smooth
    flat_rows = np.array([[-50.0, 0.0, 0.0], [0.0, 0.0, 0.0], [50.0, 0.0, 0.0]])
    flat_ctrl = np.stack([flat_rows, flat_rows + [0, 30.0, 0]], axis=1)
    flat = NurbsSurface(1, 1, [0, 0, 0.5, 1, 1], [0, 0, 1, 1], flat_ctrl, np.ones((3, 2)))
    assert _smooth_knots(flat.knots_u, 1, flat.homogeneous, np.array([0.5]), 1e-10).all()


def test_chains_across_smooth_knots_and_a_crease_find_their_own_parameters():
    torus = torus_patch(np.zeros(3), [0, 0, 1.0], [1.0, 0, 0], 40.0, 10.0, (0.0, 2 * np.pi), (-np.pi, np.pi))
    t = np.linspace(0.1, 0.9, 200)
    uv_torus = np.column_stack([t * 2 * np.pi, 0.3 + 0.2 * np.sin(5 * t)])
    bend = np.deg2rad(30.0)
    rows = np.array([[-50.0, 0.0, 0.0], [0.0, 0.0, 0.0], [50.0 * np.cos(bend), 0.0, 50.0 * np.sin(bend)]])
    ctrl = np.stack([rows, rows + [0, 30.0, 0]], axis=1)
    folded = NurbsSurface(1, 1, [0, 0, 0.5, 1, 1], [0, 0, 1, 1], ctrl, np.ones((3, 2)))
    uv_fold = np.column_stack([np.linspace(0.05, 0.95, 101), np.linspace(0.1, 0.9, 101)])  # crosses the fold at u = 0.5
    surfaces = [torus, folded]
    uvs = [uv_torus, uv_fold]
    chains = [surface_points(s, uv[:, 0], uv[:, 1]) for s, uv in zip(surfaces, uvs)]
    got = closest_points_along_chains(surfaces, chains, accept_distance=1e-6)
    for uv_true, (uv, _, dist) in zip(uvs, got):
        np.testing.assert_allclose(uv, uv_true, atol=1e-9)
        assert dist.max() <= 1e-9


def test_a_chain_across_the_seam_continues_on_the_other_side():
    s = cylinder_patch(np.zeros(3), np.array([0, 0, 1.0]), np.array([1.0, 0, 0]), 10.0, (0.0, 2 * np.pi), (0.0, 30.0))
    u0, u1, v0, v1 = s.domain
    t = np.linspace(0.0, 1.0, 161)
    u = np.mod(u1 - 0.3 * (u1 - u0) + 0.6 * (u1 - u0) * t - u0, u1 - u0) + u0  # once round the seam
    uv_true = np.column_stack([u, v0 + 0.2 * (v1 - v0) + 0.5 * (v1 - v0) * t])
    xyz = surface_points(s, uv_true[:, 0], uv_true[:, 1])
    (uv, _, dist), = closest_points_along_chains([s], [xyz], accept_distance=1e-6)
    off = np.abs(uv_true[:, 0] - u0) > 1e-6  # the seam point itself may take either side
    np.testing.assert_allclose(uv[off], uv_true[off], atol=1e-9)
    assert dist.max() <= 1e-9
