"""Rational B-spline (NURBS) curves and surfaces, evaluated with vectorized numpy.

Symbols follow The NURBS Book (Piegl and Tiller, 2nd ed.): degree ``p`` (and ``q``
in v), knot vectors ``U`` and ``V``, control points ``P`` and weights ``w``.
Evaluation is done on homogeneous coordinates ``Pw = (w x, w y, w z, w)`` and the
rational derivatives follow from Algorithm A4.4 (surface) and A4.2 (curve).

Every evaluator works on many parameters at once, on the array basis functions of
:mod:`scanplan.geometry.bspline_basis` (spans by one ``searchsorted``, A2.1; A2.2
and A2.3 over arrays of parameters); the only Python loops run over the degree and
the derivative order.  Parameters outside the domain are clamped to it.

On top of evaluation: unit normals with their limits at degenerate points (poles,
apexes, collapsed edges) and separable evaluation on tensor grids.  Closest points
(The NURBS Book, section 6.1) are in :mod:`scanplan.geometry.projection`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from math import comb

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.bspline_basis import (
    _basis,
    _check_knots,
    _order,
    _params,
    _span_limits,
    basis_function_derivatives,
    find_span,
)

__all__ = [
    "NurbsCurve",
    "NurbsSurface",
    "find_span",
    "basis_function_derivatives",
    "curve_derivatives",
    "curve_points",
    "surface_derivatives",
    "surface_points",
    "surface_normals",
    "surface_grid_derivatives",
]


def _affine_matrix(matrix: np.ndarray, dim: int, what: str) -> np.ndarray:
    mat = np.asarray(matrix, dtype=float)
    if mat.shape != (dim + 1, dim + 1):
        raise GeometryError(f"{what}: expected a ({dim + 1}, {dim + 1}) matrix, got {mat.shape}")
    bottom = np.zeros(dim + 1)
    bottom[-1] = 1.0
    if not np.all(np.isfinite(mat)) or not np.allclose(mat[-1], bottom, rtol=0.0, atol=1e-12):
        raise GeometryError(f"{what}: expected a finite affine matrix with last row {bottom}, got {mat[-1]}")
    return mat


@dataclass(frozen=True, eq=False)
class NurbsCurve:
    """A rational B-spline curve in 2D (parameter space) or 3D (model space).

    Parameters
    ----------
    degree : int
        Degree ``p``.
    knots : (n + p + 1,) float
        Knot vector ``U``, non-decreasing.
    control_points : (n, dim) float
        Control points ``P_i`` (dim 2 or 3; mm in model space).
    weights : (n,) float
        Positive weights ``w_i``.
    """

    degree: int
    knots: np.ndarray
    control_points: np.ndarray
    weights: np.ndarray

    def __post_init__(self) -> None:
        knots = np.ascontiguousarray(self.knots, dtype=float)
        ctrl = np.ascontiguousarray(self.control_points, dtype=float)
        weights = np.ascontiguousarray(self.weights, dtype=float)
        if ctrl.ndim != 2 or ctrl.shape[1] not in (2, 3):
            raise GeometryError(f"NurbsCurve: control points must be (n, 2) or (n, 3), got {ctrl.shape}")
        if weights.shape != (ctrl.shape[0],):
            raise GeometryError(f"NurbsCurve: expected {ctrl.shape[0]} weights, got {weights.shape}")
        # the least weight positive, the largest finite (a NaN fails both comparisons)
        least, largest = np.minimum.reduce(weights, initial=np.inf), np.maximum.reduce(weights, initial=0.0)
        if not (0.0 < least and largest < np.inf and np.isfinite(ctrl).all()):
            raise GeometryError("NurbsCurve: control points must be finite and weights positive")
        degree = int(self.degree)
        _check_knots(knots, degree, ctrl.shape[0], "NurbsCurve")
        for arr in (knots, ctrl, weights):
            arr.setflags(write=False)
        self.__dict__.update(degree=degree, knots=knots, control_points=ctrl, weights=weights)  # past frozen setattr

    @property
    def dim(self) -> int:
        """Dimension of the space the curve lives in (2 or 3)."""
        return self.control_points.shape[1]

    @property
    def domain(self) -> tuple[float, float]:
        """Parameter range ``[U[p], U[n]]``."""
        return float(self.knots[self.degree]), float(self.knots[-self.degree - 1])

    @cached_property
    def homogeneous(self) -> np.ndarray:
        """(n, dim + 1) float: homogeneous control points ``Pw_i = (w_i P_i, w_i)``."""
        pw = np.concatenate([self.control_points * self.weights[:, None], self.weights[:, None]], axis=1)
        pw.setflags(write=False)
        return pw

    @cached_property
    def _pw_columns(self) -> np.ndarray:
        """(dim + 1, n) float: ``homogeneous`` transposed and contiguous, for gathers."""
        return np.ascontiguousarray(self.homogeneous.T)

    @cached_property
    def _limits(self) -> tuple[int, int, float, float]:
        """:func:`_span_limits` of the knot vector."""
        return _span_limits(self.knots, self.degree)

    def points(self, t: np.ndarray) -> np.ndarray:
        """Curve points ``C(t)``, (m, dim); see :func:`curve_points`."""
        return curve_points(self, t)

    def derivatives(self, t: np.ndarray, order: int = 1) -> np.ndarray:
        """Derivatives ``C^(k)(t)``, (m, order + 1, dim); see :func:`curve_derivatives`."""
        return curve_derivatives(self, t, order)

    def transformed(self, matrix: np.ndarray) -> NurbsCurve:
        """The curve moved by an affine map (weights unchanged).

        Parameters
        ----------
        matrix : (dim + 1, dim + 1) float
            Homogeneous affine matrix (4x4 for a 3D curve, 3x3 for a 2D one), mm.
        """
        mat = _affine_matrix(matrix, self.dim, "NurbsCurve.transformed")
        return self.with_control_points(self.control_points @ mat[:-1, :-1].T + mat[:-1, -1])

    def with_control_points(self, control_points: np.ndarray) -> NurbsCurve:
        """This curve's degree, knots and weights with other control points, (n, 2) or (n, 3) float.

        Only the new points are checked: the rest was when this curve was made.
        """
        ctrl = np.ascontiguousarray(control_points, dtype=float)
        n = self.control_points.shape[0]
        if ctrl.ndim != 2 or ctrl.shape[1] not in (2, 3) or ctrl.shape[0] != n:
            raise GeometryError(f"NurbsCurve: control points must be ({n}, 2) or ({n}, 3), got {ctrl.shape}")
        if not np.isfinite(ctrl).all():
            raise GeometryError("NurbsCurve: control points must be finite and weights positive")
        ctrl.setflags(write=False)
        curve = object.__new__(type(self))
        curve.__dict__.update(degree=self.degree, knots=self.knots, control_points=ctrl, weights=self.weights)
        return curve


@dataclass(frozen=True, eq=False)
class NurbsSurface:
    """A rational B-spline surface ``S(u, v)`` in model space (mm).

    Parameters
    ----------
    degree_u, degree_v : int
        Degrees ``p`` and ``q``.
    knots_u : (n_u + p + 1,) float
    knots_v : (n_v + q + 1,) float
    control_points : (n_u, n_v, 3) float, mm
        ``P_ij``; the first index runs along u.
    weights : (n_u, n_v) float
        Positive weights ``w_ij``.
    """

    degree_u: int
    degree_v: int
    knots_u: np.ndarray
    knots_v: np.ndarray
    control_points: np.ndarray
    weights: np.ndarray

    def __post_init__(self) -> None:
        ku = np.ascontiguousarray(self.knots_u, dtype=float)
        kv = np.ascontiguousarray(self.knots_v, dtype=float)
        ctrl = np.ascontiguousarray(self.control_points, dtype=float)
        weights = np.ascontiguousarray(self.weights, dtype=float)
        if ctrl.ndim != 3 or ctrl.shape[2] != 3:
            raise GeometryError(f"NurbsSurface: control points must be (n_u, n_v, 3), got {ctrl.shape}")
        if weights.shape != ctrl.shape[:2]:
            raise GeometryError(f"NurbsSurface: expected weights {ctrl.shape[:2]}, got {weights.shape}")
        if not np.isfinite(ctrl).all() or not np.isfinite(weights).all() or (weights <= 0).any():
            raise GeometryError("NurbsSurface: control points must be finite and weights positive")
        _check_knots(ku, int(self.degree_u), ctrl.shape[0], "NurbsSurface (u)")
        _check_knots(kv, int(self.degree_v), ctrl.shape[1], "NurbsSurface (v)")
        for name, arr in (("knots_u", ku), ("knots_v", kv), ("control_points", ctrl), ("weights", weights)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)
        object.__setattr__(self, "degree_u", int(self.degree_u))
        object.__setattr__(self, "degree_v", int(self.degree_v))

    @property
    def domain(self) -> tuple[float, float, float, float]:
        """Parameter rectangle ``(u0, u1, v0, v1)``."""
        p, q = self.degree_u, self.degree_v
        return (
            float(self.knots_u[p]),
            float(self.knots_u[-p - 1]),
            float(self.knots_v[q]),
            float(self.knots_v[-q - 1]),
        )

    @cached_property
    def homogeneous(self) -> np.ndarray:
        """(n_u, n_v, 4) float: homogeneous control points ``Pw_ij = (w_ij P_ij, w_ij)``."""
        w = self.weights[..., None]
        pw = np.concatenate([self.control_points * w, w], axis=2)
        pw.setflags(write=False)
        return pw

    @cached_property
    def _pw_columns(self) -> np.ndarray:
        """(4, n_u n_v) float: ``homogeneous`` flattened row-major over (i, j), transposed."""
        return np.ascontiguousarray(self.homogeneous.reshape(-1, 4).T)

    @cached_property
    def _tangent_columns(self) -> np.ndarray:
        """Control columns of :func:`scanplan.geometry.tangents.surface_tangents`.

        ``P`` (3, n_u n_v) when every weight is the same (a polynomial surface),
        else ``Pw`` (4, n_u n_v), flattened like :attr:`_pw_columns`.
        """
        if np.all(self.weights == self.weights.flat[0]):
            return np.ascontiguousarray(self.control_points.reshape(-1, 3).T)
        return self._pw_columns

    @cached_property
    def _limits(self) -> tuple[tuple[int, int, float, float], tuple[int, int, float, float]]:
        """:func:`_span_limits` of the u and of the v knot vector."""
        return _span_limits(self.knots_u, self.degree_u), _span_limits(self.knots_v, self.degree_v)

    @property
    def affine_tolerance_mm(self) -> float:
        """Largest distance between the surface and :attr:`affine_map` where that is not None, mm."""
        return 1e-12 * (float(np.abs(self.control_points).max()) + 1.0)

    @cached_property
    def affine_map(self) -> np.ndarray | None:
        """``(3, 3)`` ``[o, a, b]`` with ``S(u, v) = o + a u + b v`` when the surface is affine, else None.

        A polynomial B-spline (all weights equal) with control points
        ``o + a xi_i + b eta_j`` at the Greville abscissae
        ``xi_i = (U_i+1 + ... + U_i+p) / p`` (and ``eta_j``) is that affine
        function (linear precision: ``sum_i xi_i N_i,p(u) = u``); by the
        uniqueness of the B-spline representation that is also the test.  The
        control points may differ from ``o + a xi_i + b eta_j`` by
        :attr:`affine_tolerance_mm`, and the surface (a convex combination of
        them) from the map by as much.  Degree 0 in either direction: None.
        """
        p, q = self.degree_u, self.degree_v
        if p == 0 or q == 0 or not np.all(self.weights == self.weights.flat[0]):
            return None
        xi = np.convolve(self.knots_u, np.ones(p) / p, mode="valid")[1:-1]
        eta = np.convolve(self.knots_v, np.ones(q) / q, mode="valid")[1:-1]
        ctrl = self.control_points
        a = (ctrl[-1, 0] - ctrl[0, 0]) / (xi[-1] - xi[0])
        b = (ctrl[0, -1] - ctrl[0, 0]) / (eta[-1] - eta[0])
        o = ctrl[0, 0] - a * xi[0] - b * eta[0]
        affine = o + xi[:, None, None] * a + eta[None, :, None] * b
        if not np.abs(affine - ctrl).max() <= self.affine_tolerance_mm:
            return None
        out = np.stack([o, a, b])
        out.setflags(write=False)
        return out

    def points(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Surface points ``S(u, v)``, (m, 3) mm; see :func:`surface_points`."""
        return surface_points(self, u, v)

    def derivatives(self, u: np.ndarray, v: np.ndarray, order: int = 1) -> np.ndarray:
        """Partial derivatives, (m, order + 1, order + 1, 3); see :func:`surface_derivatives`."""
        return surface_derivatives(self, u, v, order)

    def normals(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Unit normals ``S_u x S_v / |S_u x S_v|``, (m, 3); see :func:`surface_normals`."""
        return surface_normals(self, u, v)

    def transformed(self, matrix: np.ndarray) -> NurbsSurface:
        """The surface moved by an affine map (weights unchanged).

        Parameters
        ----------
        matrix : (4, 4) float
            Homogeneous affine matrix, mm.
        """
        mat = _affine_matrix(matrix, 3, "NurbsSurface.transformed")
        ctrl = self.control_points @ mat[:3, :3].T + mat[:3, 3]
        return NurbsSurface(self.degree_u, self.degree_v, self.knots_u, self.knots_v, ctrl, self.weights)


_CHUNK = 16384  # curve parameters evaluated together; larger inputs go in blocks of this size
#: surface parameter pairs evaluated together: the blocks of a surface evaluation's gathered control
#: points and basis values then stay in cache (twice as fast as 16384 at order 1 on 60k points)
_SURFACE_CHUNK = 4096


# ---------------------------------------------------------------------------
# Curves (A3.2 on homogeneous points, then A4.2)
# ---------------------------------------------------------------------------


def _rational_curve(aw: np.ndarray) -> np.ndarray:
    """Algorithm A4.2: homogeneous derivatives (K + 1, dim + 1, ...) to (K + 1, dim, ...)."""
    a, w = aw[:, :-1], aw[:, -1:]
    ck = np.empty(a.shape)
    for k in range(aw.shape[0]):
        val = a[k].copy()
        for i in range(1, k + 1):
            val -= comb(k, i) * w[i] * ck[k - i]
        ck[k] = val / w[0]
    return ck


def curve_derivatives(curve: NurbsCurve, t: np.ndarray, order: int = 0) -> np.ndarray:
    """Rational curve derivatives (The NURBS Book, A3.2 on ``Pw`` followed by A4.2).

    Parameters
    ----------
    curve : NurbsCurve
    t : (m,) float
        Parameters; clamped to ``curve.domain``.
    order : int
        Highest derivative.

    Returns
    -------
    ders : (m, order + 1, dim) float
        ``ders[:, k]`` = ``d^k C / dt^k`` (mm / parameter^k in model space).
    """
    return _curve_ders(curve, _params(t, "curve_derivatives"), _order(order, "curve_derivatives"))


def _curve_ders(curve: NurbsCurve, t: np.ndarray, order: int) -> np.ndarray:
    """A3.2 on ``Pw`` and A4.2 for parameters ``t``: (m, order + 1, dim)."""
    if t.size > _CHUNK:
        starts = range(0, t.size, _CHUNK)
        return np.concatenate([_curve_ders(curve, t[i : i + _CHUNK], order) for i in starts])
    p = curve.degree
    first, nders = _basis(curve.knots, p, t, order, curve._limits)
    columns = curve._pw_columns  # (dim + 1, n)
    # all p + 1 control columns of every parameter in one gather: (dim + 1, p + 1, m)
    gathered = columns.take(first[None, :] + np.arange(p + 1)[:, None], axis=1)
    aw = nders[:, 0, None, :] * gathered[None, :, 0]
    for a in range(1, p + 1):
        aw += nders[:, a, None, :] * gathered[None, :, a]
    if order == 0:
        return np.ascontiguousarray((aw[0, :-1] / aw[0, -1:]).T)[:, None, :]
    return np.ascontiguousarray(np.moveaxis(_rational_curve(aw), -1, 0))


def curve_points(curve: NurbsCurve, t: np.ndarray) -> np.ndarray:
    """Curve points ``C(t)`` (The NURBS Book, A4.1).

    Parameters
    ----------
    curve : NurbsCurve
    t : (m,) float
        Parameters; clamped to ``curve.domain``.

    Returns
    -------
    points : (m, dim) float
    """
    return curve_derivatives(curve, t, 0)[:, 0]


# ---------------------------------------------------------------------------
# Surfaces (A3.6 on homogeneous points, then A4.4)
# ---------------------------------------------------------------------------


def _rational_surface(aw: np.ndarray, total: int | None = None) -> np.ndarray:
    """Algorithm A4.4: homogeneous derivatives (K + 1, L + 1, 4, ...) to (K + 1, L + 1, 3, ...).

    Every ``(k, l)`` with ``k <= K`` and ``l <= L`` is filled, mixed orders included;
    with ``total``, only those with ``k + l <= total`` (they do not depend on the
    others) and the rest are NaN.
    """
    a, w = aw[:, :, :-1], aw[:, :, -1:]
    skl = np.empty(a.shape)
    for k in range(aw.shape[0]):
        for l in range(aw.shape[1]):
            if total is not None and k + l > total:
                skl[k, l] = np.nan
                continue
            val = a[k, l].copy()
            for j in range(1, l + 1):
                val -= comb(l, j) * w[0, j] * skl[k, l - j]
            for i in range(1, k + 1):
                val -= comb(k, i) * w[i, 0] * skl[k - i, l]
                for j in range(1, l + 1):
                    val -= comb(k, i) * comb(l, j) * w[i, j] * skl[k - i, l - j]
            skl[k, l] = val / w[0, 0]
    return skl


def _surface_ders(
    surface: NurbsSurface, u: np.ndarray, v: np.ndarray, order: int, total: int | None = None
) -> np.ndarray:
    """A3.6 on ``Pw`` and A4.4 for scattered (u, v): (m, order + 1, order + 1, 3).

    With ``total`` only the derivatives with ``k + l <= total`` are computed (the
    others are NaN).
    """
    if u.size > _SURFACE_CHUNK:  # blocks that stay in cache, and bounded memory
        step = _SURFACE_CHUNK
        blocks = [_surface_ders(surface, u[i : i + step], v[i : i + step], order, total) for i in range(0, u.size, step)]
        return np.concatenate(blocks)
    p, q = surface.degree_u, surface.degree_v
    limits_u, limits_v = surface._limits
    iu, nu = _basis(surface.knots_u, p, u, order, limits_u)
    iv, nv = _basis(surface.knots_v, q, v, order, limits_v)
    n_v = surface.weights.shape[1]
    columns = surface._pw_columns  # (4, n_u n_v)
    # the (p + 1) x (q + 1) control columns of every parameter pair in one gather: (4, p + 1, q + 1, m)
    start = (iu[None, :] + np.arange(p + 1)[:, None]) * n_v + iv[None, :]
    gathered = columns.take(start[:, None, :] + np.arange(q + 1)[None, :, None], axis=1)
    aw = _contract_gathered(nu, nv, gathered, p, q)
    if order == 0:
        return np.ascontiguousarray((aw[0, 0, :3] / aw[0, 0, 3:]).T)[:, None, None, :]
    return np.ascontiguousarray(np.moveaxis(_rational_surface(aw, total), -1, 0))


def _contract_gathered(nu: np.ndarray, nv: np.ndarray, gathered: np.ndarray, p: int, q: int) -> np.ndarray:
    """The sums of A3.6 over gathered control columns: ``Aw[k, l] = sum_a N_a^(k)(u) sum_b N_b^(l)(v) Pw[a, b]``.

    ``nu`` (K + 1, p + 1, m), ``nv`` (L + 1, q + 1, m), ``gathered`` (4, p + 1, q + 1, m);
    returns (K + 1, L + 1, 4, m), the terms added in order of ``b`` then ``a``."""
    rows = nv[:, 0, None, None, :] * gathered[None, :, :, 0]  # (L + 1, 4, p + 1, m)
    for b in range(1, q + 1):
        rows += nv[:, b, None, None, :] * gathered[None, :, :, b]
    aw = nu[:, 0, None, None, :] * rows[None, :, :, 0]  # (K + 1, L + 1, 4, m)
    for a in range(1, p + 1):
        aw += nu[:, a, None, None, :] * rows[None, :, :, a]
    return aw


def surface_derivatives(surface: NurbsSurface, u: np.ndarray, v: np.ndarray, order: int = 1) -> np.ndarray:
    """Rational surface partial derivatives (The NURBS Book, A3.6 on ``Pw`` then A4.4).

    Parameters
    ----------
    surface : NurbsSurface
    u, v : (m,) float
        Scattered parameter pairs; clamped to ``surface.domain``.
    order : int
        Highest derivative order in each of u and v.

    Returns
    -------
    ders : (m, order + 1, order + 1, 3) float, mm / parameter^(k + l)
        ``ders[:, k, l]`` = ``d^(k+l) S / du^k dv^l`` for every ``k, l <= order``
        (mixed terms with ``k + l > order`` included).
    """
    u = _params(u, "surface_derivatives (u)")
    v = _params(v, "surface_derivatives (v)")
    if u.shape != v.shape:
        raise GeometryError(
            f"surface_derivatives: u and v must have equal shapes, got {u.shape} and {v.shape}"
        )
    return _surface_ders(surface, u, v, _order(order, "surface_derivatives"))


def surface_points(surface: NurbsSurface, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Surface points ``S(u, v)`` (The NURBS Book, A4.3).

    Parameters
    ----------
    surface : NurbsSurface
    u, v : (m,) float
        Parameter pairs; clamped to ``surface.domain``.

    Returns
    -------
    points : (m, 3) float, mm
    """
    return surface_derivatives(surface, u, v, 0)[:, 0, 0]


def _dense_basis(knots: np.ndarray, p: int, t: np.ndarray, order: int, limits: tuple) -> np.ndarray:
    """(order + 1, len(t), n) basis-derivative matrices, zero outside the non-zero band."""
    first, nders = _basis(knots, p, t, order, limits)
    dense = np.zeros((order + 1, t.size, knots.size - p - 1))
    rows = np.arange(t.size)
    for a in range(p + 1):
        dense[:, rows, first + a] = nders[:, a, :]
    return dense


def surface_grid_derivatives(
    surface: NurbsSurface, us: np.ndarray, vs: np.ndarray, order: int = 1
) -> np.ndarray:
    """Partial derivatives on the tensor grid ``us x vs`` (A3.6 / A4.4, separable form).

    The u and v basis functions are computed once per grid line and contracted with
    the homogeneous control net as two matrix products, which is much faster than
    scattered evaluation of the same points.

    Parameters
    ----------
    surface : NurbsSurface
    us : (a,) float
    vs : (b,) float
        Grid lines; clamped to ``surface.domain``.
    order : int
        Highest derivative order in each of u and v.

    Returns
    -------
    ders : (a, b, order + 1, order + 1, 3) float, mm / parameter^(k + l)
        ``ders[i, j, k, l]`` = ``d^(k+l) S / du^k dv^l`` at ``(us[i], vs[j])``.
    """
    us = _params(us, "surface_grid_derivatives (us)")
    vs = _params(vs, "surface_grid_derivatives (vs)")
    order = _order(order, "surface_grid_derivatives")
    bu = _dense_basis(surface.knots_u, surface.degree_u, us, order, surface._limits[0])  # (K, a, n_u)
    bv = _dense_basis(surface.knots_v, surface.degree_v, vs, order, surface._limits[1])  # (L, b, n_v)
    pw = surface.homogeneous
    n_u, n_v = pw.shape[:2]
    half = (bu @ pw.reshape(n_u, -1)).reshape(order + 1, us.size, n_v, 4).transpose(0, 3, 1, 2)
    aw = half[:, None] @ bv.transpose(0, 2, 1)[None, :, None]  # (K, L, 4, a, b)
    return np.ascontiguousarray(np.moveaxis(_rational_surface(aw), (0, 1, 2), (2, 3, 4)))


# ---------------------------------------------------------------------------
# Normals
# ---------------------------------------------------------------------------

_DEGENERATE = 1e-8  # |S_u x S_v| below this fraction of (|S_u| + |S_v|)^2 counts as degenerate


def _unit_or_nan(vec: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """Normalize rows of ``vec``; rows shorter than ``_DEGENERATE * scale`` become NaN."""
    length = np.linalg.norm(vec, axis=-1)
    good = length > _DEGENERATE * scale
    out = np.full(vec.shape, np.nan)
    out[good] = vec[good] / length[good, None]
    return out


def surface_normals(surface: NurbsSurface, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Unit normals ``N = S_u x S_v / |S_u x S_v|`` from the first derivatives (A4.4).

    Where the surface is degenerate (the pole of a sphere, the apex of a cone, a
    collapsed edge: ``|S_u x S_v|`` vanishes) the limit normal is returned: the
    first-order Taylor term ``d(S_u x S_v)`` taken towards the inside of the domain,

        ``N ~ du (S_uu x S_v + S_u x S_uv) + dv (S_uv x S_v + S_u x S_vv)``,

    and, where that vanishes too, the normal at points moved slightly inwards.

    Parameters
    ----------
    surface : NurbsSurface
    u, v : (m,) float
        Parameter pairs; clamped to ``surface.domain``.

    Returns
    -------
    normals : (m, 3) float
        Unit vectors, never NaN.
    """
    ders = surface_derivatives(surface, u, v, 1)
    su, sv = ders[:, 1, 0], ders[:, 0, 1]
    scale = (np.linalg.norm(su, axis=1) + np.linalg.norm(sv, axis=1)) ** 2
    normals = _unit_or_nan(np.cross(su, sv), scale)
    bad = np.flatnonzero(np.isnan(normals[:, 0]))
    if bad.size:
        normals[bad] = _limit_normals(surface, np.ravel(u)[bad].astype(float), np.ravel(v)[bad].astype(float))
    return normals


def _limit_normals(surface: NurbsSurface, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Limit normals at degenerate points, approached from the domain centre's side."""
    u0, u1, v0, v1 = surface.domain
    u = np.clip(u, u0, u1)
    v = np.clip(v, v0, v1)
    du = 0.5 * (u0 + u1) - u
    dv = 0.5 * (v0 + v1) - v
    centre = (np.abs(du) < 1e-12 * (u1 - u0)) & (np.abs(dv) < 1e-12 * (v1 - v0))
    du = np.where(centre, 0.5 * (u1 - u0), du)
    dv = np.where(centre, 0.5 * (v1 - v0), dv)
    d = _surface_ders(surface, u, v, 2, total=2)
    su, sv, suu, suv, svv = d[:, 1, 0], d[:, 0, 1], d[:, 2, 0], d[:, 1, 1], d[:, 0, 2]
    first = du[:, None] * (np.cross(suu, sv) + np.cross(su, suv)) + dv[:, None] * (
        np.cross(suv, sv) + np.cross(su, svv)
    )
    # size of the terms that make up ``first``, to judge whether it vanishes as well
    dsu = np.linalg.norm(du[:, None] * suu + dv[:, None] * suv, axis=1)
    dsv = np.linalg.norm(du[:, None] * suv + dv[:, None] * svv, axis=1)
    scale = (dsu + np.linalg.norm(su, axis=1)) * (dsv + np.linalg.norm(sv, axis=1))
    normals = _unit_or_nan(first, np.maximum(scale, np.finfo(float).tiny))
    for step in (1e-7, 1e-5, 1e-3, 1e-1):
        bad = np.isnan(normals[:, 0])
        if not bad.any():
            break
        uu, vv = u[bad] + step * du[bad], v[bad] + step * dv[bad]
        dd = _surface_ders(surface, uu, vv, 1)
        s_u, s_v = dd[:, 1, 0], dd[:, 0, 1]
        sc = (np.linalg.norm(s_u, axis=1) + np.linalg.norm(s_v, axis=1)) ** 2
        normals[bad] = _unit_or_nan(np.cross(s_u, s_v), sc)
    bad = np.isnan(normals[:, 0])
    if bad.any():
        raise GeometryError(
            f"surface_normals: the surface has no tangent plane near {bad.sum()} of the points "
            f"(first at u={u[bad][0]:.6g}, v={v[bad][0]:.6g})"
        )
    return normals
