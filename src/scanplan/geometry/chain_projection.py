"""Closest points of ordered point chains (trim polylines) on surfaces, by continuation.

The points of a discretized boundary curve follow one another along the curve, so
each lies near its neighbours' closest points.  Instead of starting every point
from the three nearest samples of a dense grid (what
:func:`scanplan.geometry.projection.closest_points_on_surfaces` does, at the cost
of a grid of up to 257 x 257 samples and a k-d tree per surface), every
``stride``-th point of a chain (an anchor, the last point included) starts from
its nearest sample of a coarse grid alone (8 lines per control point, at most 33,
plus the knots per direction; the second and third nearest too where that start
ends farther than ``accept_distance``), and every other point starts once, from
the surface's first-order inverse at the result of the nearer (in model space) of
its two neighbouring anchors.  The iteration itself is the one of
:mod:`scanplan.geometry.projection` (The NURBS Book, section 6.1) in its
Gauss-Newton form (first derivatives only), which converges as Newton's does for
points on the surface, the only ones kept.

A result is kept where the point lies within ``accept_distance`` of the surface
point found.  The closest point lies no farther from the query point, so the two
surface points are at most ``2 accept_distance`` apart in model space, whatever
the surface.  The other points (off the surface, or where the iteration went
astray) try once more from their own three nearest coarse-grid samples, and those
still farther are projected again by the multi-start search of
:func:`~scanplan.geometry.projection.closest_points_on_surfaces`.

On a closed surface (cylinder, surface of revolution) a point on the seam has two
parameters.  Each run of chain points on a seam takes the side of the chain next
to it (:func:`_continue_across_seams`), so that a trim polyline does not jump
across the seam; a run with no off-seam neighbour, or neighbours on both sides,
takes the multi-start search.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsSurface, surface_grid_derivatives
from scanplan.geometry.surface_sets import SurfaceSet
from scanplan.geometry.projection import (
    _JAC_K,
    _JAC_L,
    _SEEDS,
    _TINY,
    _TREE,
    _affine_patch,
    _box,
    _c0_edges,
    _closest_on_patches,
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
    """The coarse grid ``(gu, gv, samples (n_u, n_v, 3))`` over the box, and per parameter
    whether the surface meets itself across the box (its first and last grid lines within
    ``reach``), (2,) bool.

    The grid is 8 even lines per control point (at most 33) per direction plus the knots inside the box
    (:func:`scanplan.geometry.projection._start_lines`).
    """
    n_u, n_v = surface.weights.shape
    gu = _start_lines(surface.knots_u, lo[0], hi[0], min(33, 8 * n_u + 1))
    gv = _start_lines(surface.knots_v, lo[1], hi[1], min(33, 8 * n_v + 1))
    samples = surface_grid_derivatives(surface, gu, gv, 0)[:, :, 0, 0]
    if not np.all(np.isfinite(samples)):
        raise GeometryError("closest_points_along_chains: the surface overflows (non-finite sample points)")
    closed = np.array(
        [_norms(samples[0] - samples[-1], 1).max() <= reach, _norms(samples[:, 0] - samples[:, -1], 1).max() <= reach]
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
    anchors = np.arange(0, m, stride)
    return anchors if anchors[-1] == m - 1 else np.append(anchors, m - 1)


def _neighbour_seeds(
    members: SurfaceSet, work: list, anchor_results: list, periodic: list
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per item of ``work``, the indices of the points between anchors and their start parameters, (r,), (r, 2).

    A point starts from the surface's first-order inverse at the nearer (in model
    space) of its two anchors: ``uv_a + (J^T J)^-1 J^T (P - S(uv_a))`` with ``J``
    the tangents there (a Gauss-Newton step taken with the anchor's derivatives),
    clipped to the box.  Its error is of second order in the distance to the
    anchor, whichever way the chain turns between anchors.  In a parameter in
    which the surface closes on itself (``periodic``, per item (2,) bool) a start
    past one side of the box is carried round to the other, so that the chain
    continues across the seam.
    """
    sizes = np.array([item[1].shape[0] for item in work])
    offset = np.cumsum(sizes) - sizes
    pts = np.concatenate([item[1] for item in work])
    anchors = np.concatenate([item[4] + o for item, o in zip(work, offset)])  # every chain's first and last point
    anchor_uv = np.concatenate([uv for uv, _, _ in anchor_results])
    anchor_xyz = np.concatenate([xyz for _, xyz, _ in anchor_results])
    between = np.ones(pts.shape[0], dtype=bool)
    between[anchors] = False
    rest = np.flatnonzero(between)
    after = np.searchsorted(anchors, rest)  # anchors[after - 1] < rest < anchors[after], in the same chain
    before = after - 1
    d_before = _norms(pts[rest] - pts[anchors[before]], 1)
    d_after = _norms(pts[rest] - pts[anchors[after]], 1)
    pick = np.where(d_after < d_before, after, before)
    owner = np.repeat(np.arange(len(work)), sizes)[rest]
    uv_a, delta = anchor_uv[pick], pts[rest] - anchor_xyz[pick]
    jac = members.derivatives(owner, uv_a[:, 0], uv_a[:, 1], 1, total=1)[:, _JAC_K, _JAC_L]
    gauss = np.einsum("mid,mjd->mij", jac, jac)
    rhs = np.einsum("mid,md->mi", jac, delta)
    # a small shift keeps the normal equations solvable where a tangent vanishes (poles)
    shift = 1e-12 * np.trace(gauss, axis1=1, axis2=2) + _TINY
    a, b, c = gauss[:, 0, 0] + shift, gauss[:, 0, 1], gauss[:, 1, 1] + shift
    det = a * c - b * b
    seeds = uv_a + np.stack([c * rhs[:, 0] - b * rhs[:, 1], a * rhs[:, 1] - b * rhs[:, 0]], axis=1) / det[:, None]
    lo = np.stack([item[2] for item in work])[owner]
    hi = np.stack([item[3] for item in work])[owner]
    closed = np.stack(periodic)[owner]
    width = np.where(closed, hi - lo, 1.0)
    seeds = np.clip(np.where(closed, lo + np.mod(seeds - lo, width), seeds), lo, hi)
    cuts = np.cumsum(np.bincount(owner, minlength=len(work)))[:-1]
    return list(zip(np.split(rest - offset[owner], cuts), np.split(seeds, cuts)))


