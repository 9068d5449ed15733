"""Points and first derivatives of a NURBS surface at many scattered parameters, components first.

Newton's method on rays (:func:`scanplan.accuracy.ray_newton`) evaluates
``S, S_u, S_v`` of one surface at hundreds of thousands of parameter pairs, a
few times each; :func:`surface_tangents` does exactly that work (no mixed
derivative, no derivative table) with the arithmetic on contiguous rows of x,
y and z, and :func:`normals_from_tangents` turns the derivatives it returned
into unit normals by the rule of :func:`scanplan.geometry.nurbs.surface_normals`.
Symbols follow The NURBS Book (Piegl and Tiller, 2nd ed.), as in
:mod:`scanplan.geometry.nurbs`, whose span search (A2.1) and basis functions
(A2.2) this module builds on.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.bspline_basis import _KNOT_OFFSETS, _basis_values, _params, _spans
from scanplan.geometry.nurbs import _DEGENERATE, NurbsSurface, _limit_normals

__all__ = ["surface_tangents", "normals_from_tangents"]


def _basis_first(
    knots: np.ndarray, p: int, t: np.ndarray, limits: tuple
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Non-zero basis functions and first derivatives: first index (m,), N and N' (p + 1, m).

    A2.2 gives the degree ``p - 1`` functions of the span; one more step of the
    recurrence (eq. 2.5) gives ``N_{i,p}`` and eq. 2.7 gives
    ``N'_{i,p} = p (N_{i,p-1} / (U_{i+p} - U_i) - N_{i+1,p-1} / (U_{i+p+1} - U_{i+1}))``
    from the same quotients.  Equal to A2.3 with ``order`` 1, to rounding.
    """
    t = np.minimum(np.maximum(t, limits[2]), limits[3])
    span = _spans(knots, p, t, limits)
    m = t.size
    if p == 0:
        return span, np.ones((1, m)), np.zeros((1, m))
    lower = _basis_values(knots, p - 1, span, t)  # N_{span-p+1+r, p-1}, r = 0..p-1: (p, m)
    offsets = _KNOT_OFFSETS[p] if p < len(_KNOT_OFFSETS) else np.arange(1 - p, p + 1)[:, None]
    near = knots[span[None, :] + offsets]  # U[span + 1 - p + k], k = 0..2p-1
    temp = lower / (near[p:] - near[:p])  # N_{i,p-1} / (U_{i+p} - U_i)
    n = np.empty((p + 1, m))
    dn = np.empty((p + 1, m))
    np.multiply(near[p:] - t, temp, out=n[:p])
    n[p] = 0.0
    n[1:] += (t - near[:p]) * temp
    np.multiply(temp, -float(p), out=dn[:p])
    dn[p] = 0.0
    dn[1:] += float(p) * temp
    return span - p, n, dn


_TANGENT_CHUNK = 8192  # parameters per block of surface_tangents (the gathered controls stay in cache)


def surface_tangents(surface: NurbsSurface, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Points and first partial derivatives, components first: ``[S, S_u, S_v]`` (A3.6 on ``Pw`` and A4.4).

    The same values as ``surface_derivatives(surface, u, v, 1)`` (to rounding),
    without the mixed derivative and laid out for vector arithmetic on the
    components: for the many points of one surface that Newton's method on
    rays evaluates.  The basis derivatives come from :func:`_basis_first`;
    surfaces whose weights are all equal are evaluated as polynomial ones
    (``S = sum N_i N_j P_ij``), rational ones as ``S = A / w``,
    ``S_u = (A_u - w_u S) / w`` (A4.4 at order 1).

    Parameters
    ----------
    surface : NurbsSurface
    u, v : (m,) float
        Parameter pairs, finite; clamped to ``surface.domain``.

    Returns
    -------
    (3, 3, m) float
        ``[0]`` the points (mm), ``[1]`` ``dS/du`` and ``[2]`` ``dS/dv`` (mm / parameter),
        each as x, y, z rows.
    """
    u = _params(u, "surface_tangents (u)")
    v = _params(v, "surface_tangents (v)")
    if u.shape != v.shape:
        raise GeometryError(f"surface_tangents: u and v must have equal shapes, got {u.shape} and {v.shape}")
    out = np.empty((3, 3, u.size))
    for i in range(0, u.size, _TANGENT_CHUNK):
        sl = slice(i, i + _TANGENT_CHUNK)
        _tangents_block(surface, u[sl], v[sl], out[:, :, sl])
    return out


def _tangents_block(surface: NurbsSurface, u: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """:func:`surface_tangents` of one block, written into ``out`` (3, 3, m)."""
    p, q = surface.degree_u, surface.degree_v
    limits_u, limits_v = surface._limits
    iu, nu, dnu = _basis_first(surface.knots_u, p, u, limits_u)
    iv, nv, dnv = _basis_first(surface.knots_v, q, v, limits_v)
    columns = surface._tangent_columns  # (3 or 4, n_u n_v)
    n_v = surface.weights.shape[1]
    k = columns.shape[0]
    base = iu * n_v + iv
    a = np.zeros((k, u.size))
    au = np.zeros((k, u.size))
    av = np.zeros((k, u.size))
    row = np.empty((k, u.size))
    row_v = np.empty((k, u.size))
    for i in range(p + 1):
        # inner sums of A3.6 over j for the control row i, then the outer sum over i
        row.fill(0.0)
        row_v.fill(0.0)
        for j in range(q + 1):
            ctrl = columns.take(base + (i * n_v + j), axis=1)
            row += nv[j] * ctrl
            row_v += dnv[j] * ctrl
        a += nu[i] * row
        au += dnu[i] * row
        av += nu[i] * row_v
    if k == 3:
        out[0], out[1], out[2] = a, au, av
        return
    w = a[3]
    np.divide(a[:3], w, out=out[0])
    np.divide(au[:3] - au[3] * out[0], w, out=out[1])
    np.divide(av[:3] - av[3] * out[0], w, out=out[2])


def normals_from_tangents(
    surface: NurbsSurface, u: np.ndarray, v: np.ndarray, su: np.ndarray, sv: np.ndarray
) -> np.ndarray:
    """:func:`scanplan.geometry.nurbs.surface_normals` from first derivatives already evaluated at ``(u, v)``.

    The same rule: ``S_u x S_v`` normalized, and the limit normal where it is
    degenerate (evaluated here for those points only).

    Parameters
    ----------
    surface : NurbsSurface
    u, v : (m,) float
        The parameters at which ``su`` and ``sv`` were evaluated.
    su, sv : (3, m) float
        ``dS/du`` and ``dS/dv`` there, components first (as :func:`surface_tangents` gives them).

    Returns
    -------
    normals : (3, m) float
        Unit vectors, components first, never NaN.
    """
    n = np.empty(su.shape)
    n[0] = su[1] * sv[2] - su[2] * sv[1]
    n[1] = su[2] * sv[0] - su[0] * sv[2]
    n[2] = su[0] * sv[1] - su[1] * sv[0]
    length = np.sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2])
    scale = np.sqrt(su[0] * su[0] + su[1] * su[1] + su[2] * su[2])
    scale += np.sqrt(sv[0] * sv[0] + sv[1] * sv[1] + sv[2] * sv[2])
    good = length > _DEGENERATE * (scale * scale)
    with np.errstate(divide="ignore", invalid="ignore"):
        n /= length
    bad = np.flatnonzero(~good)
    if bad.size:
        uu = np.asarray(u, dtype=float)[bad]
        vv = np.asarray(v, dtype=float)[bad]
        n[:, bad] = _limit_normals(surface, uu, vv).T
    return n
