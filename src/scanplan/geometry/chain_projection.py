"""Closest points of ordered point chains (trim polylines) on surfaces, by continuation.

The points of a discretized boundary curve follow one another along the curve, so
each lies near its neighbours' closest points.  Instead of starting every point
from the three nearest samples of a dense grid (what
:func:`scanplan.geometry.projection.closest_points_on_surfaces` does, at the cost
of a grid of up to 257 x 257 samples and a k-d tree per surface), every
``stride``-th point of a chain (an anchor, the last point included) starts from
its three nearest samples of the coarse grid alone (33 lines plus the knots per
direction), and every other point starts once, from the result of the nearer (in
model space) of its two neighbouring anchors.  The Newton iteration itself is the
one of :mod:`scanplan.geometry.projection` (The NURBS Book, section 6.1).

A result is kept where the point lies within ``accept_distance`` of the surface point
found: a local minimum that close is the closest point up to ``2 accept_distance`` in
model space for any surface that does not pass twice within that distance of the
point.  The other points (off the surface, or where the iteration went astray)
are projected again by the multi-start search of
:func:`~scanplan.geometry.projection.closest_points_on_surfaces`.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsSurface, surface_grid_derivatives
from scanplan.geometry.surface_sets import SurfaceSet
from scanplan.geometry.projection import (
    _SEEDS,
    _TREE,
    _affine_patch,
    _box,
    _c0_edges,
    _finish,
    _net_size,
    _newton_terms,
    _norms,
    _project_cells,
    _query_points,
    _solver_options,
    _start_lines,
    closest_point_on_surface,
    closest_points_on_surfaces,
)

__all__ = ["closest_points_along_chains"]


def _coarse_grid(surface: NurbsSurface, lo: np.ndarray, hi: np.ndarray, reach: float):
    """The coarse grid ``(gu, gv, samples (n_u, n_v, 3))`` over the box, and whether the
    surface meets itself across the box (its first and last grid lines within ``reach``).

    The grid is the 33 even lines per direction plus the knots inside the box
    (:func:`scanplan.geometry.projection._start_lines`).
    """
    gu = _start_lines(surface.knots_u, lo[0], hi[0], 33)
    gv = _start_lines(surface.knots_v, lo[1], hi[1], 33)
    samples = surface_grid_derivatives(surface, gu, gv, 0)[:, :, 0, 0]
    if not np.all(np.isfinite(samples)):
        raise GeometryError("closest_points_along_chains: the surface overflows (non-finite sample points)")
    closed = bool(
        _norms(samples[0] - samples[-1], 1).max() <= reach or _norms(samples[:, 0] - samples[:, -1], 1).max() <= reach
    )
    return gu, gv, samples, closed


def _coarse_seeds(gu: np.ndarray, gv: np.ndarray, samples: np.ndarray, pts: np.ndarray) -> tuple[np.ndarray, int]:
    """Start parameters ``(m k, 2)``: per point its ``k`` nearest samples of the coarse grid."""
    from scipy.spatial import cKDTree

    samples = samples.reshape(-1, 3)
    k = min(_SEEDS, samples.shape[0])
    _, near = cKDTree(samples, **_TREE).query(pts, k=k)
    near = np.asarray(near).reshape(pts.shape[0], k)
    if np.any(near >= samples.shape[0]):
        raise GeometryError("closest_points_along_chains: distances overflow (coordinates too large)")
    return np.stack([gu[near // gv.size], gv[near % gv.size]], axis=-1).reshape(-1, 2), k


def _anchors(m: int, stride: int) -> np.ndarray:
    """Indices ``0, stride, 2 stride, ..., m - 1`` of a chain of ``m`` points."""
    return np.unique(np.r_[np.arange(0, m, stride), m - 1])


def _neighbour_seeds(pts: np.ndarray, anchors: np.ndarray, anchor_uv: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices of the points between anchors and, per point, the uv of its nearer anchor, (r,), (r, 2)."""
    m = pts.shape[0]
    rest = np.setdiff1d(np.arange(m), anchors, assume_unique=True)
    after = np.searchsorted(anchors, rest)  # anchors[after - 1] < rest < anchors[after]
    before = after - 1
    d_before = _norms(pts[rest] - pts[anchors[before]], 1)
    d_after = _norms(pts[rest] - pts[anchors[after]], 1)
    pick = np.where(d_after < d_before, after, before)
    return rest, anchor_uv[pick]


