"""Exact B-splines of piecewise polynomials in power form (IGES 112 parametric splines).

Each segment of the spline goes from power to Bernstein form on its interval;
the Bezier pieces are joined, and knots are removed exactly where the pieces
meet with more than positional continuity
(:func:`scanplan.geometry.refine.remove_knots`).
"""

from __future__ import annotations

from math import comb

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsCurve
from scanplan.geometry.refine import remove_knots

__all__ = ["polynomial_spline"]


def polynomial_spline(
    breakpoints: np.ndarray, coefficients: np.ndarray, degree: int = 3, tolerance: float | None = None
) -> NurbsCurve:
    """Exact B-spline of an IGES 112 parametric spline.

    Segment ``i`` is ``A + B s + C s^2 + D s^3`` per axis with ``s = t - T_i`` on
    ``[T_i, T_(i+1)]``.  Each segment goes from power to Bernstein form on its
    interval (``b_j = sum_k C(j,k) / C(p,k) h^k a_k``); the Bezier pieces are joined
    with breakpoints of multiplicity ``p``, lowered to ``p - c`` where the pieces meet
    with ``C^c`` continuity (exact knot removal,
    :func:`~scanplan.geometry.refine.remove_knots`).

    Parameters
    ----------
    breakpoints : (N + 1,) float
        Strictly increasing ``T_i``; the NURBS parameter is ``t``.
    coefficients : (N, dim, k) float
        ``(A, B, C, D, ...)`` per segment and axis; dim 2 or 3, ``k >= degree + 1``,
        those above the degree zero.
    degree : int
        IGES CTYPE: 1, 2 or 3.
    tolerance : float, mm, optional
        Allowed jump between pieces in position and in ``h^k / k!`` times the k-th
        derivative; default 1e-9 of the curve's size.

    Returns
    -------
    NurbsCurve
        Polynomial (weights 1).
    """
    t, coef, p = np.asarray(breakpoints, dtype=float), np.asarray(coefficients, dtype=float), int(degree)
    if p < 1 or p != degree:
        raise GeometryError(f"polynomial_spline: expected a degree >= 1, got {degree}")
    if t.ndim != 1 or t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0):
        raise GeometryError(f"polynomial_spline: expected >= 2 strictly increasing breakpoints, got {t}")
    n_seg, n_coef = t.size - 1, (coef.shape[2] if coef.ndim == 3 else 0)
    if coef.shape[:1] != (n_seg,) or coef.ndim != 3 or coef.shape[1] not in (2, 3) or n_coef < p + 1:
        raise GeometryError(f"polynomial_spline: expected coefficients ({n_seg}, 2 or 3, >= {p + 1}), got {coef.shape}")
    if not np.all(np.isfinite(coef)):
        raise GeometryError("polynomial_spline: coefficients must be finite")
    h = np.diff(t)
    scaled = coef * h[:, None, None] ** np.arange(n_coef)  # the polynomial in s / h on [0, 1]
    tol = 1e-9 * max(1.0, float(np.abs(scaled).sum(axis=2).max())) if tolerance is None else float(tolerance)
    if n_coef > p + 1 and np.abs(scaled[:, :, p + 1 :]).max() > tol:
        raise GeometryError(f"polynomial_spline: coefficients above degree {p} are not zero")
    to_bernstein = np.array([[comb(j, k) / comb(p, k) if k <= j else 0.0 for k in range(p + 1)] for j in range(p + 1)])
    bez = np.einsum("jk,ndk->njd", to_bernstein, scaled[:, :, : p + 1])  # (N, p + 1, dim)
    jump = np.linalg.norm(bez[:-1, -1] - bez[1:, 0], axis=1)
    if np.any(jump > tol):
        i = int(np.argmax(jump))
        raise GeometryError(f"polynomial_spline: the curve jumps by {jump[i]:.3g} mm at t = {t[i + 1]}")
    bez[:-1, -1] = bez[1:, 0] = 0.5 * (bez[:-1, -1] + bez[1:, 0])
    mult = np.full(n_seg - 1, p)
    smooth = np.ones(n_seg - 1, dtype=bool)
    hmin = np.minimum(h[:-1], h[1:])
    for k in range(1, p + 1):  # k-th derivative at the end of each piece against the next
        m = np.arange(k, n_coef)
        falling = np.array([comb(int(j), k) for j in m], dtype=float)  # m! / ((m - k)! k!)
        left = np.sum(coef[:-1, :, k:] * falling * h[:-1, None, None] ** (m - k), axis=2)
        smooth &= np.linalg.norm(left - coef[1:, :, k], axis=1) * hmin**k <= tol
        mult -= smooth
    knots = np.concatenate([[t[0]] * (p + 1), np.repeat(t[1:-1], p), [t[-1]] * (p + 1)])
    ctrl = np.concatenate([bez[:, :-1].reshape(-1, bez.shape[2]), bez[-1:, -1]])
    curve = NurbsCurve(p, knots, ctrl, np.ones(ctrl.shape[0]))
    if np.any(mult < p):
        reduced = np.concatenate([[t[0]] * (p + 1), np.repeat(t[1:-1], mult), [t[-1]] * (p + 1)])
        try:
            curve = remove_knots(curve, reduced)
        except GeometryError:
            pass  # continuity only within the tolerance: keep the Bezier form, which is exact
    return curve
