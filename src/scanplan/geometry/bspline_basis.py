"""B-spline basis functions over arrays of parameters (The NURBS Book, chapter 2).

Knot spans come from one ``searchsorted`` (A2.1); the non-zero basis functions
(A2.2) and their derivatives (A2.3) run over arrays of parameters, with the only
Python loops over the degree and the derivative order.  The curve and surface
evaluators of :mod:`scanplan.geometry.nurbs` and the sets of
:mod:`scanplan.geometry.curve_sets` and :mod:`scanplan.geometry.surface_sets` are
built on these.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import GeometryError

__all__ = ["find_span", "basis_function_derivatives"]


def _check_knots(knots: np.ndarray, degree: int, n_ctrl: int, what: str) -> None:
    if degree < 1:
        raise GeometryError(f"{what}: degree must be >= 1, got {degree}")
    if knots.ndim != 1 or knots.size != n_ctrl + degree + 1:
        raise GeometryError(
            f"{what}: expected {n_ctrl + degree + 1} knots for {n_ctrl} control points "
            f"of degree {degree}, got {knots.size}"
        )
    # non-decreasing (a NaN fails every comparison) from a finite first to a finite last knot
    if not ((knots[1:] >= knots[:-1]).all() and -np.inf < knots[0] and knots[-1] < np.inf):
        raise GeometryError(f"{what}: knots must be finite and non-decreasing")
    if knots[degree] >= knots[n_ctrl]:
        raise GeometryError(f"{what}: empty parameter range [{knots[degree]}, {knots[n_ctrl]}]")


def _params(values: np.ndarray, what: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(values, dtype=float))
    if arr.ndim != 1:
        raise GeometryError(f"{what}: expected a 1-D array of parameters, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise GeometryError(f"{what}: parameters must be finite")
    return arr


def _order(order: int, what: str) -> int:
    if int(order) != order or order < 0:
        raise GeometryError(f"{what}: expected a derivative order >= 0, got {order}")
    return int(order)


def _span_limits(knots: np.ndarray, degree: int) -> tuple[int, int, float, float]:
    """First and last non-empty knot span and the domain ``[U[p], U[n]]`` of a knot vector."""
    n = knots.size - degree - 1
    nonempty = np.flatnonzero(knots[degree:n] < knots[degree + 1 : n + 1]) + degree
    return int(nonempty[0]), int(nonempty[-1]), float(knots[degree]), float(knots[n])


def _spans(knots: np.ndarray, degree: int, t: np.ndarray, limits: tuple | None = None) -> np.ndarray:
    """A2.1 on an array: ``U[span] <= t < U[span + 1]``, last non-empty span at the end.

    ``limits`` is :func:`_span_limits` of the knot vector when the caller has it.
    """
    first, last = (limits or _span_limits(knots, degree))[:2]
    span = np.searchsorted(knots, t, side="right") - 1
    return np.minimum(np.maximum(span, first), last)


def find_span(knots: np.ndarray, degree: int, t: np.ndarray) -> np.ndarray:
    """Knot span index of each parameter (The NURBS Book, Algorithm A2.1, vectorized).

    Parameters
    ----------
    knots : (n + p + 1,) float
        Knot vector ``U``.
    degree : int
        Degree ``p``.
    t : (m,) float
        Parameters; values outside ``[U[p], U[n]]`` are clamped to it.

    Returns
    -------
    span : (m,) int
        ``i`` with ``U[i] <= t < U[i + 1]``; ``t = U[n]`` maps to the last non-empty span.
    """
    knots = np.asarray(knots, dtype=float)
    degree = int(degree)
    _check_knots(knots, degree, knots.size - degree - 1, "find_span")
    t = _params(t, "find_span")
    n = knots.size - degree - 1
    return _spans(knots, degree, np.clip(t, knots[degree], knots[n]))


def _basis_ders(knots: np.ndarray, p: int, span: np.ndarray, t: np.ndarray, order: int) -> np.ndarray:
    """Algorithm A2.3 over arrays of parameters, parameter axis last: (order + 1, p + 1, m).

    Keeping the parameters on the last (contiguous) axis makes every step of the
    recursion a plain vector operation of length m.  First derivatives alone take
    :func:`_basis_first_ders`, the same numbers in fewer steps.
    """
    if order == 1 and p >= 1:
        return _basis_first_ders(knots, p, span, t)
    m = t.size
    ndu = np.empty((p + 1, p + 1, m))
    ndu[0, 0] = 1.0
    left = np.empty((p + 1, m))
    right = np.empty((p + 1, m))
    for j in range(1, p + 1):
        left[j] = t - knots[span + 1 - j]
        right[j] = knots[span + j] - t
        saved = 0.0
        for r in range(j):
            ndu[j, r] = right[r + 1] + left[j - r]  # knot differences, lower triangle
            temp = ndu[r, j - 1] / ndu[j, r]
            ndu[r, j] = saved + right[r + 1] * temp
            saved = left[j - r] * temp
        ndu[j, j] = saved
    ders = np.zeros((order + 1, p + 1, m))
    ders[0] = ndu[:, p]
    top = min(order, p)  # derivatives above the degree vanish
    a = np.zeros((2, p + 1, m))
    for r in range(p + 1):
        s1, s2 = 0, 1
        a[0, 0] = 1.0
        for k in range(1, top + 1):
            d = np.zeros(m)
            rk, pk = r - k, p - k
            if r >= k:
                a[s2, 0] = a[s1, 0] / ndu[pk + 1, rk]
                d += a[s2, 0] * ndu[rk, pk]
            j1 = 1 if rk >= -1 else -rk
            j2 = k - 1 if r - 1 <= pk else p - r
            for j in range(j1, j2 + 1):
                a[s2, j] = (a[s1, j] - a[s1, j - 1]) / ndu[pk + 1, rk + j]
                d += a[s2, j] * ndu[rk + j, pk]
            if r <= pk:
                a[s2, k] = -a[s1, k - 1] / ndu[pk + 1, r]
                d += a[s2, k] * ndu[r, pk]
            ders[k, r] = d
            s1, s2 = s2, s1
    factor = p
    for k in range(1, top + 1):
        ders[k] *= factor
        factor *= p - k
    return ders


def basis_function_derivatives(
    knots: np.ndarray, degree: int, span: np.ndarray, t: np.ndarray, order: int
) -> np.ndarray:
    """Non-zero basis functions and their derivatives (The NURBS Book, Algorithm A2.3).

    Parameters
    ----------
    knots : (n + p + 1,) float
        Knot vector ``U``.
    degree : int
        Degree ``p``.
    span : (m,) int
        Knot spans from :func:`find_span`.
    t : (m,) float
        Parameters, inside the domain.
    order : int
        Highest derivative ``n``; orders above ``p`` come out as zeros.

    Returns
    -------
    ders : (m, order + 1, p + 1) float
        ``ders[:, k, j]`` = ``N^(k)_{span - p + j, p}(t)``.
    """
    knots = np.asarray(knots, dtype=float)
    degree = int(degree)
    n = knots.size - degree - 1
    _check_knots(knots, degree, n, "basis_function_derivatives")
    t = _params(t, "basis_function_derivatives")
    span = np.atleast_1d(np.asarray(span))
    if span.shape != t.shape or not np.issubdtype(span.dtype, np.integer):
        raise GeometryError(
            f"basis_function_derivatives: expected integer spans of shape {t.shape}, "
            f"got {span.dtype} {span.shape}"
        )
    if np.any(span < degree) or np.any(span >= n):
        raise GeometryError(f"basis_function_derivatives: spans must lie in [{degree}, {n - 1}]")
    ders = _basis_ders(knots, degree, span, t, _order(order, "basis_function_derivatives"))
    return np.ascontiguousarray(np.moveaxis(ders, -1, 0))


def _basis_first_ders(knots: np.ndarray, p: int, span: np.ndarray, t: np.ndarray) -> np.ndarray:
    """A2.3 for ``order = 1``, degree ``p >= 1``: (2, p + 1, m), equal to :func:`_basis_ders`.

    For ``k = 1`` A2.3 reduces to ``N'_r = p (N^{p-1}_{r-1} / D_{r-1} - N^{p-1}_r / D_r)``
    (terms outside ``0..p-1`` absent), with ``D_r = right[r + 1] + left[p - r]`` the knot
    differences of the last step and ``N^{p-1}`` the degree ``p - 1`` functions, both
    kept by :func:`_basis_values`.  The operations are A2.3's: ``(1 / D) N``, then
    ``0 + a`` and ``a + (-b)``, then the factor ``p``.
    """
    values, lower, den = _basis_values(knots, p, span, t, keep_last_step=True)
    term = (1.0 / den) * lower
    d = np.zeros((p + 1, t.size))
    d[1:] = term
    d[:p] -= term
    out = np.empty((2, p + 1, t.size))
    out[0] = values
    np.multiply(d, p, out=out[1])
    return out


def _basis_values(knots: np.ndarray, p: int, span: np.ndarray, t: np.ndarray, keep_last_step: bool = False):
    """Algorithm A2.2 over arrays of parameters: the non-zero basis functions, (p + 1, m).

    The inner loop of A2.2 runs over ``r`` for each ``j``; every ``r`` is done at
    once here.  ``N[r] = saved + right[r + 1] temp[r]`` with ``saved = left[j - r + 1]
    temp[r - 1]`` are the same floating-point operations as the loop (addition and
    multiplication commute exactly), so the values equal those of A2.3's ``ndu``.
    With ``keep_last_step`` (``p >= 1``) it returns ``(values, lower (p, m), den (p, m))``:
    also the degree ``p - 1`` functions and the knot differences the last step divides by.
    """
    m = t.size
    offsets = _KNOT_OFFSETS[p] if p < len(_KNOT_OFFSETS) else np.arange(1 - p, p + 1)[:, None]
    near = knots[span[None, :] + offsets]  # U[span + 1 - p], ..., U[span + p]: (2 p, m)
    left = t[None, :] - near[p - 1 :: -1]  # left[j - 1] = t - U[span + 1 - j]
    right = near[p:] - t[None, :]  # right[j - 1] = U[span + j] - t
    n = np.ones((1, m))
    for j in range(1, p + 1):
        # temp[r] = N[r] / (right[r + 1] + left[j - r]), r = 0..j-1
        den = right[:j] + left[j - 1 :: -1]
        temp = n / den
        new = np.empty((j + 1, m))
        np.multiply(right[:j], temp, out=new[:j])
        np.multiply(left[0], temp[j - 1], out=new[j])
        if j > 1:
            new[1:j] += left[j - 1 : 0 : -1] * temp[: j - 1]
        if keep_last_step and j == p:
            return new, n, den
        n = new
    return n


#: Knot offsets from the span that A2.2 reads, per degree: ``1 - p, ..., p`` as a column.
_KNOT_OFFSETS = [np.arange(1 - p, p + 1)[:, None] for p in range(32)]


def _basis(
    knots: np.ndarray, p: int, t: np.ndarray, order: int, limits: tuple | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Clamp, find spans and run A2.3 (A2.2 for ``order`` 0).

    Returns the first control index (m,) and ders (order + 1, p + 1, m); ``limits``
    is :func:`_span_limits` of the knot vector when the caller has it.
    """
    limits = limits or _span_limits(knots, p)
    t = np.minimum(np.maximum(t, limits[2]), limits[3])
    span = _spans(knots, p, t, limits)
    if order == 0:
        return span - p, _basis_values(knots, p, span, t)[None]
    return span - p, _basis_ders(knots, p, span, t, order)
