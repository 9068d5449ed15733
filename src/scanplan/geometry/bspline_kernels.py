"""Array kernels of exact B-spline refinement, on homogeneous control points (The NURBS Book, chapter 5).

The kernels work on ``Pw = (w P, w)``, where a rational B-spline is an ordinary
(polynomial) B-spline one dimension higher, so every algorithm is exact for
rational curves too.  They take ``Pw`` as an ``(n, k)`` array whose trailing
axis may be anything: ``(x w, y w, z w, w)`` for a curve, or a whole row of a
surface's control net flattened, so a surface operation in u (or v) is one
curve operation on its rows (columns).  Each returns the new knot vector and
control array; :mod:`scanplan.geometry.refine` validates the input and wraps
them for curve and surface objects.

Knot insertion is Algorithm A5.1; knot refinement inserts value by value (the
result of A5.4).  Knot removal, needed after degree elevation, Bezier assembly
and products, is done by interpolation in the coarser spline space at its
Greville abscissae (a regular system by Schoenberg-Whitney): when the curve
lies in that space (as it does by construction here) the interpolant is the
curve itself, to rounding, and this is checked between the interpolation sites.
Degree elevation goes through the Bezier decomposition (Sec. 5.5, eq. 5.36),
and :func:`multiply_bsplines` multiplies Bezier segments in Bernstein form.
"""

from __future__ import annotations

from math import comb

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import basis_function_derivatives, find_span

__all__ = ["multiply_bsplines"]

_REMOVAL_RTOL = 1e-9  # allowed relative residual of a least-squares knot removal


def _insert(p: int, knots: np.ndarray, pw: np.ndarray, t: float, r: int) -> tuple[np.ndarray, np.ndarray]:
    """Algorithm A5.1: insert ``t`` ``r`` times; ``s + r <= p`` must hold (s: multiplicity)."""
    if r <= 0:
        return knots, pw
    k = int(np.searchsorted(knots, t, side="right")) - 1
    s = int(np.count_nonzero(knots == t))
    n = pw.shape[0]
    q = np.empty((n + r, pw.shape[1]))
    q[: k - p + 1] = pw[: k - p + 1]
    q[k - s + r :] = pw[k - s :]
    rw = pw[k - p : k - s + 1].copy()
    for j in range(1, r + 1):
        lo = k - p + j
        i = np.arange(p - j - s + 1)
        alpha = ((t - knots[lo + i]) / (knots[i + k + 1] - knots[lo + i]))[:, None]
        rw[: p - j - s + 1] = alpha * rw[1 : p - j - s + 2] + (1.0 - alpha) * rw[: p - j - s + 1]
        q[lo] = rw[0]
        q[k + r - j - s] = rw[p - j - s]
    lo = k - p + r
    q[lo + 1 : k - s] = rw[1 : k - s - lo]
    new_knots = np.concatenate([knots[: k + 1], np.full(r, t), knots[k + 1 :]])
    return new_knots, q