def _anchor_batch(
    members: SurfaceSet, work: list, edges: list, sizes: np.ndarray, reach: float, tol: float, max_iter: int
) -> list:
    """Per item of ``work``, ``(uv, xyz, dist)`` of its anchors, each from its coarse-grid samples.

    An anchor starts from its nearest sample; where that result lies farther than
    ``reach`` from the anchor, the anchor also starts from its second and third
    nearest samples and keeps the best of the three results.
    """
    seeds = [_coarse_seeds(*grid, pts[anchors]) for _, pts, _, _, anchors, grid in work]
    first = _newton_batch(
        members,
        [
            (pts[anchors], lo, hi, s.reshape(-1, k, 2)[:, 0], 1)
            for (_, pts, lo, hi, anchors, _), (s, k) in zip(work, seeds)
        ],
        edges, sizes, tol, max_iter,
    )
    astray = [
        np.flatnonzero(~(dist <= reach)) if k > 1 else np.empty(0, dtype=int) for (_, _, dist), (_, k) in zip(first, seeds)
    ]
    if not any(a.size for a in astray):
        return first
    more = _newton_batch(
        members,
        [
            (pts[anchors[a]], lo, hi, s.reshape(-1, k, 2)[a, 1:].reshape(-1, 2), k - 1)
            for (_, pts, lo, hi, anchors, _), (s, k), a in zip(work, seeds, astray)
        ],
        edges, sizes, tol, max_iter,
    )
    for (uv, xyz, dist), a, (uv_m, xyz_m, dist_m) in zip(first, astray, more):
        better = dist_m < dist[a]
        uv[a[better]], xyz[a[better]], dist[a[better]] = uv_m[better], xyz_m[better], dist_m[better]
    return first


