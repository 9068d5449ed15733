"""Closest points on NURBS curves and surfaces (The NURBS Book, section 6.1).

A safeguarded Newton iteration on the distance function: Gauss-Newton steps where
the Hessian is not positive definite, Armijo backtracking, projection onto the
parameter box, and explicit crossing of creases (C0 knot lines).  Without start
parameters every query point starts from its three nearest samples of a dense
sampling and keeps the best result.  Evaluation comes from
:mod:`scanplan.geometry.nurbs`.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import (
    NurbsCurve,
    NurbsSurface,
    _curve_ders,
    _surface_ders,
    curve_points,
    surface_grid_derivatives,
)

__all__ = ["closest_point_on_surface", "closest_points_on_surfaces", "closest_point_on_curve"]

_SEEDS = 3  # best grid samples each projection starts from
#: k-d tree of the seed samples: built once per call for a few queries, so built the quick way
#: (sliding midpoint, plain nodes, larger leaves); it finds the same nearest distances, though
#: samples equally near a query point may come in another order
_TREE = {"balanced_tree": False, "compact_nodes": False, "leafsize": 64}
_TINY = np.finfo(float).tiny
# derivative orders (k, l) of the gradient and the Hessian of S in a (m, K + 1, L + 1, 3) table
_JAC_K, _JAC_L = np.array([1, 0]), np.array([0, 1])
_HES_K, _HES_L = np.array([[2, 1], [1, 0]]), np.array([[0, 1], [1, 2]])
_EPS = np.finfo(float).eps


def _norms(x: np.ndarray, axis: int) -> np.ndarray:
    """Euclidean lengths along ``axis``: what ``np.linalg.norm(x, axis=axis)`` computes, without its dispatch."""
    return np.sqrt(np.add.reduce(x * x, axis=axis))


def _query_points(points: np.ndarray, dim: int, what: str) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 1 and pts.size == dim:
        pts = pts[None]
    if pts.ndim != 2 or pts.shape[1] != dim or not np.all(np.isfinite(pts)):
        raise GeometryError(f"{what}: expected finite points of shape (m, {dim}), got {pts.shape}")
    return pts


def _solver_options(tol: float, max_iter: int, what: str) -> tuple[float, int]:
    if not (np.isfinite(tol) and 0.0 < tol < 1.0) or int(max_iter) != max_iter or max_iter < 1:
        raise GeometryError(
            f"{what}: expected 0 < tol < 1 and an integer max_iter >= 1, got {tol}, {max_iter}"
        )
    return float(tol), int(max_iter)


def _box(
    domain: tuple[float, ...], bounds: tuple[float, ...] | None, what: str
) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper parameter corners: ``bounds`` intersected with ``domain``."""
    dom = np.asarray(domain, dtype=float).reshape(-1, 2)
    if bounds is None:
        return dom[:, 0].copy(), dom[:, 1].copy()
    box = np.asarray(bounds, dtype=float)
    if box.shape != (dom.size,) or not np.all(np.isfinite(box)):
        raise GeometryError(f"{what}: expected {dom.size} finite bounds {tuple(domain)}-like, got {bounds}")
    box = box.reshape(-1, 2)
    lo, hi = np.maximum(box[:, 0], dom[:, 0]), np.minimum(box[:, 1], dom[:, 1])
    if np.any(lo > hi):
        raise GeometryError(f"{what}: bounds {tuple(bounds)} do not meet the domain {tuple(domain)}")
    return lo, hi


