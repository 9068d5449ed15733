"""Exact refinement of B-spline curves and surfaces (The NURBS Book, chapter 5).

Every operation here changes the representation of a curve or surface and leaves
its geometry unchanged: knot insertion (Algorithm A5.1), knot refinement (the
result of A5.4, computed as successive A5.1 insertions), knot removal, degree
elevation (by Bezier decomposition, Sec. 5.5 and eq. 5.36, followed by knot
removal), exact extraction of a sub-curve or sub-patch, affine
reparametrization and reversal.

The functions here validate their input and apply the array kernels of
:mod:`scanplan.geometry.bspline_kernels` to the homogeneous control points
``Pw = (w P, w)``, so every operation is exact for rational curves too; a
surface operation in u (or v) is one curve operation on the rows (columns) of
its control net.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.bspline_kernels import _distinct, _elevate, _extract, _insert, _is_clamped, _refine, _remove
from scanplan.geometry.nurbs import NurbsCurve, NurbsSurface

__all__ = [
    "insert_knot", "refine_knots", "remove_knots", "refinement_matrix", "elevate_degree",
    "extract_curve", "split_curve", "reparametrize", "reverse_curve", "make_compatible",
    "curve_from_polyline", "insert_knot_surface", "refine_knots_surface", "elevate_degree_surface",
    "extract_surface", "reparametrize_surface", "reverse_surface", "swap_uv",
]

_SNAP = 1e-12  # parameters this close (relative to the domain length) to a knot are that knot


def refinement_matrix(degree: int, knots: np.ndarray, new_knots: np.ndarray) -> np.ndarray:
    """The linear map from control points to control points after knot insertion.

    Refining ``knots`` by ``new_knots`` (The NURBS Book, A5.4) turns control points
    ``P`` into ``Q = T P``; this returns ``T``.

    Parameters
    ----------
    degree : int
        Degree ``p``.
    knots : (n + p + 1,) float
        Knot vector ``U``.
    new_knots : (r,) float
        Knots to insert (the vector ``X`` of A5.4), inside ``[U[p], U[n]]``.

    Returns
    -------
    T : (n + r, n) float
        Rows sum to one; each row has at most ``p + 1`` non-zeros.
    """
    knots = np.asarray(knots, dtype=float)
    p = int(degree)
    n = knots.size - p - 1
    if p < 1 or n < p + 1:
        raise GeometryError(f"refinement_matrix: expected degree >= 1 and >= {p + 1} control points, got {n}")
    new = _check_new_knots(knots, p, new_knots, "refinement_matrix")
    return _refine(p, knots, np.eye(n), new)[1]


# ---------------------------------------------------------------------------
# Validation and conversion helpers
# ---------------------------------------------------------------------------


def _curve(curve: NurbsCurve, what: str) -> NurbsCurve:
    if not isinstance(curve, NurbsCurve):
        raise GeometryError(f"{what}: expected a NurbsCurve, got {type(curve).__name__}")
    return curve


def _surface(surface: NurbsSurface, what: str) -> NurbsSurface:
    if not isinstance(surface, NurbsSurface):
        raise GeometryError(f"{what}: expected a NurbsSurface, got {type(surface).__name__}")
    return surface


def _scalar(value: float, what: str) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"{what}: expected a number, got {value!r}") from exc
    if not np.isfinite(x):
        raise GeometryError(f"{what}: expected a finite number, got {x}")
    return x


def _count(value: int, what: str) -> int:
    if int(value) != value or value < 0:
        raise GeometryError(f"{what}: expected an integer >= 0, got {value!r}")
    return int(value)


def _snap_many(knots: np.ndarray, p: int, values: np.ndarray, what: str) -> np.ndarray:
    """Check parameters lie in the domain; move those within rounding of a knot onto it."""
    lo, hi = float(knots[p]), float(knots[knots.size - p - 1])
    tol = _SNAP * (hi - lo)
    bad = (values < lo - tol) | (values > hi + tol)
    if np.any(bad):
        raise GeometryError(f"{what}: parameter {values[bad][0]} outside the domain [{lo}, {hi}]")
    nearest = knots[np.argmin(np.abs(knots[None, :] - values[:, None]), axis=1)]
    out = np.where(np.abs(nearest - values) <= tol, nearest, values)
    return np.clip(out, lo, hi)


def _snap(knots: np.ndarray, p: int, t: float, what: str) -> float:
    return float(_snap_many(knots, p, np.array([t]), what)[0])


def _check_new_knots(knots: np.ndarray, p: int, new_knots: np.ndarray, what: str) -> np.ndarray:
    new = np.atleast_1d(np.asarray(new_knots, dtype=float))
    if new.ndim != 1 or not np.all(np.isfinite(new)):
        raise GeometryError(f"{what}: expected a 1-D array of finite knots, got shape {new.shape}")
    if new.size == 0:
        return new
    new = _snap_many(knots, p, new, what)
    values, counts = _distinct(new)
    have = np.count_nonzero(knots[None, :] == values[:, None], axis=1)
    over = have + counts > p
    if np.any(over):
        raise GeometryError(
            f"{what}: knot {values[over][0]} has multiplicity {have[over][0]}; inserting it "
            f"{counts[over][0]} more times would exceed the degree {p}"
        )
    return new


def _homogeneous_curve(curve: NurbsCurve) -> np.ndarray:
    return np.concatenate([curve.control_points * curve.weights[:, None], curve.weights[:, None]], axis=1)


def _curve_from(p: int, knots: np.ndarray, pw: np.ndarray) -> NurbsCurve:
    w = pw[:, -1]
    return NurbsCurve(p, knots, pw[:, :-1] / w[:, None], w)


def _homogeneous_surface(surface: NurbsSurface) -> np.ndarray:
    w = surface.weights[..., None]
    return np.concatenate([surface.control_points * w, w], axis=2)


def _surface_from(p: int, q: int, ku: np.ndarray, kv: np.ndarray, pw: np.ndarray) -> NurbsSurface:
    w = pw[..., -1]
    return NurbsSurface(p, q, ku, kv, pw[..., :-1] / w[..., None], w)


def _direction(direction: str, what: str) -> str:
    if direction not in ("u", "v"):
        raise GeometryError(f"{what}: expected direction 'u' or 'v', got {direction!r}")
    return direction


def _along(surface: NurbsSurface, direction: str, kernel) -> NurbsSurface:
    """Apply ``kernel(p, knots, pw (n, k)) -> (p', knots', pw')`` along u or v of a surface."""
    pw = _homogeneous_surface(surface)
    if direction == "v":
        pw = pw.transpose(1, 0, 2)
        p, knots = surface.degree_v, surface.knots_v
    else:
        p, knots = surface.degree_u, surface.knots_u
    n, m, k = pw.shape
    p2, knots2, flat = kernel(p, knots, pw.reshape(n, m * k))
    out = flat.reshape(-1, m, k)
    if direction == "v":
        return _surface_from(surface.degree_u, p2, surface.knots_u, knots2, out.transpose(1, 0, 2))
    return _surface_from(p2, surface.degree_v, knots2, surface.knots_v, out)


# ---------------------------------------------------------------------------
# Curves
# ---------------------------------------------------------------------------


def insert_knot(curve: NurbsCurve, t: float, times: int = 1) -> NurbsCurve:
    """Insert the knot ``t`` ``times`` times (The NURBS Book, Algorithm A5.1).

    Parameters
    ----------
    curve : NurbsCurve
    t : float
        Knot value inside ``curve.domain``; a value within 1e-12 of the domain
        length of an existing knot is taken as that knot.
    times : int
        How many times; the multiplicity may not exceed the degree.

    Returns
    -------
    NurbsCurve
        The same curve with ``times`` more control points.
    """
    curve = _curve(curve, "insert_knot")
    p, knots = curve.degree, curve.knots
    t = _snap(knots, p, _scalar(t, "insert_knot"), "insert_knot")
    r = _count(times, "insert_knot")
    s = int(np.count_nonzero(knots == t))
    if s + r > p:
        raise GeometryError(
            f"insert_knot: knot {t} has multiplicity {s}; inserting it {r} more times would exceed "
            f"the degree {p}"
        )
    return _curve_from(p, *_insert(p, knots, _homogeneous_curve(curve), t, r))


def refine_knots(curve: NurbsCurve, new_knots: np.ndarray) -> NurbsCurve:
    """Insert many knots at once (knot refinement, The NURBS Book, Algorithm A5.4).

    Parameters
    ----------
    curve : NurbsCurve
    new_knots : (r,) float
        The vector ``X`` of A5.4, repeats allowed, inside ``curve.domain``.

    Returns
    -------
    NurbsCurve
        The same curve over the merged knot vector.
    """
    curve = _curve(curve, "refine_knots")
    new = _check_new_knots(curve.knots, curve.degree, new_knots, "refine_knots")
    return _curve_from(curve.degree, *_refine(curve.degree, curve.knots, _homogeneous_curve(curve), new))


def remove_knots(curve: NurbsCurve, knots: np.ndarray) -> NurbsCurve:
    """The same curve over a coarser knot vector (exact knot removal).

    The new control points interpolate the curve at the Greville abscissae of
    ``knots`` (a banded, regular system); this reproduces the curve whenever it
    lies in the coarser spline space, which is checked.

    Parameters
    ----------
    curve : NurbsCurve
        Clamped.
    knots : (m + p + 1,) float
        Clamped target knot vector over the same domain, contained (as a multiset)
        in ``curve.knots``.

    Returns
    -------
    NurbsCurve

    Raises
    ------
    GeometryError
        When the curve is not in the coarser space (relative residual above 1e-9).
    """
    curve = _curve(curve, "remove_knots")
    p = curve.degree
    target = np.asarray(knots, dtype=float)
    if not _is_clamped(p, curve.knots) or target.ndim != 1 or target.size < 2 * p + 2 or not _is_clamped(p, target):
        raise GeometryError(f"remove_knots: expected a clamped curve and a clamped target of >= {2 * p + 2} knots")
    if (target[0], target[-1]) != (curve.knots[0], curve.knots[-1]):
        raise GeometryError(f"remove_knots: the target spans [{target[0]}, {target[-1]}], the curve {curve.domain}")
    removed = _remove(p, target, curve.knots, _homogeneous_curve(curve))
    if removed is None:
        raise GeometryError("remove_knots: the curve does not lie in the spline space of the target knots")
    return _curve_from(p, *removed)


def elevate_degree(curve: NurbsCurve, times: int = 1) -> NurbsCurve:
    """Raise the degree by ``times`` without changing the curve (The NURBS Book, Sec. 5.5).

    The curve is decomposed into Bezier segments, each segment is elevated with
    eq. 5.36, and the interior knots are removed again down to their original
    multiplicity plus ``times``, so the continuity at every knot is kept.

    Parameters
    ----------
    curve : NurbsCurve
    times : int
        Degree increase ``t >= 0``.

    Returns
    -------
    NurbsCurve
        Degree ``p + t``, clamped, over the same domain.
    """
    curve = _curve(curve, "elevate_degree")
    t = _count(times, "elevate_degree")
    if t == 0:
        return curve
    p = curve.degree
    knots, pw = _elevate(p, curve.knots, _homogeneous_curve(curve), t)
    return _curve_from(p + t, knots, pw)


def extract_curve(curve: NurbsCurve, t0: float, t1: float) -> NurbsCurve:
    """The exact piece of a curve over ``[t0, t1]``, clamped, by knot insertion (A5.1).

    Parameters
    ----------
    curve : NurbsCurve
    t0, t1 : float
        ``t0 < t1`` inside ``curve.domain``; the piece keeps the curve's parameter.

    Returns
    -------
    NurbsCurve
        Domain ``[t0, t1]``, end knots of multiplicity ``p + 1``.
    """
    curve = _curve(curve, "extract_curve")
    p, knots = curve.degree, curve.knots
    t0 = _snap(knots, p, _scalar(t0, "extract_curve (t0)"), "extract_curve (t0)")
    t1 = _snap(knots, p, _scalar(t1, "extract_curve (t1)"), "extract_curve (t1)")
    if not t0 < t1:
        raise GeometryError(f"extract_curve: expected t0 < t1, got [{t0}, {t1}]")
    return _curve_from(p, *_extract(p, knots, _homogeneous_curve(curve), t0, t1))


def split_curve(curve: NurbsCurve, t: float) -> tuple[NurbsCurve, NurbsCurve]:
    """Split a curve at ``t`` into its exact pieces over ``[t_start, t]`` and ``[t, t_end]``.

    Parameters
    ----------
    curve : NurbsCurve
    t : float
        Strictly inside ``curve.domain``.

    Returns
    -------
    (NurbsCurve, NurbsCurve)
    """
    curve = _curve(curve, "split_curve")
    lo, hi = curve.domain
    t = _snap(curve.knots, curve.degree, _scalar(t, "split_curve"), "split_curve")
    if not lo < t < hi:
        raise GeometryError(f"split_curve: expected a parameter strictly inside ({lo}, {hi}), got {t}")
    return extract_curve(curve, lo, t), extract_curve(curve, t, hi)


def _affine_knots(knots: np.ndarray, p: int, t0: float, t1: float, what: str) -> np.ndarray:
    if not t1 > t0:
        raise GeometryError(f"{what}: expected an increasing range, got [{t0}, {t1}]")
    lo, hi = float(knots[p]), float(knots[knots.size - p - 1])
    out = t0 + (knots - lo) * ((t1 - t0) / (hi - lo))
    out[knots == lo] = t0
    out[knots == hi] = t1
    return np.maximum.accumulate(out)


def reparametrize(curve: NurbsCurve, t0: float, t1: float) -> NurbsCurve:
    """The same curve with its domain mapped affinely onto ``[t0, t1]``.

    ``C'(s) = C(a + (s - t0) (b - a) / (t1 - t0))`` for the old domain ``[a, b]``:
    the knot vector is mapped by the same affine function, control points and
    weights are kept.

    Parameters
    ----------
    curve : NurbsCurve
    t0, t1 : float
        New domain, ``t0 < t1``.
    """
    curve = _curve(curve, "reparametrize")
    t0, t1 = _scalar(t0, "reparametrize (t0)"), _scalar(t1, "reparametrize (t1)")
    knots = _affine_knots(curve.knots, curve.degree, t0, t1, "reparametrize")
    return NurbsCurve(curve.degree, knots, curve.control_points, curve.weights)


def reverse_curve(curve: NurbsCurve) -> NurbsCurve:
    """The same curve run backwards over the same domain: ``C'(t) = C(a + b - t)``."""
    curve = _curve(curve, "reverse_curve")
    lo, hi = curve.domain
    knots = (lo + hi) - curve.knots[::-1]
    return NurbsCurve(curve.degree, knots, curve.control_points[::-1], curve.weights[::-1])


def make_compatible(
    curves: list[NurbsCurve] | tuple[NurbsCurve, ...], domain: tuple[float, float] = (0.0, 1.0)
) -> list[NurbsCurve]:
    """Bring curves to one degree, one domain and one knot vector (for ruled and lofted surfaces).

    Each curve is clamped (A5.1), reparametrized affinely onto ``domain``, raised to
    the highest degree among them (Sec. 5.5), and refined (A5.4) by the knots the
    others have, each distinct knot taking the largest multiplicity found.  Knots of
    different curves closer than 1e-12 of the domain length are merged (moving a
    knot by that little changes the curve by rounding only).

    Parameters
    ----------
    curves : sequence of NurbsCurve
        At least one, all of the same dimension.
    domain : (2,) float
        The common parameter range.

    Returns
    -------
    list of NurbsCurve
        Same degree, same knot vector, same number of control points; each traces
        the same points as its input, with its parameter mapped affinely.
    """
    curves = [_curve(c, "make_compatible") for c in curves]
    if not curves:
        raise GeometryError("make_compatible: expected at least one curve, got none")
    dims = {c.dim for c in curves}
    if len(dims) != 1:
        raise GeometryError(f"make_compatible: expected curves of one dimension, got {sorted(dims)}")
    t0, t1 = _scalar(domain[0], "make_compatible (domain)"), _scalar(domain[1], "make_compatible (domain)")
    q = max(c.degree for c in curves)
    prepared = []
    for c in curves:
        c = extract_curve(c, *c.domain) if not _is_clamped(c.degree, c.knots) else c
        c = elevate_degree(reparametrize(c, t0, t1), q - c.degree)
        prepared.append(c)
    tol = _SNAP * (t1 - t0)
    merged: list[float] = []
    for value in np.unique(np.concatenate([c.knots for c in prepared])):
        if not merged or value - merged[-1] > tol:
            merged.append(float(value))
    reps = np.array(merged)
    snapped = []
    need = np.zeros(reps.size, dtype=int)
    for c in prepared:
        knots = reps[np.argmin(np.abs(c.knots[:, None] - reps[None, :]), axis=1)]
        snapped.append(NurbsCurve(q, knots, c.control_points, c.weights))
        need = np.maximum(need, np.bincount(np.searchsorted(reps, knots), minlength=reps.size))
    out = []
    for c in snapped:
        have = np.bincount(np.searchsorted(reps, c.knots), minlength=reps.size)
        out.append(refine_knots(c, np.repeat(reps, need - have)))
    return out


def curve_from_polyline(points: np.ndarray, parameters: np.ndarray | None = None) -> NurbsCurve:
    """A degree-1 B-spline through polyline vertices.

    Parameters
    ----------
    points : (n, dim) float
        Vertices, ``n >= 2``, dim 2 or 3.  Consecutive repeated vertices are dropped
        (they span no length and would give a zero-length knot span).
    parameters : (n,) float, optional
        Strictly increasing parameter of each vertex (the interior knots).  By
        default the cumulative chord length from 0 (mm in model space).

    Returns
    -------
    NurbsCurve
        ``C(parameters[i]) = points[i]``, linear in between.
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3) or pts.shape[0] < 2:
        raise GeometryError(f"curve_from_polyline: expected (n >= 2, 2 or 3) vertices, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise GeometryError("curve_from_polyline: vertices must be finite")
    if parameters is None:
        keep = np.ones(pts.shape[0], dtype=bool)
        keep[1:] = np.any(np.diff(pts, axis=0) != 0.0, axis=1)
        pts = pts[keep]
        if pts.shape[0] < 2:
            raise GeometryError("curve_from_polyline: all vertices coincide")
        params = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    else:
        params = np.asarray(parameters, dtype=float)
        if params.shape != (pts.shape[0],):
            raise GeometryError(f"curve_from_polyline: expected {pts.shape[0]} parameters, got shape {params.shape}")
        if not np.all(np.isfinite(params)) or np.any(np.diff(params) <= 0):
            raise GeometryError("curve_from_polyline: parameters must be finite and strictly increasing")
    knots = np.concatenate([[params[0]], params, [params[-1]]])
    return NurbsCurve(1, knots, pts, np.ones(pts.shape[0]))


# ---------------------------------------------------------------------------
# Surfaces
# ---------------------------------------------------------------------------


def _surface_knots(surface: NurbsSurface, direction: str) -> tuple[int, np.ndarray]:
    if direction == "u":
        return surface.degree_u, surface.knots_u
    return surface.degree_v, surface.knots_v


def insert_knot_surface(surface: NurbsSurface, value: float, times: int = 1, direction: str = "u") -> NurbsSurface:
    """Insert a knot in u or v (The NURBS Book, Algorithm A5.3, as A5.1 on every row).

    Parameters
    ----------
    surface : NurbsSurface
    value : float
        Knot inside the domain in that direction.
    times : int
        How many times; the multiplicity may not exceed the degree.
    direction : {"u", "v"}
    """
    surface = _surface(surface, "insert_knot_surface")
    direction = _direction(direction, "insert_knot_surface")
    p, knots = _surface_knots(surface, direction)
    t = _snap(knots, p, _scalar(value, "insert_knot_surface"), "insert_knot_surface")
    r = _count(times, "insert_knot_surface")
    s = int(np.count_nonzero(knots == t))
    if s + r > p:
        raise GeometryError(
            f"insert_knot_surface: knot {t} has multiplicity {s} in {direction}; {r} more would exceed "
            f"the degree {p}"
        )
    return _along(surface, direction, lambda p_, k_, pw: (p_, *_insert(p_, k_, pw, t, r)))


def refine_knots_surface(surface: NurbsSurface, new_knots: np.ndarray, direction: str = "u") -> NurbsSurface:
    """Knot refinement in u or v (The NURBS Book, Algorithm A5.5).

    Parameters
    ----------
    surface : NurbsSurface
    new_knots : (r,) float
        Knots to insert in that direction, repeats allowed.
    direction : {"u", "v"}
    """
    surface = _surface(surface, "refine_knots_surface")
    direction = _direction(direction, "refine_knots_surface")
    p, knots = _surface_knots(surface, direction)
    new = _check_new_knots(knots, p, new_knots, "refine_knots_surface")
    return _along(surface, direction, lambda p_, k_, pw: (p_, *_refine(p_, k_, pw, new)))


def elevate_degree_surface(surface: NurbsSurface, times: int = 1, direction: str = "u") -> NurbsSurface:
    """Raise the degree in u or v by ``times`` (The NURBS Book, Sec. 5.5, on every row or column).

    Parameters
    ----------
    surface : NurbsSurface
    times : int
    direction : {"u", "v"}
    """
    surface = _surface(surface, "elevate_degree_surface")
    direction = _direction(direction, "elevate_degree_surface")
    t = _count(times, "elevate_degree_surface")
    if t == 0:
        return surface
    return _along(surface, direction, lambda p_, k_, pw: (p_ + t, *_elevate(p_, k_, pw, t)))


def extract_surface(surface: NurbsSurface, u0: float, u1: float, v0: float, v1: float) -> NurbsSurface:
    """The exact sub-patch over ``[u0, u1] x [v0, v1]``, by knot insertion in both directions.

    Parameters
    ----------
    surface : NurbsSurface
    u0, u1, v0, v1 : float
        Increasing ranges inside ``surface.domain``; the patch keeps the parameters.

    Returns
    -------
    NurbsSurface
        Clamped in both directions.
    """
    surface = _surface(surface, "extract_surface")
    out = surface
    for direction, a, b in (("u", u0, u1), ("v", v0, v1)):
        p, knots = _surface_knots(surface, direction)
        what = f"extract_surface ({direction})"
        a = _snap(knots, p, _scalar(a, what), what)
        b = _snap(knots, p, _scalar(b, what), what)
        if not a < b:
            raise GeometryError(f"{what}: expected an increasing range, got [{a}, {b}]")
        out = _along(out, direction, lambda p_, k_, pw, a=a, b=b: (p_, *_extract(p_, k_, pw, a, b)))
    return out


def reparametrize_surface(
    surface: NurbsSurface,
    u_range: tuple[float, float] | None = None,
    v_range: tuple[float, float] | None = None,
) -> NurbsSurface:
    """The same surface with its domain mapped affinely (see :func:`reparametrize`).

    Parameters
    ----------
    surface : NurbsSurface
    u_range, v_range : (2,) float, optional
        New ranges; ``None`` keeps that direction.
    """
    surface = _surface(surface, "reparametrize_surface")
    ku, kv = surface.knots_u, surface.knots_v
    if u_range is not None:
        ku = _affine_knots(ku, surface.degree_u, _scalar(u_range[0], "u_range"), _scalar(u_range[1], "u_range"),
                           "reparametrize_surface (u)")
    if v_range is not None:
        kv = _affine_knots(kv, surface.degree_v, _scalar(v_range[0], "v_range"), _scalar(v_range[1], "v_range"),
                           "reparametrize_surface (v)")
    return NurbsSurface(surface.degree_u, surface.degree_v, ku, kv, surface.control_points, surface.weights)


def reverse_surface(surface: NurbsSurface, direction: str = "u") -> NurbsSurface:
    """The same surface with u (or v) run backwards over the same range (flips the normal)."""
    surface = _surface(surface, "reverse_surface")
    direction = _direction(direction, "reverse_surface")
    ku, kv = surface.knots_u, surface.knots_v
    ctrl, w = surface.control_points, surface.weights
    if direction == "u":
        lo, hi = surface.domain[:2]
        return NurbsSurface(surface.degree_u, surface.degree_v, (lo + hi) - ku[::-1], kv, ctrl[::-1], w[::-1])
    lo, hi = surface.domain[2:]
    return NurbsSurface(surface.degree_u, surface.degree_v, ku, (lo + hi) - kv[::-1], ctrl[:, ::-1], w[:, ::-1])


def swap_uv(surface: NurbsSurface) -> NurbsSurface:
    """The same surface with u and v exchanged: ``S'(u, v) = S(v, u)`` (flips the normal)."""
    surface = _surface(surface, "swap_uv")
    return NurbsSurface(
        surface.degree_v,
        surface.degree_u,
        surface.knots_v,
        surface.knots_u,
        surface.control_points.transpose(1, 0, 2),
        surface.weights.T,
    )
