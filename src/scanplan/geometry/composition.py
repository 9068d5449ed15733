"""Exact composition of a NURBS surface with a curve in its parameter space.

:func:`curve_on_surface` gives the model-space image ``C(t) = S(B(t))`` of a
parameter-space curve ``B`` as an exact rational B-spline: the composition of
a NURBS surface with a NURBS curve is a NURBS curve (DeRose, Goldman, Hagen,
Mann, ACM TOG 12, 1993), computed piece by piece from products of polynomials
in Bernstein form.  The IGES writer uses it for the model-space side of a 142
curve on a parametric surface (:mod:`scanplan.cad.writer`).
"""

from __future__ import annotations

from math import comb

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsCurve, NurbsSurface, curve_points, find_span
from scanplan.geometry.refine import extract_surface, refine_knots_surface

__all__ = ["curve_on_surface"]


def _bernstein(degree: int, s: np.ndarray) -> np.ndarray:
    """Bernstein polynomials ``B_i,n(s)`` (The NURBS Book, eq. 1.8): (len(s), n + 1)."""
    i = np.arange(degree + 1)
    binom = np.array([comb(degree, k) for k in range(degree + 1)], dtype=float)
    return binom * s[:, None] ** i * (1.0 - s[:, None]) ** (degree - i)


def _product(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Product of polynomials in Bernstein form on the same interval, (..., m + 1) x (..., n + 1).

    ``c_k = sum_{i + j = k} C(m, i) C(n, j) / C(m + n, k) a_i b_j`` (Farouki and
    Rajan, "Algorithms for polynomials in Bernstein form", CAGD 5, 1988).
    """
    m, n = a.shape[-1] - 1, b.shape[-1] - 1
    out = np.zeros(np.broadcast_shapes(a.shape[:-1], b.shape[:-1]) + (m + n + 1,))
    cb = np.array([comb(n, j) for j in range(n + 1)], dtype=float)
    for i in range(m + 1):
        scale = comb(m, i) * cb / np.array([comb(m + n, i + j) for j in range(n + 1)], dtype=float)
        out[..., i : i + n + 1] += a[..., i : i + 1] * b * scale
    return out


def _power(a: np.ndarray, k: int) -> np.ndarray:
    out = np.ones(a.shape[:-1] + (1,))
    for _ in range(k):
        out = _product(out, a)
    return out


def _crossings(curve: NurbsCurve, breaks: np.ndarray, axis: int, knots: np.ndarray) -> np.ndarray:
    """Parameters where one coordinate of a 2D curve crosses one of the given knot values.

    Sign changes of ``B_axis(t) - k`` between 33 samples per break interval are
    bracketed and refined by 60 vectorized bisection steps; a crossing missed here
    (two within one sample step) is caught by the check in
    :func:`curve_on_surface`, which then splits the piece.
    """
    if knots.size == 0:
        return np.empty(0)
    s = np.linspace(0.0, 1.0, 33)
    t = (breaks[:-1, None] + s[None, :] * np.diff(breaks)[:, None]).ravel()
    diff = curve_points(curve, t)[:, axis, None] - knots[None, :]  # (m, k)
    sign = np.sign(diff)
    exact = t[np.any(sign == 0, axis=1)]
    lo_idx, k_idx = np.nonzero(sign[:-1] * sign[1:] < 0)
    lo, hi = t[lo_idx], t[lo_idx + 1]
    target = knots[k_idx]
    below = diff[lo_idx, k_idx] < 0
    if lo.size:
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            right = (curve_points(curve, mid)[:, axis] < target) == below
            lo = np.where(right, mid, lo)
            hi = np.where(right, hi, mid)
    return np.concatenate([exact, 0.5 * (lo + hi)])


def _bezier_patches(surface: NurbsSurface) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Bezier decomposition of a surface (The NURBS Book, A5.7 in effect, by knot refinement).

    Returns the distinct breakpoints in u and v and the homogeneous patches
    ``(n_bu, n_bv, p + 1, q + 1, 4)``.
    """
    p, q = surface.degree_u, surface.degree_v
    s = surface
    u0, u1, v0, v1 = s.domain
    clamped = all(np.all(k[: d + 1] == k[d]) and np.all(k[-d - 1 :] == k[-d - 1])
                  for k, d in ((s.knots_u, p), (s.knots_v, q)))
    if not clamped:
        s = extract_surface(s, u0, u1, v0, v1)
    for direction, knots, d in (("u", s.knots_u, p), ("v", s.knots_v, q)):
        values, counts = np.unique(knots[d + 1 : -d - 1], return_counts=True)
        missing = np.repeat(values, d - counts)
        if missing.size:
            s = refine_knots_surface(s, missing, direction)
    bu, bv = np.unique(s.knots_u), np.unique(s.knots_v)
    iu = np.arange(bu.size - 1)[:, None] * p + np.arange(p + 1)
    iv = np.arange(bv.size - 1)[:, None] * q + np.arange(q + 1)
    patches = s.homogeneous[iu[:, None, :, None], iv[None, :, None, :]]
    return bu, bv, patches


def _bezier_pieces(curve: NurbsCurve, breaks: np.ndarray) -> np.ndarray:
    """Homogeneous Bezier control points of a curve between consecutive breaks.

    The Bezier points of the piece over ``[a, b]`` inside one knot span are the
    blossom values ``b_j = P[a, ..., a, b, ..., b]`` (``d - j`` times ``a``, ``j``
    times ``b``), computed by de Boor's recursion with one argument per level
    (The NURBS Book, A3.1 generalized; Ramshaw's blossoming), vectorized over pieces.

    Returns
    -------
    (len(breaks) - 1, d + 1, dim + 1) float
    """
    d = curve.degree
    knots = curve.knots
    a, b = breaks[:-1], breaks[1:]
    span = find_span(knots, d, 0.5 * (a + b))  # (n,)
    pw = curve.homogeneous
    n = a.size
    pieces = np.empty((n, d + 1, pw.shape[1]))
    for j in range(d + 1):
        args = [a] * (d - j) + [b] * j
        pts = pw[span[:, None] - d + np.arange(d + 1)]  # (n, d + 1, dim + 1): P_{k-d} .. P_k
        for r in range(1, d + 1):
            i = span[:, None] - d + np.arange(r, d + 1)  # indices of the points updated at level r
            lo, hi = knots[i], knots[i + d + 1 - r]
            alpha = ((args[r - 1][:, None] - lo) / (hi - lo))[:, :, None]
            pts = pts.copy()
            pts[:, r:] = (1.0 - alpha) * pts[:, r - 1 : -1] + alpha * pts[:, r:]
        pieces[:, j] = pts[:, d]
    return pieces


def _compose(surface: NurbsSurface, patches_data, curve: NurbsCurve, breaks: np.ndarray,
             vary: tuple[bool, bool]) -> np.ndarray:
    """Homogeneous Bezier coefficients ``(n_pieces, D + 1, 4)`` of ``H = Sw(B) w_B^(p' + q')``."""
    bu, bv, patches = patches_data
    p, q = surface.degree_u, surface.degree_v
    segs = _bezier_pieces(curve, breaks)  # (n, d + 1, 3): (X, Y, W)
    mid = curve_points(curve, 0.5 * (breaks[:-1] + breaks[1:]))
    iu = np.clip(np.searchsorted(bu, mid[:, 0], side="right") - 1, 0, bu.size - 2)
    iv = np.clip(np.searchsorted(bv, mid[:, 1], side="right") - 1, 0, bv.size - 2)
    factors = []
    for axis, (b, idx, deg) in enumerate(((bu, iu, p), (bv, iv, q))):
        lo, hi = b[idx], b[idx + 1]
        if vary[axis]:
            w = segs[:, :, 2]
            a = (segs[:, :, axis] - lo[:, None] * w) / (hi - lo)[:, None]  # (local parameter) * w
            abar = w - a
            pa = [_power(a, k) for k in range(deg + 1)]
            pb = [_power(abar, k) for k in range(deg + 1)]
            factors.append(np.stack([comb(deg, k) * _product(pa[k], pb[deg - k]) for k in range(deg + 1)], axis=1))
        else:
            local = (mid[:, axis] - lo) / (hi - lo)
            factors.append(_bernstein(deg, local)[:, :, None])
    fu, fv = factors
    products = _product(fu[:, :, None, :], fv[:, None, :, :])  # (n, p + 1, q + 1, D + 1)
    return np.einsum("nabk,nabc->nkc", products, patches[iu, iv])


def _reduce(coef: np.ndarray) -> np.ndarray:
    """The Bezier pieces at the lowest degree that represents all of them exactly.

    A polynomial of degree ``n`` in Bernstein form has degree ``<= k`` exactly when
    all ``(k + 1)``-th forward differences of its coefficients vanish (its
    derivatives of order ``r`` are ``n! / (n - r)!`` times the Bezier polynomials
    of the ``r``-th differences); the lower-degree coefficients are then the
    least-squares inverse of degree elevation (The NURBS Book, eq. 5.36).
    """
    top = coef.shape[1] - 1
    scale = np.abs(coef).max(axis=(0, 1)) + np.finfo(float).tiny
    for k in range(1, top):
        diff = np.abs(np.diff(coef, n=k + 1, axis=1)).max(axis=(0, 1))
        if np.all(diff <= 1e-13 * 2.0 ** (k + 1) * scale):
            low = coef
            for n in range(top, k, -1):  # one degree at a time, n -> n - 1
                low = _lower_by_one(low, n)
            if np.all(low[:, :, 3] > 0):
                return low
    return coef


def _lower_by_one(coef: np.ndarray, n: int) -> np.ndarray:
    """Exact inverse of one degree elevation (The NURBS Book, eq. 5.36 with t = 1).

    Elevation gives ``c_i = (i / n) b_(i-1) + (1 - i / n) b_i``; ``b`` is solved
    forwards from ``c_0`` for the first half and backwards from ``c_n`` for the
    second, which keeps the recursion short (Forrest's reduction for data that
    is exactly of the lower degree).
    """
    low = np.empty((coef.shape[0], n, coef.shape[2]))
    half = n // 2
    low[:, 0] = coef[:, 0]
    for i in range(1, min(half, n - 2) + 1):
        low[:, i] = (coef[:, i] - (i / n) * low[:, i - 1]) / (1.0 - i / n)
    low[:, n - 1] = coef[:, n]
    for i in range(n - 1, half + 1, -1):
        low[:, i - 1] = (coef[:, i] - (1.0 - i / n) * low[:, i]) / (i / n)
    return low


def curve_on_surface(surface: NurbsSurface, curve: NurbsCurve, *, tolerance_mm: float = 1e-8) -> NurbsCurve:
    """The model-space curve ``C(t) = S(B(t))`` of a parameter-space curve, as an exact NURBS.

    Where the parameter-space curve ``B`` is one rational Bezier piece of degree
    ``d`` with homogeneous coordinates ``(X, Y, W)`` and stays in one Bezier patch
    ``[u_a, u_b] x [v_a, v_b]`` of ``S`` (bidegree ``p, q``), the local parameter
    ``(u - u_a) / (u_b - u_a)`` times ``W`` is the polynomial
    ``A = (X - u_a W) / (u_b - u_a)``, and

        ``H(t) = W^(p + q) Sw(B(t)) = sum_ij C(p, i) A^i (W - A)^(p - i) C(q, j) A'^j (W - A')^(q - j) Pw_ij``

    is a polynomial of degree ``(p + q) d`` whose Bernstein coefficients follow
    from products of Bernstein polynomials (exact, positive combinations; the
    composition of a NURBS surface with a NURBS curve is a NURBS curve: DeRose,
    Goldman, Hagen, Mann, ACM TOG 12, 1993); ``C = H_xyz / H_w``.  A direction in
    which ``B`` is constant contributes a degree of 0 instead of ``p`` (or ``q``).
    ``B`` is cut where it crosses knot lines of ``S``; the pieces are joined with
    C0 knots and brought to the lowest degree that holds all of them exactly.  An
    affine ``S`` (a plane patch) maps ``B``'s control points directly, keeping its
    degree, knots and weights.  A piece whose result misses ``S(B(t))`` by more
    than ``tolerance_mm`` or has a weight <= 0 is split in two and composed again.

    Parameters
    ----------
    surface : NurbsSurface
        ``S``, control points in mm.
    curve : NurbsCurve
        ``B``, 2D, inside ``surface.domain``.
    tolerance_mm : float
        Largest accepted difference between the result and ``S(B(t))``, mm.

    Returns
    -------
    NurbsCurve
        3D, over ``B``'s parameter domain, ``C(t) = S(B(t))``; its first and last
        control points are equal when ``B``'s end points are.

    Raises
    ------
    GeometryError
        ``B`` is not 2D or constant, or the result cannot be made to agree with
        ``S(B(t))`` within ``tolerance_mm``.
    """
    if not isinstance(curve, NurbsCurve) or curve.dim != 2:
        raise GeometryError("curve_on_surface: expected a 2D NurbsCurve in the surface's (u, v)")
    if not isinstance(surface, NurbsSurface):
        raise GeometryError(f"curve_on_surface: expected a NurbsSurface, got {type(surface).__name__}")
    if not tolerance_mm > 0:
        raise GeometryError(f"curve_on_surface: expected a positive tolerance, got {tolerance_mm}")
    t0, t1 = curve.domain
    affine = surface.affine_map
    if affine is not None:
        uv = curve.control_points
        ctrl = affine[0] + uv[:, :1] * affine[1] + uv[:, 1:] * affine[2]
        return NurbsCurve(curve.degree, curve.knots, ctrl, curve.weights)
    vary = tuple(bool(x) for x in np.ptp(curve.control_points, axis=0) > 0)
    if not any(vary):
        raise GeometryError("curve_on_surface: the parameter-space curve is a single point")

    span = t1 - t0
    knots_b = np.unique(curve.knots[(curve.knots >= t0) & (curve.knots <= t1)])
    u0, u1, v0, v1 = surface.domain
    ku = np.unique(surface.knots_u[(surface.knots_u > u0) & (surface.knots_u < u1)])
    kv = np.unique(surface.knots_v[(surface.knots_v > v0) & (surface.knots_v < v1)])
    cuts = np.concatenate([_crossings(curve, knots_b, 0, ku), _crossings(curve, knots_b, 1, kv)])
    breaks = _merge_breaks(knots_b, cuts, 1e-10 * span)
    patches = _bezier_patches(surface)
    limit = 8 * breaks.size + 1024
    s_check = np.array([0.25, 0.5, 0.75])
    for _ in range(40):
        coef = _compose(surface, patches, curve, breaks, vary)
        a, b = breaks[:-1], breaks[1:]
        values = np.einsum("ij,njc->nic", _bernstein(coef.shape[1] - 1, s_check), coef)
        t_chk = (a[:, None] + s_check[None, :] * (b - a)[:, None]).ravel()
        with np.errstate(divide="ignore", invalid="ignore"):
            got = (values[:, :, :3] / values[:, :, 3:]).reshape(-1, 3)
        err = np.linalg.norm(got - _direct(surface, curve, t_chk), axis=1).reshape(a.size, -1)
        allowed = (tolerance_mm + _rounding(surface, curve, t_chk)).reshape(a.size, -1)
        bad = ~np.all(err <= allowed, axis=1) | np.any(coef[:, :, 3] <= 0, axis=1)
        if not bad.any():
            break
        breaks = _merge_breaks(breaks, 0.5 * (a[bad] + b[bad]), 0.0)
        if breaks.size > limit:
            break
    if bad.any():
        raise GeometryError(
            f"curve_on_surface: S(B(t)) could not be represented within {tolerance_mm} mm "
            f"(worst {np.nanmax(err):.3g} mm on {int(bad.sum())} of {a.size} pieces)"
        )
    coef = _reduce(coef)
    degree = coef.shape[1] - 1
    ctrl_w = np.concatenate([coef[:, :-1].reshape(-1, 4), coef[-1:, -1]])
    ctrl_w /= ctrl_w[:, 3].max()
    weights = ctrl_w[:, 3]
    ctrl = ctrl_w[:, :3] / weights[:, None]
    ends = curve_points(curve, np.array([t0, t1]))
    if np.array_equal(ends[0], ends[1]):
        ctrl[-1] = ctrl[0]
    knots = np.concatenate([np.full(degree + 1, t0), np.repeat(breaks[1:-1], degree), np.full(degree + 1, t1)])
    return NurbsCurve(degree, knots, ctrl, weights)


def _direct(surface: NurbsSurface, curve: NurbsCurve, t: np.ndarray) -> np.ndarray:
    """``S(B(t))`` by evaluating the curve, then the surface (A4.1, A4.3): (m, 3)."""
    uv = curve_points(curve, t)
    return surface.points(uv[:, 0], uv[:, 1])


def _rounding(surface: NurbsSurface, curve: NurbsCurve, t: np.ndarray) -> np.ndarray:
    """How far rounding can move the direct evaluation ``S(B(t))``, mm: (m,).

    The parameters ``u, v`` themselves carry a rounding error of order
    ``eps (|u| + |u1 - u0|)``, which ``S_u`` (``S_v``) magnifies; and where ``B``
    leaves the domain by rounding, the direct evaluation clamps ``u, v`` while
    the composition continues the boundary patch.
    """
    uv = curve_points(curve, t)
    d = surface.derivatives(uv[:, 0], uv[:, 1], 1)
    u0, u1, v0, v1 = surface.domain
    eps = 1e3 * np.finfo(float).eps
    out_u = np.maximum(u0 - uv[:, 0], 0.0) + np.maximum(uv[:, 0] - u1, 0.0)
    out_v = np.maximum(v0 - uv[:, 1], 0.0) + np.maximum(uv[:, 1] - v1, 0.0)
    su, sv = np.linalg.norm(d[:, 1, 0], axis=1), np.linalg.norm(d[:, 0, 1], axis=1)
    return (
        eps * (su * (np.abs(uv[:, 0]) + (u1 - u0)) + sv * (np.abs(uv[:, 1]) + (v1 - v0))
               + np.linalg.norm(d[:, 0, 0], axis=1))
        + 2.0 * (su * out_u + sv * out_v)
    )


def _merge_breaks(breaks: np.ndarray, extra: np.ndarray, gap: float) -> np.ndarray:
    """Sorted ``breaks`` with the values of ``extra`` farther than ``gap`` from them and each other."""
    extra = np.unique(extra[(extra > breaks[0]) & (extra < breaks[-1])])
    if extra.size == 0:
        return breaks
    k = np.searchsorted(breaks, extra)
    near = np.minimum(extra - breaks[k - 1], breaks[np.minimum(k, breaks.size - 1)] - extra) <= gap
    extra = extra[~near]
    if extra.size > 1:
        extra = extra[np.concatenate([[True], np.diff(extra) > gap])]
    return np.unique(np.concatenate([breaks, extra]))