def _newton_step(hess: np.ndarray, gauss: np.ndarray, g: np.ndarray, fixed: np.ndarray) -> np.ndarray:
    """Step ``-H^-1 g`` on the free variables (d = 1 or 2, closed form).

    ``hess`` and ``gauss`` (m, d, d) are the full and the Gauss-Newton matrices,
    ``g`` (m, d) the gradient and ``fixed`` (m, d) the variables held on a bound.
    Where the full matrix is not positive definite (far from the surface, on the
    concave side) the Gauss-Newton matrix is used instead; a small shift keeps it
    invertible on degenerate edges.
    """
    trace = np.trace(gauss, axis1=1, axis2=2) + _TINY
    free = ~fixed
    g = np.where(free, g, 0.0)
    if hess.shape[1] == 1:
        a = hess[:, 0, 0]
        a = np.where(a > 1e-8 * trace, a, gauss[:, 0, 0] + 1e-6 * trace)
        return -g / a[:, None]

    def pick(mat: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a = np.where(free[:, 0], mat[:, 0, 0], trace)
        b = np.where(free[:, 0] & free[:, 1], mat[:, 0, 1], 0.0)
        c = np.where(free[:, 1], mat[:, 1, 1], trace)
        return a, b, c

    a, b, c = pick(hess)
    lam = 0.5 * (a + c) - np.hypot(0.5 * (a - c), b)  # smallest eigenvalue
    ga, gb, gc = pick(gauss)
    indefinite = lam <= 1e-8 * trace
    a = np.where(indefinite, ga + 1e-6 * trace, a)
    b = np.where(indefinite, gb, b)
    c = np.where(indefinite, gc + 1e-6 * trace, c)
    det = a * c - b * b
    return -np.stack([c * g[:, 0] - b * g[:, 1], a * g[:, 1] - b * g[:, 0]], axis=1) / det[:, None]


def _newton_project(evaluate, pts, x, lo, hi, tol, max_iter, size, order=2):
    """Projected, damped Newton iteration for ``min |F(x) - P|^2 / 2`` on boxes (eq. 6.6-6.8).

    ``evaluate(x, 2, rows)`` gives ``(F (m, dim), F' (m, d, dim), F'' (m, d, d, dim))`` and
    ``evaluate(x, 0, rows)`` gives ``F`` (``rows`` the indices of ``x``'s points among
    ``pts``); ``lo`` and ``hi`` (m, d) are one box per point and ``size`` a scalar or
    one per point.  With ``order`` 1 the iteration is Gauss-Newton's, on
    ``evaluate(x, 1, rows)``, which gives ``(F, F')``: as fast as Newton's near a
    zero residual (points on the surface), without second derivatives.
    Where the full Hessian is not positive definite the Gauss-Newton matrix takes
    its place, variables held on a bound by the gradient are frozen, and every step
    is backtracked until it satisfies the Armijo condition.  Stops on the zero-cosine
    test (|F'.r| <= tol |F'| |r|), on a coincident point (|r| <= tol size), on a
    Newton step shorter than ``tol size`` in model space, or when no step decreases.
    A coincident point takes its Newton step unchecked where that is also shorter
    than ``tol size``: it then lies at the foot itself to second order, wherever the
    iteration started.

    The full step of the line search is tried with the derivatives, which the next
    iteration then takes over where that step is accepted (one evaluation per
    iteration instead of two).
    """
    x = np.clip(x, lo, hi)
    todo = np.arange(x.shape[0])
    # derivatives at x of the rows whose last accepted step was a full one: F, F' (and F'')
    buf = None
    known = np.zeros(x.shape[0], dtype=bool)
    for _ in range(max_iter):
        if todo.size == 0:
            break
        xi, target, low, high = x[todo], pts[todo], lo[todo], hi[todo]
        if buf is None:
            terms = evaluate(xi, order, todo)
            buf = [np.empty((x.shape[0],) + t.shape[1:]) for t in terms]
        else:
            need = ~known[todo]
            if need.any():
                rows_need = todo[need]
                for t, b in zip(evaluate(xi[need], order, rows_need), buf):
                    b[rows_need] = t
            terms = [b[todo] for b in buf]
        known[todo] = False
        val, jac = terms[0], terms[1]
        scale = size[todo] if isinstance(size, np.ndarray) else size
        r = val - target
        g = np.einsum("mid,md->mi", jac, r)
        gauss = np.einsum("mid,mjd->mij", jac, jac)
        hess = gauss + np.einsum("mijd,md->mij", terms[2], r) if order == 2 else gauss
        fixed = ((xi <= low) & (g > 0)) | ((xi >= high) & (g < 0))
        r_len = _norms(r, 1)
        cosine = np.abs(g) / (_norms(jac, 2) * r_len[:, None] + _TINY)
        coincident = r_len <= tol * scale
        done = coincident | np.all((cosine <= tol) | fixed, axis=1)
        step = _newton_step(hess, gauss, g, fixed)
        over = np.abs(step) > high - low  # shorten to at most the box, keeping the direction
        step *= np.min(np.where(over, (high - low) / np.where(over, np.abs(step), 1.0), 1.0), axis=1)[:, None]
        short = _norms(np.einsum("mid,mi->md", jac, step), 1) <= tol * scale
        f0 = 0.5 * r_len**2
        # values below the rounding error of f are no evidence against a step
        magnitude = _norms(val, 1) + _norms(target, 1)
        slack = 8.0 * _EPS * r_len * magnitude
        new = xi.copy()
        # a coincident point takes its last step unchecked, where that is as short as the distance test
        last = np.flatnonzero(coincident & short)
        new[last] = np.clip(xi[last] + step[last], low[last], high[last])
        rows = np.flatnonzero(~done)
        alpha = 1.0
        for halving in range(30):
            if rows.size == 0:
                break
            cand = np.clip(xi[rows] + alpha * step[rows], low[rows], high[rows])
            if halving == 0:
                c_terms = evaluate(cand, order, todo[rows])
                c_val = c_terms[0]
            else:
                c_val = evaluate(cand, 0, todo[rows])
            fc = 0.5 * np.sum((c_val - target[rows]) ** 2, axis=1)
            decrease = np.minimum(np.sum(g[rows] * (cand - xi[rows]), axis=1), 0.0)
            ok = fc <= f0[rows] + 1e-4 * decrease + slack[rows]
            new[rows[ok]] = cand[ok]
            if halving == 0:
                kept = todo[rows[ok]]
                for t, b in zip(c_terms, buf):
                    b[kept] = t[ok]
                known[kept] = True
            rows = rows[~ok]
            alpha *= 0.5
        done[rows] = True  # no decrease along the Newton direction
        done |= short
        x[todo] = new
        todo = todo[~done]
    return x


def _c0_edges(knots: np.ndarray, degree: int, lo: float, hi: float) -> np.ndarray:
    """``[lo, creases..., hi]``: knots of multiplicity >= degree (C0 or worse) inside (lo, hi).

    Knots less than ``1e-12 (hi - lo)`` apart count as one knot (their multiplicities
    added; rounding noise in files, such as ``-5e-16`` next to ``0``), and creases
    that close to ``lo`` or ``hi`` are left out: a cell of that width would hold
    the iteration of a point in it to steps no longer than the cell.
    """
    values, counts = np.unique(knots, return_counts=True)
    eps = 1e-12 * (hi - lo)
    gaps = np.diff(values)
    if gaps.size and gaps.min() <= eps:
        cluster = np.r_[0, np.cumsum(gaps > eps)]
        last = np.r_[np.flatnonzero(np.diff(cluster)), values.size - 1]  # each cluster's largest knot
        values, counts = values[last], np.add.reduceat(counts, np.r_[0, last[:-1] + 1])
    inner = values[(counts >= degree) & (values > lo + eps) & (values < hi - eps)]
    return np.concatenate(([lo], inner, [hi]))


def _project_cells(evaluate, pts, seeds, edges, tol, max_iter, size, owner=None, order=2):
    """Newton projection cell by cell, the cells being split by C0 knot lines (creases).

    Inside a cell the surface (curve) is smooth, so a crease is handled as a bound of
    the box; a cell's upper bound sits one ulp below its crease, which makes the
    evaluation there use the left-hand knot span.  A point held on a crease by its
    gradient moves on into the neighbouring cell when the slope there also points
    downhill into it, and its Newton iteration continues in that cell.

    ``edges`` is one array per parameter from :func:`_c0_edges`; or, with ``owner``
    (m,) int, per parameter a list of such arrays, one per owner (the surface of
    each point, see :func:`closest_points_on_surfaces`), ``size`` then one per point.
    Every point is iterated on its own, with the rounds of crease crossing its own
    edges allow; ``order`` is that of :func:`_newton_project` (1: Gauss-Newton).
    Returns (m, d).
    """
    m = seeds.shape[0]
    if owner is None:
        owner = np.zeros(m, dtype=np.intp)
        edges = [[e] for e in edges]
    # per parameter: the owners' edges padded with +inf (never below a parameter), and their counts
    table, count = [], []
    for per_owner in edges:
        t = np.full((len(per_owner), max(e.size for e in per_owner)), np.inf)
        for i, e in enumerate(per_owner):
            t[i, : e.size] = e
        table.append(t)
        count.append(np.array([e.size for e in per_owner]))
    rounds = 2 + 2 * sum(c - 2 for c in count)  # per owner
    limit = rounds[owner]
    x = seeds.copy()
    # searchsorted(e, x, "right") - 1 in each point's own edges
    cell = np.stack(
        [np.clip((t[owner] <= x[:, a, None]).sum(axis=1) - 1, 0, c[owner] - 2) for a, (t, c) in enumerate(zip(table, count))],
        1,
    )

    def box(c: np.ndarray, who: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        low = np.stack([t[who, c[:, a]] for a, t in enumerate(table)], 1)
        top = np.stack([t[who, c[:, a] + 1] for a, t in enumerate(table)], 1)
        last = np.stack([c[:, a] == n[who] - 2 for a, n in enumerate(count)], 1)
        return low, np.where(last, top, np.nextafter(top, -np.inf))

    active = np.arange(m)
    for r in range(int(rounds.max())):
        active = active[limit[active] > r]
        if active.size == 0:
            break
        who = owner[active]
        low, high = box(cell[active], who)
        sub_size = size[active] if isinstance(size, np.ndarray) else size
        x[active] = _newton_project(
            lambda xs, order, rows, _a=active: evaluate(xs, order, _a[rows]),
            pts[active], x[active], low, high, tol, max_iter, sub_size, order,
        )
        xa, moves = x[active], np.zeros(active.size, dtype=bool)
        for a, (t, n) in enumerate(zip(table, count)):
            c = cell[active, a]
            last_cell = n[who] - 2
            # only points held on an inner cell bound can cross: the others need no slopes
            on = np.flatnonzero(((xa[:, a] <= low[:, a]) & (c > 0)) | ((xa[:, a] >= high[:, a]) & (c < last_cell)))
            if on.size == 0:
                continue
            rows = active[on]
            xo, co, target = xa[on], c[on], pts[rows]
            val, jac = evaluate(xo, order, rows)[:2]
            g = np.einsum("md,md->m", jac[:, a], val - target)
            down = (xo[:, a] <= low[on, a]) & (co > 0) & (g > 0)
            up = (xo[:, a] >= high[on, a]) & (co < last_cell[on]) & (g < 0)
            other = xo.copy()
            other[down, a] = np.nextafter(t[who[on][down], co[down]], -np.inf)
            other[up, a] = t[who[on][up], co[up] + 1]
            val_o, jac_o = evaluate(other, order, rows)[:2]
            g_o = np.einsum("md,md->m", jac_o[:, a], val_o - target)
            go = (down & (g_o > 0)) | (up & (g_o < 0))
            cell[rows[go], a] += np.where(up[go], 1, -1)
            x[rows[go], a] = other[go, a]
            moves[on[go]] = True
        active = active[moves]
    return x


def _finish(values: np.ndarray, pts: np.ndarray, params: np.ndarray, m: int, k: int):
    """Keep, per query point, the best of its ``k`` projected seeds."""
    dist = np.linalg.norm(values - pts, axis=1).reshape(m, k)
    best = np.argmin(dist, axis=1)
    pick = np.arange(m) * k + best
    return params[pick], values[pick], dist[np.arange(m), best]


def _start_lines(knots: np.ndarray, lo: float, hi: float, count: int) -> np.ndarray:
    """``count`` even parameters on ``[lo, hi]`` plus the knots inside (where kinks can be)."""
    inner = knots[(knots > lo) & (knots < hi)]
    return np.unique(np.concatenate((np.linspace(lo, hi, count), inner)))


def _even_lines(params: np.ndarray, chords: np.ndarray, count: int) -> np.ndarray:
    """Re-space sample parameters so that consecutive samples lie about equally far apart.

    ``chords`` (len(params) - 1,) are model-space distances between consecutive samples;
    each interval is split into ``ceil(chord / spacing)`` pieces with ``spacing`` the
    total length over ``count``, which evens out a non-uniform parametrization.
    """
    if not np.all(np.isfinite(chords)):
        raise GeometryError("closest point: the geometry overflows (non-finite sample points)")
    spacing = max(float(chords.sum()) / count, np.finfo(float).tiny)
    pieces = np.clip(np.ceil(chords / spacing), 1, 64).astype(int)
    start = np.repeat(params[:-1], pieces)
    width = np.repeat(np.diff(params) / pieces, pieces)
    offset = np.arange(pieces.sum()) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    return np.append(start + offset * width, params[-1])


def _affine_patch(surface: NurbsSurface) -> tuple[np.ndarray, np.ndarray] | None:
    """``(c, A)`` with ``S(u, v) = c + A (u, v)`` where the surface is affine, else None.

    Affine: :attr:`NurbsSurface.affine_map` (a flat parallelogram over the
    parameter rectangle, of any degree).  ``A`` is (3, 2), mm per parameter
    unit; a collapsed patch (``A``'s columns parallel) is left to the Newton
    iteration.
    """
    affine = surface.affine_map
    if affine is None:
        return None
    a = np.ascontiguousarray(affine[1:].T)
    (x0, y0, z0), (x1, y1, z1) = a[:, 0], a[:, 1]
    area = np.array([y0 * z1 - z0 * y1, z0 * x1 - x0 * z1, x0 * y1 - y0 * x1])  # the cross product
    if np.sqrt(area @ area) <= 1e-9 * np.sqrt(np.sum(a[:, 0] ** 2) * np.sum(a[:, 1] ** 2)):
        return None
    return affine[0].copy(), a


def _closest_on_affine(c: np.ndarray, a: np.ndarray, pts: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Exact minimizers of ``|c + A x - P|^2`` over the box ``lo <= x <= hi``, (m, 2).

    The objective is a strictly convex quadratic: its minimizer is the solution of
    the normal equations ``A^T A x = A^T (P - c)`` where that lies in the box, and
    otherwise the best of the four edges' minimizers (each a clamped
    one-dimensional least-squares solution).
    """
    d = pts - c
    gram = a.T @ a
    rhs = d @ a  # (m, 2)
    x = np.linalg.solve(gram, rhs.T).T
    inside = np.all((x >= lo) & (x <= hi), axis=1)
    if inside.all():
        return x
    out = x.copy()
    rows = np.flatnonzero(~inside)
    best = np.full(rows.size, np.inf)
    for axis in (0, 1):
        other = 1 - axis
        for fixed in (lo[axis], hi[axis]):
            cand = np.empty((rows.size, 2))
            cand[:, axis] = fixed
            rest = d[rows] - a[:, axis] * fixed
            cand[:, other] = np.clip(rest @ a[:, other] / gram[other, other], lo[other], hi[other])
            res = c + cand @ a.T - pts[rows]
            f = np.einsum("ij,ij->i", res, res)
            better = f < best
            out[rows[better]] = cand[better]
            best = np.where(better, f, best)
    return out


def _closest_on_patches(items: list) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`closest_point_on_surface` of several flat parallelograms, each with its own points.

    ``items`` holds per patch ``(surface, points (m, 3), lo, hi, (c, A))`` with ``(c, A)``
    from :func:`_affine_patch`; the parameters are each patch's exact minimizers
    (:func:`_closest_on_affine`) and the surface points come from one evaluation of
    all patches (:class:`scanplan.geometry.surface_sets.SurfaceSet`, the same
    floating-point operations as the separate call).
    """
    from scanplan.geometry.surface_sets import SurfaceSet

    if not items:
        return []
    uv = [_closest_on_affine(*patch, pts, lo, hi) for _, pts, lo, hi, patch in items]
    counts = [x.shape[0] for x in uv]
    every = np.concatenate(uv)
    owner = np.repeat(np.arange(len(items)), counts)
    xyz = SurfaceSet(tuple(item[0] for item in items)).derivatives(owner, every[:, 0], every[:, 1], 0)[:, 0, 0]
    cuts = np.cumsum(counts)[:-1]
    return [
        (uv_i, xyz_i, _norms(xyz_i - item[1], 1)) for item, uv_i, xyz_i in zip(items, uv, np.split(xyz, cuts))
    ]


def _grid_seeds(surface: NurbsSurface, pts: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, int]:
    """Start parameters ``(m k, 2)``: per point its ``k`` nearest samples of a grid over the box.

    The grid lines are re-spaced so that samples lie about equally far apart in
    model space (:func:`_even_lines`), 16 per control point and direction (33 to 257).
    """
    from scipy.spatial import cKDTree

    m = pts.shape[0]
    n_u, n_v = surface.weights.shape
    count_u, count_v = int(np.clip(16 * n_u, 33, 257)), int(np.clip(16 * n_v, 33, 257))
    gu = _start_lines(surface.knots_u, lo[0], hi[0], 33)
    gv = _start_lines(surface.knots_v, lo[1], hi[1], 33)
    coarse = surface_grid_derivatives(surface, gu, gv, 0)[:, :, 0, 0]
    gu = _even_lines(gu, np.linalg.norm(np.diff(coarse, axis=0), axis=2).max(axis=1), count_u)
    gv = _even_lines(gv, np.linalg.norm(np.diff(coarse, axis=1), axis=2).max(axis=0), count_v)
    samples = surface_grid_derivatives(surface, gu, gv, 0)[:, :, 0, 0].reshape(-1, 3)
    if not np.all(np.isfinite(samples)):
        raise GeometryError("closest_point_on_surface: the surface overflows (non-finite sample points)")
    k = min(_SEEDS, samples.shape[0])
    _, near = cKDTree(samples, **_TREE).query(pts, k=k)
    near = np.asarray(near).reshape(m, k)
    if np.any(near >= samples.shape[0]):
        raise GeometryError("closest_point_on_surface: distances overflow (coordinates too large)")
    seeds = np.stack([gu[near // gv.size], gv[near % gv.size]], axis=-1).reshape(-1, 2)
    return seeds, k


def _newton_terms(d: np.ndarray, order: int):
    """``S`` (order 0), ``(S, (S_u, S_v))`` (order 1) or ``(S, (S_u, S_v), ((S_uu, S_uv), (S_uv, S_vv)))``
    (order 2) from a derivative table."""
    if order == 0:
        return d[:, 0, 0]
    if order == 1:
        return d[:, 0, 0], d[:, _JAC_K, _JAC_L]
    return d[:, 0, 0], d[:, _JAC_K, _JAC_L], d[:, _HES_K, _HES_L]


def _net_size(surface: NurbsSurface) -> float:
    """Diagonal of the control net's bounding box, mm (the scale of the stopping tests)."""
    ctrl = surface.control_points.reshape(-1, 3)
    return float(np.linalg.norm(ctrl.max(axis=0) - ctrl.min(axis=0))) or 1.0


def closest_point_on_surface(
    surface: NurbsSurface,
    points: np.ndarray,
    uv0: np.ndarray | None = None,
    *,
    bounds: tuple[float, float, float, float] | None = None,
    tol: float = 1e-10,
    max_iter: int = 50,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points on a surface by Newton iteration (The NURBS Book, section 6.1).

    Minimizes ``|S(u, v) - P|^2 / 2`` over the parameter box: Newton's method on
    ``f = S_u . r = 0``, ``g = S_v . r = 0`` with ``r = S - P`` (eq. 6.6-6.8), made
    robust far from the solution by Gauss-Newton steps where the Hessian is not
    positive definite, Armijo backtracking and projection onto the box.  Creases
    (C0 knot lines) split the box into cells that are crossed explicitly, so a
    closest point on a crease is found exactly.  A flat parallelogram (degree 1 x 1,
    2 x 2 equal-weight control points, no twist) has its exact minimizer in closed
    form instead (:func:`_closest_on_affine`).

    Parameters
    ----------
    surface : NurbsSurface
    points : (m, 3) float, mm
        Query points.
    uv0 : (m, 2) float, optional
        Start parameters.  Without them each point starts from its three nearest
        samples of a grid over the box and keeps the best result.
    bounds : (u0, u1, v0, v1), optional
        Parameter box to stay in (intersected with ``surface.domain``).
    tol : float
        Relative tolerance: cosine between residual and tangents, and step length
        over the size of the control net.
    max_iter : int
        Newton iterations at most.

    Returns
    -------
    uv : (m, 2) float
    xyz : (m, 3) float, mm
        ``S(uv)``.
    dist : (m,) float, mm
        ``|xyz - points|``.
    """
    pts = _query_points(points, 3, "closest_point_on_surface")
    tol, max_iter = _solver_options(tol, max_iter, "closest_point_on_surface")
    lo, hi = _box(surface.domain, bounds, "closest_point_on_surface")
    m = pts.shape[0]
    if uv0 is not None:
        seeds = np.asarray(uv0, dtype=float)
        if seeds.shape != (m, 2) or not np.all(np.isfinite(seeds)):
            raise GeometryError(
                f"closest_point_on_surface: expected finite uv0 of shape {(m, 2)}, got {seeds.shape}"
            )
        k = 1
    affine = _affine_patch(surface)
    if affine is not None:  # a flat parallelogram: the exact minimizer in closed form, whatever the seeds
        uv = _closest_on_affine(*affine, pts, lo, hi)
        xyz = _surface_ders(surface, uv[:, 0], uv[:, 1], 0)[:, 0, 0]
        return uv, xyz, _norms(xyz - pts, 1)
    if uv0 is None:
        seeds, k = _grid_seeds(surface, pts, lo, hi)

    def evaluate(uv: np.ndarray, order: int, rows=None):
        # no S_uuv, S_uvv, S_uuvv
        return _newton_terms(_surface_ders(surface, uv[:, 0], uv[:, 1], order, total=order), order)

    size = _net_size(surface)
    rep = np.repeat(pts, k, axis=0)
    edges = [
        _c0_edges(surface.knots_u, surface.degree_u, lo[0], hi[0]),
        _c0_edges(surface.knots_v, surface.degree_v, lo[1], hi[1]),
    ]
    uv = _project_cells(evaluate, rep, seeds.reshape(-1, 2), edges, tol, max_iter, size)
    return _finish(evaluate(uv, 0), rep, uv, m, k)


def closest_points_on_surfaces(
    surfaces: list[NurbsSurface],
    points: list[np.ndarray],
    bounds: list[tuple[float, float, float, float] | None] | None = None,
    *,
    tol: float = 1e-10,
    max_iter: int = 50,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """:func:`closest_point_on_surface` of several surfaces, each with its own points, at once.

    Returns what ``closest_point_on_surface(surfaces[i], points[i], bounds=bounds[i])``
    returns, for every ``i``.  The surfaces without creases inside their box share
    one Newton iteration whose evaluations cover all their points
    (:class:`scanplan.geometry.surface_sets.SurfaceSet`, the same floating-point
    operations per point); every point is iterated on its own, from the same seeds
    (:func:`_grid_seeds`), so its result is the one of the separate call.  Flat
    parallelograms and creased surfaces take the separate call.

    Parameters
    ----------
    surfaces : list of NurbsSurface
    points : list of (m_i, 3) float, mm
    bounds : list of (u0, u1, v0, v1) or None, optional
        Per surface, the parameter box to stay in.
    tol, max_iter
        As in :func:`closest_point_on_surface`.

    Returns
    -------
    list of (uv (m_i, 2), xyz (m_i, 3) mm, dist (m_i,) mm)
    """
    from scanplan.geometry.surface_sets import SurfaceSet

    n = len(surfaces)
    bounds = [None] * n if bounds is None else list(bounds)
    if len(points) != n or len(bounds) != n:
        raise GeometryError(
            f"closest_points_on_surfaces: expected one point array and one box per surface ({n}), "
            f"got {len(points)} and {len(bounds)}"
        )
    tol, max_iter = _solver_options(tol, max_iter, "closest_points_on_surfaces")
    results: list = [None] * n
    batch, flat = [], []
    for i, (surface, pts_i, box) in enumerate(zip(surfaces, points, bounds)):
        pts = _query_points(pts_i, 3, "closest_points_on_surfaces")
        lo, hi = _box(surface.domain, box, "closest_points_on_surfaces")
        if pts.shape[0] == 0:
            results[i] = closest_point_on_surface(surface, pts, bounds=box, tol=tol, max_iter=max_iter)
            continue
        patch = _affine_patch(surface)
        if patch is not None:
            flat.append((i, (surface, pts, lo, hi, patch)))
            continue
        seeds, k = _grid_seeds(surface, pts, lo, hi)
        batch.append((i, pts, lo, hi, seeds, k))
    for (i, _), result in zip(flat, _closest_on_patches([item for _, item in flat])):
        results[i] = result
    if not batch:
        return results
    members = SurfaceSet(tuple(surfaces[item[0]] for item in batch))
    counts = np.array([item[1].shape[0] * item[5] for item in batch])
    owner = np.repeat(np.arange(len(batch)), counts)
    rep = np.concatenate([np.repeat(item[1], item[5], axis=0) for item in batch])
    seeds = np.concatenate([item[4].reshape(-1, 2) for item in batch])
    size = np.repeat(np.array([_net_size(surfaces[item[0]]) for item in batch]), counts)
    edges = [
        [_c0_edges(s.knots_u, s.degree_u, item[2][0], item[3][0]) for s, item in zip(members.surfaces, batch)],
        [_c0_edges(s.knots_v, s.degree_v, item[2][1], item[3][1]) for s, item in zip(members.surfaces, batch)],
    ]

    def evaluate(uv: np.ndarray, order: int, rows: np.ndarray):
        return _newton_terms(members.derivatives(owner[rows], uv[:, 0], uv[:, 1], order, total=order), order)

    uv = _project_cells(evaluate, rep, seeds, edges, tol, max_iter, size, owner)
    values = members.derivatives(owner, uv[:, 0], uv[:, 1], 0)[:, 0, 0]
    cuts = np.cumsum(counts)[:-1]
    for item, val_i, rep_i, uv_i in zip(batch, np.split(values, cuts), np.split(rep, cuts), np.split(uv, cuts)):
        results[item[0]] = _finish(val_i, rep_i, uv_i, item[1].shape[0], item[5])
    return results


def closest_point_on_curve(
    curve: NurbsCurve,
    points: np.ndarray,
    t0: np.ndarray | None = None,
    *,
    bounds: tuple[float, float] | None = None,
    tol: float = 1e-10,
    max_iter: int = 50,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points on a curve by Newton iteration (The NURBS Book, section 6.1, eq. 6.3-6.4).

    Newton's method on ``f(t) = C'(t) . (C(t) - P) = 0`` with the same safeguards as
    :func:`closest_point_on_surface`.

    Parameters
    ----------
    curve : NurbsCurve
    points : (m, dim) float
        Query points, in the curve's space.
    t0 : (m,) float, optional
        Start parameters; without them the three nearest of a dense sampling.
    bounds : (t0, t1), optional
        Parameter interval to stay in (intersected with ``curve.domain``).
    tol : float
        Relative tolerance, as in :func:`closest_point_on_surface`.
    max_iter : int
        Newton iterations at most.

    Returns
    -------
    t : (m,) float
    xyz : (m, dim) float
        ``C(t)``.
    dist : (m,) float
        ``|xyz - points|``.
    """
    pts = _query_points(points, curve.dim, "closest_point_on_curve")
    tol, max_iter = _solver_options(tol, max_iter, "closest_point_on_curve")
    lo, hi = _box(curve.domain, bounds, "closest_point_on_curve")
    m = pts.shape[0]
    if t0 is not None:
        seeds = np.atleast_1d(np.asarray(t0, dtype=float))
        if seeds.shape != (m,) or not np.all(np.isfinite(seeds)):
            raise GeometryError(
                f"closest_point_on_curve: expected finite t0 of shape {(m,)}, got {seeds.shape}"
            )
        k = 1
    else:
        from scipy.spatial import cKDTree

        grid = _start_lines(curve.knots, lo[0], hi[0], 129)
        chords = np.linalg.norm(np.diff(curve_points(curve, grid), axis=0), axis=1)
        grid = _even_lines(grid, chords, int(np.clip(32 * curve.weights.size, 129, 4001)))
        k = _SEEDS
        samples = curve_points(curve, grid)
        if not np.all(np.isfinite(samples)):
            raise GeometryError("closest_point_on_curve: the curve overflows (non-finite sample points)")
        _, near = cKDTree(samples, **_TREE).query(pts, k=k)
        near = np.asarray(near).reshape(-1)
        if np.any(near >= samples.shape[0]):
            raise GeometryError("closest_point_on_curve: distances overflow (coordinates too large)")
        seeds = grid[near]

    def evaluate(t: np.ndarray, order: int, rows=None):
        d = _curve_ders(curve, t[:, 0], order)
        if order == 0:
            return d[:, 0]
        return d[:, 0], d[:, 1:2], d[:, 2:3, None]

    size = float(np.linalg.norm(np.ptp(curve.control_points, axis=0))) or 1.0
    rep = np.repeat(pts, k, axis=0)
    edges = [_c0_edges(curve.knots, curve.degree, lo[0], hi[0])]
    t = _project_cells(evaluate, rep, seeds.reshape(-1, 1), edges, tol, max_iter, size)
    t_best, xyz, dist = _finish(evaluate(t, 0), rep, t, m, k)
    return t_best[:, 0], xyz, dist