def _refine(p: int, knots: np.ndarray, pw: np.ndarray, new: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Insert every value of ``new`` (repeats allowed); same result as Algorithm A5.4."""
    values, counts = np.unique(np.asarray(new, dtype=float), return_counts=True)
    for t, r in zip(values, counts):
        knots, pw = _insert(p, knots, pw, float(t), int(r))
    return knots, pw


def _distinct(knots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Distinct knot values and their multiplicities."""
    return np.unique(knots, return_counts=True)


def _extract(p: int, knots: np.ndarray, pw: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """Clamped representation over ``[t0, t1]``: raise both ends to multiplicity ``p``, cut."""
    for t in (t0, t1):
        s = int(np.count_nonzero(knots == t))
        knots, pw = _insert(p, knots, pw, t, max(0, p - s))
    a = int(np.flatnonzero(knots == t0)[-1]) - p + 1
    b = int(np.flatnonzero(knots == t1)[0]) + p - 1
    sub = np.concatenate([[t0], knots[a : b + 1], [t1]])
    n_sub = sub.size - p - 1
    return sub, pw[a - 1 : a - 1 + n_sub].copy()


def _is_clamped(p: int, knots: np.ndarray) -> bool:
    return bool(np.all(knots[: p + 1] == knots[p]) and np.all(knots[-p - 1 :] == knots[-p - 1]))


def _bezier(p: int, knots: np.ndarray, pw: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bezier decomposition: clamp, then raise every interior knot to multiplicity ``p``.

    Returns the distinct breakpoints ``(b,)`` and the segments ``(b - 1, p + 1, k)``.
    """
    n = knots.size - p - 1
    if not _is_clamped(p, knots):
        knots, pw = _extract(p, knots, pw, float(knots[p]), float(knots[n]))
    values, counts = _distinct(knots[p + 1 : -p - 1])
    missing = np.repeat(values, np.maximum(0, p - counts))
    knots, pw = _refine(p, knots, pw, missing)
    breaks = np.unique(knots)
    n_seg = breaks.size - 1
    idx = np.arange(n_seg)[:, None] * p + np.arange(p + 1)[None, :]
    return breaks, pw[idx]


def _assemble(breaks: np.ndarray, segs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`_bezier`: composite Bezier knots and control points (C0 joins)."""
    n_seg, order, k = segs.shape
    p = order - 1
    knots = np.concatenate([np.full(p + 1, breaks[0]), np.repeat(breaks[1:-1], p), np.full(p + 1, breaks[-1])])
    pw = np.concatenate([segs[:, :-1].reshape(n_seg * p, k), segs[-1:, -1]], axis=0)
    return knots, pw


def _local_basis(p: int, knots: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First non-zero index ``span - p`` (m,) and basis values ``N_(span-p+j,p)(t)`` (m, p + 1), A2.1/A2.2."""
    span = find_span(knots, p, t)
    return span - p, basis_function_derivatives(knots, p, span, t, 0)[:, 0]


def _values(p: int, knots: np.ndarray, coef: np.ndarray, t: np.ndarray) -> np.ndarray:
    first, vals = _local_basis(p, knots, t)
    return np.einsum("mj,mjk->mk", vals, coef[first[:, None] + np.arange(p + 1)])


def _remove(p: int, target: np.ndarray, fine: np.ndarray, pw: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """Knot removal from ``fine`` down to ``target`` (a sub-multiset).

    The coarse control points interpolate the curve at the Greville abscissae of
    ``target`` (Schoenberg-Whitney holds there, so the banded system is regular);
    the result is checked at the midpoints between them.  Returns ``None`` when
    the curve does not lie in the coarser spline space.
    """
    from scipy.linalg import solve_banded

    _multiset_difference(fine, target)
    if fine.size == target.size:
        return target, pw
    n = target.size - p - 1
    sites = np.clip(np.convolve(target[1:-1], np.ones(p) / p, mode="valid")[:n], target[p], target[n])
    first, vals = _local_basis(p, target, sites)
    rows = np.repeat(np.arange(n), p + 1)
    cols = (first[:, None] + np.arange(p + 1)).ravel()
    band = np.zeros((2 * p + 1, n))  # |row - column| <= p at the Greville sites
    band[p + rows - cols, cols] = vals.ravel()
    coarse = solve_banded((p, p), band, _values(p, fine, pw, sites))
    check = 0.5 * (sites[1:] + sites[:-1])
    err = np.abs(_values(p, target, coarse, check) - _values(p, fine, pw, check)).max()
    if err > _REMOVAL_RTOL * max(1.0, float(np.abs(pw).max())):
        return None
    return target, coarse


def _multiset_difference(fine: np.ndarray, coarse: np.ndarray) -> np.ndarray:
    values, counts = _distinct(fine)
    cv, cc = _distinct(coarse)
    have = np.zeros(values.size, dtype=int)
    pos = np.searchsorted(values, cv)
    if np.any(pos >= values.size) or np.any(values[np.minimum(pos, values.size - 1)] != cv):
        raise GeometryError("knot removal: the target knot vector is not contained in the finer one")
    have[pos] = cc
    if np.any(have > counts):
        raise GeometryError("knot removal: the target knot vector is not contained in the finer one")
    return np.repeat(values, counts - have)


def _elevation_matrix(p: int, t: int) -> np.ndarray:
    """Bezier degree elevation by ``t`` (The NURBS Book, eq. 5.36), (p + t + 1, p + 1)."""
    mat = np.zeros((p + t + 1, p + 1))
    for i in range(p + t + 1):
        for j in range(max(0, i - t), min(p, i) + 1):
            mat[i, j] = comb(p, j) * comb(t, i - j) / comb(p + t, i)
    return mat


def _elevate(p: int, knots: np.ndarray, pw: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
    """Degree elevation by ``t``: Bezier decomposition, eq. 5.36 per segment, knot removal."""
    lo, hi = float(knots[p]), float(knots[knots.size - p - 1])
    if not _is_clamped(p, knots):
        knots, pw = _extract(p, knots, pw, lo, hi)
    breaks, segs = _bezier(p, knots, pw)
    up = np.einsum("ij,sjk->sik", _elevation_matrix(p, t), segs)
    fine, fine_pw = _assemble(breaks, up)
    values, counts = _distinct(knots[p + 1 : -p - 1])
    q = p + t
    target = np.concatenate([np.full(q + 1, lo), np.repeat(values, counts + t), np.full(q + 1, hi)])
    removed = _remove(q, target, fine, fine_pw)
    return (fine, fine_pw) if removed is None else removed


def _product_matrix(p: int, q: int) -> np.ndarray:
    """Bernstein product: ``B_i^p B_j^q = c_ij B_{i+j}^{p+q}`` with ``c_ij = C(p,i) C(q,j) / C(p+q,i+j)``."""
    num = np.array([[comb(p, a) * comb(q, b) for b in range(q + 1)] for a in range(p + 1)], dtype=float)
    den = np.array([[comb(p + q, a + b) for b in range(q + 1)] for a in range(p + 1)], dtype=float)
    return num / den


def multiply_bsplines(
    degree: int, knots: np.ndarray, coefficients: np.ndarray, factor: np.ndarray
) -> tuple[int, np.ndarray, np.ndarray]:
    """Exact product of a vector B-spline and a scalar B-spline on one knot vector.

    Both splines are decomposed into Bezier segments (as Algorithm A5.6 does), multiplied
    segment by segment in Bernstein form (``B_i^p B_j^p = C(p,i) C(p,j) / C(2p,i+j)
    B_{i+j}^{2p}``), and the interior knots are removed down to multiplicity
    ``p + m`` (``m`` the original multiplicity: the product keeps the continuity
    ``C^(p - m)`` of its factors).  Used for ruled surfaces between rational curves,
    whose common denominator is the product of the two weight functions.

    Parameters
    ----------
    degree : int
        Degree ``p`` of both factors.
    knots : (n + p + 1,) float
        Their common knot vector, clamped.
    coefficients : (n, k) float
        Control values of the first factor (e.g. homogeneous points ``(w x, w y, w z, w)``).
    factor : (n,) float
        Control values of the scalar factor.

    Returns
    -------
    degree : int
        ``2 p``.
    knots : (n2 + 2 p + 1,) float
    coefficients : (n2, k) float
    """
    p = int(degree)
    knots = np.asarray(knots, dtype=float)
    a = np.asarray(coefficients, dtype=float)
    b = np.asarray(factor, dtype=float)
    n = knots.size - p - 1
    if a.ndim != 2 or a.shape[0] != n or b.shape != (n,):
        raise GeometryError(
            f"multiply_bsplines: expected ({n}, k) coefficients and ({n},) factor, got {a.shape} and {b.shape}"
        )
    if not _is_clamped(p, knots):
        raise GeometryError("multiply_bsplines: expected a clamped knot vector")
    breaks, seg_a = _bezier(p, knots, a)
    _, seg_b = _bezier(p, knots, b[:, None])
    coef = _product_matrix(p, p)
    prod = np.zeros((seg_a.shape[0], 2 * p + 1, a.shape[1]))
    for i in range(p + 1):
        prod[:, i : i + p + 1] += coef[i][None, :, None] * seg_a[:, i : i + 1, :] * seg_b[:, :, :1]
    fine, fine_c = _assemble(breaks, prod)
    values, counts = _distinct(knots[p + 1 : -p - 1])
    q = 2 * p
    target = np.concatenate([np.full(q + 1, knots[p]), np.repeat(values, counts + p), np.full(q + 1, knots[n])])
    removed = _remove(q, target, fine, fine_c)
    out_knots, out_c = (fine, fine_c) if removed is None else removed
    return q, out_knots, out_c