def _smooth_knots(knots: np.ndarray, degree: int, pw: np.ndarray, values: np.ndarray, tol: float) -> np.ndarray:
    """Which of the inner knot ``values`` (C0 knots) the surface is C1 across after all, (len(values),) bool.

    ``pw`` (n, k, 4) are the homogeneous control points, the first index along
    ``knots``; only knots of multiplicity exactly ``degree`` can be smooth.  At such
    a knot ``u*`` the surface interpolates the net's row ``r``
    (points ``S_j``, weights ``w_j``), and its homogeneous first derivatives there
    are, from the left and from the right (The NURBS Book, section 3.3),
    ``D_L = p (Pw_r - Pw_r-1) / (u* - u_prev)`` and ``D_R = p (Pw_r+1 - Pw_r) / (u_next - u*)``,
    those of the rows' curves ``c'_j = (D_xyz - D_w S_j) / w_j``.  Anywhere on the
    knot line the rational derivative ``(A' - w' S) / w`` then jumps by at most
    ``(max_j w_j |c'_R,j - c'_L,j| + max_j |dw_j - lambda w_j| diam(S_j)) / min_j w_j``,
    with ``dw_j`` the jumps of the weights' derivatives and ``lambda`` their fit to
    ``w_j`` (a rational circle's knots have both terms zero).  A knot is smooth where
    that is at most ``tol`` of the largest ``|c'_L,j|``.
    """
    first = np.searchsorted(knots, values, side="left")
    r = first - 1  # knots[r + 1 : r + p + 1] == u*
    smooth = (np.searchsorted(knots, values, side="right") - first == degree) & (r >= 1) & (r + 1 < pw.shape[0])
    if not smooth.any():
        return smooth
    u, r = values[smooth], r[smooth]
    d_left = degree * (pw[r] - pw[r - 1]) / (u - knots[r])[:, None, None]  # (knots, rows, 4)
    d_right = degree * (pw[r + 1] - pw[r]) / (knots[r + degree + 1] - u)[:, None, None]
    w = pw[r, :, 3]
    points = pw[r, :, :3] / w[..., None]
    c_left = (d_left[..., :3] - d_left[..., 3:] * points) / w[..., None]
    c_right = (d_right[..., :3] - d_right[..., 3:] * points) / w[..., None]
    dw = d_right[..., 3] - d_left[..., 3]
    lam = np.sum(dw * w, axis=1) / np.sum(w * w, axis=1)
    diam = _norms(points.max(axis=1) - points.min(axis=1), 1)
    spread = np.max(np.abs(dw - lam[:, None] * w), axis=1) * diam
    bound = (np.max(w * _norms(c_right - c_left, 2), axis=1) + spread) / w.min(axis=1)
    smooth[smooth] = bound <= tol * _norms(c_left, 2).max(axis=1)
    return smooth


def _member_edges(members: SurfaceSet, boxes: list, tol: float) -> tuple[list, list]:
    """Per parameter, per member: the box's ``[lo, creases..., hi]`` for the iteration, and its
    ``[lo, C0 knots..., hi]`` (:func:`~scanplan.geometry.projection._c0_edges`).

    The creases are the C0 knots less those across which the surface is C1
    (:func:`_smooth_knots`): the iteration crosses these as any other knot.
    """
    knots, creases = [], []
    for axis in (0, 1):
        per_knots, per_creases = [], []
        for s, (lo, hi) in zip(members.surfaces, boxes):
            t, p = (s.knots_u, s.degree_u) if axis == 0 else (s.knots_v, s.degree_v)
            e = _c0_edges(t, p, lo[axis], hi[axis])
            per_knots.append(e)
            if e.size > 2:
                pw = s.homogeneous if axis == 0 else s.homogeneous.transpose(1, 0, 2)
                e = np.concatenate(([e[0]], e[1:-1][~_smooth_knots(t, p, pw, e[1:-1], tol)], [e[-1]]))
            per_creases.append(e)
        knots.append(per_knots)
        creases.append(per_creases)
    return creases, knots