def _newton_batch(members, items, tol, max_iter):
    """Newton iteration of several surfaces' points from given seeds, in one batch.

    ``members`` is a :class:`~scanplan.geometry.surface_sets.SurfaceSet`; ``items`` holds per member ``(points (m, 3), lo, hi, seeds (m k, 2), k)``;
    returns per item ``(uv (m, 2), xyz (m, 3), dist (m,))``, the best of each point's ``k`` starts.
    """
    if sum(pts.shape[0] for pts, _, _, _, _ in items) == 0:
        return [(np.empty((0, 2)), np.empty((0, 3)), np.empty(0)) for _ in items]
    surfaces = members.surfaces
    counts = np.array([pts.shape[0] * k for pts, _, _, _, k in items])
    owner = np.repeat(np.arange(len(items)), counts)
    rep = np.concatenate([np.repeat(pts, k, axis=0) for pts, _, _, _, k in items])
    seeds = np.concatenate([s.reshape(-1, 2) for _, _, _, s, _ in items])
    size = np.repeat(np.array([_net_size(s) for s in surfaces]), counts)
    edges = [
        [_c0_edges(s.knots_u, s.degree_u, lo[0], hi[0]) for s, (_, lo, hi, _, _) in zip(surfaces, items)],
        [_c0_edges(s.knots_v, s.degree_v, lo[1], hi[1]) for s, (_, lo, hi, _, _) in zip(surfaces, items)],
    ]

    def evaluate(uv: np.ndarray, order: int, rows: np.ndarray):
        return _newton_terms(members.derivatives(owner[rows], uv[:, 0], uv[:, 1], order, total=order), order)

    uv = _project_cells(evaluate, rep, seeds, edges, tol, max_iter, size, owner)
    values = members.derivatives(owner, uv[:, 0], uv[:, 1], 0)[:, 0, 0]
    cuts = np.cumsum(counts)[:-1]
    out = []
    for (pts, _, _, _, k), val_i, rep_i, uv_i in zip(items, np.split(values, cuts), np.split(rep, cuts), np.split(uv, cuts)):
        out.append(_finish(val_i, rep_i, uv_i, pts.shape[0], k))
    return out


