"""The even-odd trim test against shapes whose inside is known analytically."""

from __future__ import annotations

import numpy as np

from scanplan.geometry.trim import TrimmedDomain, points_in_loops


def regular_polygon(centre, radius, n, clockwise=False):
    a = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    if clockwise:
        a = -a
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def test_square_with_round_holes():
    """Inside the square and outside both 3000-gons: decided away from the polygons' edges, where
    the polygon and its circle agree (within ``r (1 - cos(pi / n))`` of the circle they may not)."""
    holes = (regular_polygon((3.0, 3.0), 2.0, 3000, clockwise=True), regular_polygon((7.0, 6.5), 1.5, 3000, clockwise=True))
    domain = TrimmedDomain(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0], [0.0, 10.0]]), holes)
    rng = np.random.default_rng(1)
    uv = rng.uniform(-1.0, 11.0, (200_000, 2))
    r1 = np.linalg.norm(uv - [3.0, 3.0], axis=1)
    r2 = np.linalg.norm(uv - [7.0, 6.5], axis=1)
    margin = 1e-5
    clear = (np.abs(r1 - 2.0) > margin) & (np.abs(r2 - 1.5) > margin)
    truth = np.all((uv > 0) & (uv < 10), axis=1) & (r1 > 2.0) & (r2 > 1.5)
    got = domain.contains(uv)
    np.testing.assert_array_equal(got[clear], truth[clear])
    assert np.count_nonzero(got) > 0.5 * uv.shape[0]


def comb(teeth, w, depth):
    """Base [0, W] x [0, 1] with teeth [2 k w, 2 k w + w] x [1, 1 + depth], W = 2 w teeth, counter-clockwise."""
    big = 2 * w * teeth
    verts = [(0.0, 0.0), (big, 0.0), (big, 1.0)]
    for k in reversed(range(teeth)):
        x = 2 * k * w
        verts += [(x + w, 1.0), (x + w, 1.0 + depth), (x, 1.0 + depth), (x, 1.0)]
    return np.array(verts)


def test_comb_with_many_edges_on_every_line():
    """A comb of 1500 teeth: a line through the teeth meets 3000 edges, so 4000 points there make
    12 million (edge, point) pairs, more than one batch. Inside a tooth is ``floor(u / w)`` even."""
    teeth, w, depth = 1500, 1.0, 5.0
    big = 2 * w * teeth
    domain = TrimmedDomain(comb(teeth, w, depth))
    rng = np.random.default_rng(2)
    uv = np.column_stack([rng.uniform(-1.0, big + 1.0, 4000), rng.uniform(1.5, 0.5 + depth, 4000)])
    truth = (uv[:, 0] >= 0) & (uv[:, 0] < big) & (np.floor(uv[:, 0] / w) % 2 == 0)
    np.testing.assert_array_equal(points_in_loops(uv, domain.loops), truth)


def test_points_on_the_lines_through_vertices_follow_the_half_open_rule():
    """An edge meets the line through a point when ``min(a_v, b_v) <= v < max(a_v, b_v)``: on the
    comb's bottom edge (v = 0) a point is inside, on the base's top (v = 1) inside only under a
    tooth, on the teeth's tops (v = 1 + depth) outside."""
    teeth, w, depth = 40, 1.0, 5.0
    big = 2 * w * teeth
    domain = TrimmedDomain(comb(teeth, w, depth))
    rng = np.random.default_rng(3)
    u = rng.uniform(0.0, big, 3000)
    v = rng.choice([0.0, 1.0, 1.0 + depth], 3000)
    expect = np.where(v == 0.0, True, np.where(v == 1.0, np.floor(u / w) % 2 == 0, False))
    np.testing.assert_array_equal(points_in_loops(np.column_stack([u, v]), domain.loops), expect)


def test_no_points_and_empty_loops():
    assert points_in_loops(np.zeros((0, 2)), (regular_polygon((0, 0), 1, 8),)).shape == (0,)
    assert not points_in_loops(np.zeros((3, 2)), ()).any()