def _newton_batch(members, items, edges, sizes, tol, max_iter):
    """Gauss-Newton iteration of several surfaces' points from given seeds, in one batch.

    ``members`` is a :class:`~scanplan.geometry.surface_sets.SurfaceSet`, ``edges``
    per parameter the members' cell edges (:func:`_member_edges`) and ``sizes`` (n,)
    their control nets' sizes (:func:`~scanplan.geometry.projection._net_size`);
    ``items`` holds per member ``(points (m, 3), lo, hi, seeds (m k, 2), k)``;
    returns per item ``(uv (m, 2), xyz (m, 3), dist (m,))``, the best of each point's
    ``k`` starts (the first of equally near ones).
    """
    if sum(pts.shape[0] for pts, _, _, _, _ in items) == 0:
        return [(np.empty((0, 2)), np.empty((0, 3)), np.empty(0)) for _ in items]
    m = np.array([pts.shape[0] for pts, _, _, _, _ in items])
    k = np.array([k for _, _, _, _, k in items])
    counts = m * k
    owner = np.repeat(np.arange(len(items)), counts)
    rep = np.concatenate([np.repeat(pts, k, axis=0) for pts, _, _, _, k in items])
    seeds = np.concatenate([s.reshape(-1, 2) for _, _, _, s, _ in items])

    def evaluate(uv: np.ndarray, order: int, rows: np.ndarray):
        return _newton_terms(members.derivatives(owner[rows], uv[:, 0], uv[:, 1], order, total=order), order)

    # Gauss-Newton: a result is kept only within accept_distance of the surface, where it
    # converges as Newton does (a zero residual), and it needs no second derivatives
    uv = _project_cells(evaluate, rep, seeds, edges, tol, max_iter, sizes[owner], owner, order=1)
    values = members.derivatives(owner, uv[:, 0], uv[:, 1], 0)[:, 0, 0]
    dist = _norms(values - rep, 1)
    query = np.repeat(np.arange(m.sum()), np.repeat(k, m))  # the point each start belongs to
    best = np.lexsort((dist, query))[np.cumsum(np.repeat(k, m)) - np.repeat(k, m)]
    cuts = np.cumsum(m)[:-1]
    return list(zip(np.split(uv[best], cuts), np.split(values[best], cuts), np.split(dist[best], cuts)))