def closest_points_along_chains(
    surfaces: list[NurbsSurface],
    chains: list[np.ndarray],
    bounds: list[tuple[float, float, float, float] | None] | None = None,
    *,
    accept_distance: float,
    stride: int = 8,
    tol: float = 1e-10,
    max_iter: int = 50,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Closest points of point chains on their surfaces, each chain seeded along itself.

    Parameters
    ----------
    surfaces : list of NurbsSurface
    chains : list of (m_i, 3) float, mm (or any one length unit)
        Per surface, points in chain order (consecutive points close together).
    bounds : list of (u0, u1, v0, v1) or None, optional
        Per surface, the parameter box to stay in.
    accept_distance : float
        Largest distance, in the points' length unit, of a point from its surface point that keeps the
        continuation's result; farther points take the multi-start search.
    stride : int
        Points per anchor (every ``stride``-th point starts from the coarse grid).
    tol, max_iter
        As in :func:`scanplan.geometry.projection.closest_point_on_surface`.

    Returns
    -------
    list of (uv (m_i, 2), xyz (m_i, 3) mm, dist (m_i,) mm)
        Every point within ``accept_distance`` of its ``xyz``, or the result of
        :func:`~scanplan.geometry.projection.closest_points_on_surfaces`.
    """
    n = len(surfaces)
    bounds = [None] * n if bounds is None else list(bounds)
    if len(chains) != n or len(bounds) != n:
        raise GeometryError(
            f"closest_points_along_chains: expected one chain and one box per surface ({n}), "
            f"got {len(chains)} and {len(bounds)}"
        )
    if not (np.isfinite(accept_distance) and accept_distance > 0) or int(stride) != stride or stride < 1:
        raise GeometryError(
            f"closest_points_along_chains: expected accept_distance > 0 and an integer stride >= 1, got {accept_distance}, {stride}"
        )
    tol, max_iter = _solver_options(tol, max_iter, "closest_points_along_chains")
    results: list = [None] * n
    work = []  # (index, points, lo, hi, anchors, coarse grid)
    whole = []  # indices of the closed surfaces: the multi-start search for all their points
    for i, (surface, pts_i, box) in enumerate(zip(surfaces, chains, bounds)):
        pts = _query_points(pts_i, 3, "closest_points_along_chains")
        lo, hi = _box(surface.domain, box, "closest_points_along_chains")
        if pts.shape[0] == 0 or _affine_patch(surface) is not None:
            results[i] = closest_point_on_surface(surface, pts, bounds=box, tol=tol, max_iter=max_iter)
            continue
        gu, gv, samples, closed = _coarse_grid(surface, lo, hi, accept_distance)
        if closed:
            whole.append(i)
            continue
        work.append((i, pts, lo, hi, _anchors(pts.shape[0], int(stride)), (gu, gv, samples)))
    if whole:
        for i, result in zip(
            whole,
            closest_points_on_surfaces(
                [surfaces[i] for i in whole], [chains[i] for i in whole], [bounds[i] for i in whole],
                tol=tol, max_iter=max_iter,
            ),
        ):
            results[i] = result
    if not work:
        return results
    members = SurfaceSet(tuple(surfaces[w[0]] for w in work))
    first = []
    for _, pts, lo, hi, anchors, grid in work:
        seeds, k = _coarse_seeds(*grid, pts[anchors])
        first.append((pts[anchors], lo, hi, seeds, k))
    anchor_results = _newton_batch(members, first, tol, max_iter)
    second, between = [], []
    for (_, pts, lo, hi, anchors, _), (anchor_uv, _, _) in zip(work, anchor_results):
        rest, seeds = _neighbour_seeds(pts, anchors, anchor_uv)
        between.append(rest)
        second.append((pts[rest], lo, hi, seeds, 1))
    rest_results = _newton_batch(members, second, tol, max_iter)
    redo = []
    assembled = []
    for (i, pts, _, _, anchors, _), (a_uv, a_xyz, a_dist), rest, (r_uv, r_xyz, r_dist) in zip(
        work, anchor_results, between, rest_results
    ):
        uv, xyz, dist = np.empty((pts.shape[0], 2)), np.empty((pts.shape[0], 3)), np.empty(pts.shape[0])
        uv[anchors], xyz[anchors], dist[anchors] = a_uv, a_xyz, a_dist
        uv[rest], xyz[rest], dist[rest] = r_uv, r_xyz, r_dist
        results[i] = (uv, xyz, dist)
        assembled.append((uv, xyz, dist))
    on_seam = _on_seams(members, [(lo, hi) for _, _, lo, hi, _, _ in work], assembled, accept_distance)
    for (i, pts, _, _, _, _), (_, _, dist), seam in zip(work, assembled, on_seam):
        far = np.flatnonzero(~(dist <= accept_distance) | seam)
        if far.size:
            redo.append((i, pts[far], far))
    if redo:
        again = closest_points_on_surfaces(
            [surfaces[i] for i, _, _ in redo], [pts for _, pts, _ in redo], [bounds[i] for i, _, _ in redo],
            tol=tol, max_iter=max_iter,
        )
        for (i, _, far), (uv_far, xyz_far, dist_far) in zip(redo, again):
            uv, xyz, dist = results[i]
            uv[far], xyz[far], dist[far] = uv_far, xyz_far, dist_far
    return results


def _on_seams(members: SurfaceSet, boxes: list, results: list, reach: float) -> list[np.ndarray]:
    """Per member, (m,) bool: the points found on (within 1e-6 of the box from) a box side
    whose opposite side meets them.

    A closed surface (cylinder, revolution) has its seam on both sides of the box:
    a point there has two parameters, and which one it gets is left to the
    multi-start search, as for the points of the chain away from it.  A point
    counts as on a seam where the surface point at the opposite side (the other
    parameter kept) lies within ``reach`` of the one found.
    """
    owner, uv_other, xyz_found, where = [], [], [], []
    for j, ((lo, hi), (uv, xyz, _)) in enumerate(zip(boxes, results)):
        for a in (0, 1):
            slack = 1e-6 * (hi[a] - lo[a])  # Newton may stop a hair inside the side
            at_lo, at_hi = uv[:, a] <= lo[a] + slack, uv[:, a] >= hi[a] - slack
            rows = np.flatnonzero(at_lo | at_hi)
            if rows.size == 0:
                continue
            other = uv[rows].copy()
            other[:, a] = np.where(at_lo[rows], hi[a], lo[a])
            owner.append(np.full(rows.size, j))
            uv_other.append(other)
            xyz_found.append(xyz[rows])
            where.append((j, rows))
    flags = [np.zeros(uv.shape[0], dtype=bool) for uv, _, _ in results]
    if not owner:
        return flags
    uv_other = np.concatenate(uv_other)
    opposite = members.derivatives(np.concatenate(owner), uv_other[:, 0], uv_other[:, 1], 0)[:, 0, 0]
    near = _norms(opposite - np.concatenate(xyz_found), 1) <= reach
    start = 0
    for j, rows in where:
        flags[j][rows] |= near[start : start + rows.size]
        start += rows.size
    return flags