def closest_points_along_chains(
    surfaces: list[NurbsSurface],
    chains: list[np.ndarray],
    bounds: list[tuple[float, float, float, float] | None] | None = None,
    *,
    accept_distance: float,
    stride: int = 8,
    tol: float = 1e-10,
    max_iter: int = 50,
    seams_by_continuity: bool = True,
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
        Largest distance, in the points' length unit, of a point from its surface
        point that keeps the continuation's result (which is then within twice
        that of the closest point in model space); farther points try again.
    stride : int
        Points per anchor (every ``stride``-th point starts from the coarse grid).
    tol, max_iter
        As in :func:`scanplan.geometry.projection.closest_point_on_surface`.
    seams_by_continuity : bool
        Seam points take the side of their chain (default); otherwise the points of
        closed surfaces all take the multi-start search.

    Returns
    -------
    list of (uv (m_i, 2), xyz (m_i, 3), dist (m_i,))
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
    periodic = []  # per item of work, (2,) bool: the parameters in which the surface closes on itself
    whole = []  # indices of the closed surfaces: the multi-start search for all their points
    flat = []  # (index, flat parallelogram): the exact minimizers
    for i, (surface, pts_i, box) in enumerate(zip(surfaces, chains, bounds)):
        pts = _query_points(pts_i, 3, "closest_points_along_chains")
        lo, hi = _box(surface.domain, box, "closest_points_along_chains")
        if pts.shape[0] == 0:
            results[i] = closest_point_on_surface(surface, pts, bounds=box, tol=tol, max_iter=max_iter)
            continue
        patch = _affine_patch(surface)
        if patch is not None:
            flat.append((i, (surface, pts, lo, hi, patch)))
            continue
        gu, gv, samples, closed = _coarse_grid(surface, lo, hi, accept_distance)
        if closed.any() and not seams_by_continuity:
            whole.append(i)
            continue
        work.append((i, pts, lo, hi, _anchors(pts.shape[0], int(stride)), (gu, gv, samples)))
        periodic.append(closed)
    for (i, _), result in zip(flat, _closest_on_patches([item for _, item in flat])):
        results[i] = result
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
    edges, knot_edges = _member_edges(members, [(lo, hi) for _, _, lo, hi, _, _ in work], tol)
    sizes = np.array([_net_size(s) for s in members.surfaces])
    anchor_results = _anchor_batch(members, work, edges, sizes, accept_distance, tol, max_iter)
    second, between = [], []
    for (_, pts, lo, hi, _, _), (rest, seeds) in zip(work, _neighbour_seeds(members, work, anchor_results, periodic)):
        between.append(rest)
        second.append((pts[rest], lo, hi, seeds, 1))
    rest_results = _newton_batch(members, second, edges, sizes, tol, max_iter)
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
    for j, (_, _, lo, hi, _, _), (uv, _, _) in zip(range(len(work)), work, assembled):
        _snap_to_edges(uv, (knot_edges[0][j], knot_edges[1][j]), lo, hi)
    on_seam = _on_seams(members, [(lo, hi) for _, _, lo, hi, _, _ in work], assembled, accept_distance)
    for (i, pts, lo, hi, _, _), (uv, _, dist), seam in zip(work, assembled, on_seam):
        if seams_by_continuity:
            cyclic = bool(np.linalg.norm(pts[0] - pts[-1]) <= accept_distance)
            seam = _continue_across_seams(uv, seam, lo, hi, cyclic)
        else:
            seam = seam >= 0
        far = np.flatnonzero(~(dist <= accept_distance) | seam)
        redo.append((i, pts[far], far))
    if not any(far.size for _, _, far in redo):
        return results
    # second try: the points astray from their own three nearest samples of the coarse grid
    none = (np.empty((0, 2)), 1)
    retry = _newton_batch(
        members,
        [(p, lo, hi, *(_coarse_seeds(*grid, p) if p.shape[0] else none)) for (_, p, _), (_, _, lo, hi, _, grid) in zip(redo, work)],
        edges, sizes, tol, max_iter,
    )
    retry_seam = _on_seams(members, [(lo, hi) for _, _, lo, hi, _, _ in work], retry, accept_distance)
    kept = []
    for (i, p, far), (uv_far, xyz_far, dist_far), seam in zip(redo, retry, retry_seam):
        good = (dist_far <= accept_distance) & (seam < 0)  # a seam point without its chain: the multi-start search
        uv, xyz, dist = results[i]
        uv[far[good]], xyz[far[good]], dist[far[good]] = uv_far[good], xyz_far[good], dist_far[good]
        if not good.all():
            kept.append((i, p[~good], far[~good]))
    redo = kept
    if redo:
        again = closest_points_on_surfaces(
            [surfaces[i] for i, _, _ in redo], [pts for _, pts, _ in redo], [bounds[i] for i, _, _ in redo],
            tol=tol, max_iter=max_iter,
        )
        for (i, _, far), (uv_far, xyz_far, dist_far) in zip(redo, again):
            uv, xyz, dist = results[i]
            uv[far], xyz[far], dist[far] = uv_far, xyz_far, dist_far
    return results


def _snap_to_edges(uv: np.ndarray, edges: tuple[np.ndarray, np.ndarray], lo: np.ndarray, hi: np.ndarray) -> None:
    """Put parameters within ``1e-9`` of the box width from a C0 knot or a box side on it, in place.

    ``edges`` are the box's ``[lo, C0 knots..., hi]`` per parameter.

    The multi-start search finds a point on a knot line exactly there (its seeds
    include the knots); a start from a neighbour stops within the Newton
    tolerance instead, and a face whose trim box then ends a hair past a knot
    gets a sliver span.  The move is at most ``1e-9`` of the box in parameters
    (the surface points and distances returned are those before it).
    """
    for a, e in enumerate(edges):
        nearest = np.clip(np.searchsorted(e, uv[:, a]), 1, e.size - 1)
        below, above = e[nearest - 1], e[nearest]
        pick = np.where(uv[:, a] - below < above - uv[:, a], below, above)
        close = np.abs(uv[:, a] - pick) <= 1e-9 * (hi[a] - lo[a])
        uv[close, a] = pick[close]


def _on_seams(members: SurfaceSet, boxes: list, results: list, reach: float) -> list[np.ndarray]:
    """Per member, (m,) int8: the parameter (0, 1; 2 for both; -1 for none) of the box sides
    that the points were found on (within 1e-6 of the box) and whose opposite side meets them.

    A closed surface (cylinder, revolution) has its seam on both sides of the box:
    a point there has two parameters, and which one it gets is left to the
    multi-start search, as for the points of the chain away from it.  A point
    counts as on a seam where the surface point at the opposite side (the other
    parameter kept) lies within ``reach`` of the one found.
    """
    owner, uv_other, xyz_found, where, axes = [], [], [], [], []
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
            axes.append(a)
    flags = [np.full(uv.shape[0], -1, dtype=np.int8) for uv, _, _ in results]
    if not owner:
        return flags
    uv_other = np.concatenate(uv_other)
    opposite = members.derivatives(np.concatenate(owner), uv_other[:, 0], uv_other[:, 1], 0)[:, 0, 0]
    near = _norms(opposite - np.concatenate(xyz_found), 1) <= reach
    start = 0
    for (j, rows), a in zip(where, axes):
        hit = rows[near[start : start + rows.size]]
        flags[j][hit] = np.where(flags[j][hit] >= 0, 2, a)
        start += rows.size
    return flags


def _continue_across_seams(uv: np.ndarray, seam: np.ndarray, lo: np.ndarray, hi: np.ndarray, cyclic: bool) -> np.ndarray:
    """Seam points given the side of the chain next to them; returns (m,) bool, those left open.

    ``seam`` (m,) int8 is -1 off the seam, else the closed parameter (0 or 1; 2 on
    both).  Per closed parameter, each run of consecutive points on its seam takes
    the side (``lo`` or ``hi``) nearer to the off-seam points just before and just
    after the run in the chain (``cyclic``: the chain closes on itself), so that
    the polyline does not jump across the seam; a run with no off-seam neighbour,
    or neighbours on different sides, stays open (for the multi-start search).
    Sets ``uv`` in place.
    """
    m = seam.size
    open_ = np.zeros(m, dtype=bool)
    for axis in (0, 1):
        on = (seam == axis) | (seam == 2)
        if not on.any():
            continue
        if on.all():
            open_ |= on
            continue
        # a cyclic chain is rotated to start off the seam, so that no run wraps around
        shift = int(np.flatnonzero(~on)[0]) if cyclic else 0
        order = np.roll(np.arange(m), -shift)
        mask = on[order]
        edges = np.diff(np.r_[0, mask.astype(np.int8), 0])
        for a, b in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):  # runs [a, b) of order
            neighbours = [order[k % m] for k in (a - 1, b) if cyclic or 0 <= k < m]
            sides = {bool(uv[k, axis] - lo[axis] < hi[axis] - uv[k, axis]) for k in neighbours}
            run = order[a:b]
            if len(sides) != 1:
                open_[run] = True
            else:
                uv[run, axis] = lo[axis] if sides.pop() else hi[axis]
    return open_