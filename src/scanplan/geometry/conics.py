"""Conic arcs as exact rational quadratic B-splines: parabolas, hyperbolas and IGES 104 conics.

:func:`parabola_arc` and :func:`hyperbola_arc` build one Bezier segment each
(the parabola polynomial, the hyperbola rational with middle weight
``cosh((t1 - t0) / 2)``); ellipses are the affine images of the A7.1 unit arc
(:func:`scanplan.geometry.conversion.ellipse_arc`).  :func:`conic_arc_from_implicit`
brings an implicit conic ``A x^2 + B x y + C y^2 + D x + E y + F = 0`` (IGES 104)
to its principal axes and builds the arc between two end points with one of
them.  Lengths are mm, angles radians; frames and validation follow
:mod:`scanplan.geometry.conversion`.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.conversion import _TWO_PI, _number, _orthonormal, _range, _vector, ellipse_arc
from scanplan.geometry.nurbs import NurbsCurve

__all__ = ["parabola_arc", "hyperbola_arc", "classify_conic", "conic_arc_from_implicit"]


def parabola_arc(
    vertex: np.ndarray, x_axis: np.ndarray, y_axis: np.ndarray, focal_length: float, t0: float, t1: float
) -> NurbsCurve:
    """Parabolic arc ``V + t^2 / (4 f) X + t Y``, ``t`` in ``[t0, t1]``: one polynomial Bezier.

    Parameters
    ----------
    vertex : (dim,) float, mm
    x_axis, y_axis : (dim,) float
        Axis of symmetry (towards the focus) and the tangent at the vertex.
    focal_length : float, mm
    t0, t1 : float, mm
        The NURBS parameter is ``t`` itself.
    """
    v = _vector(vertex, "parabola_arc (vertex)")
    x, y = _orthonormal(x_axis, y_axis, v.size, "parabola_arc")
    f = _number(focal_length, "parabola_arc (focal_length)", positive=True)
    t0, t1 = _range((t0, t1), "parabola_arc (t0, t1)")
    start = v + t0**2 / (4 * f) * x + t0 * y
    middle = start + 0.5 * (t1 - t0) * (t0 / (2 * f) * x + y)  # where the end tangents meet
    ctrl = np.stack([start, middle, v + t1**2 / (4 * f) * x + t1 * y])
    return NurbsCurve(2, [t0, t0, t0, t1, t1, t1], ctrl, np.ones(3))


def hyperbola_arc(
    center: np.ndarray, x_axis: np.ndarray, y_axis: np.ndarray, a: float, b: float, t0: float, t1: float
) -> NurbsCurve:
    """Hyperbolic arc ``C + a cosh t X + b sinh t Y``, ``t`` in ``[t0, t1]``.

    One rational quadratic segment: ends on the curve, middle control point where
    the end tangents meet, middle weight ``cosh((t1 - t0) / 2)`` (the hyperbolic
    counterpart of A7.1).  The NURBS parameter ``s`` in ``[t0, t1]`` relates to
    ``t`` by ``tanh((t - t_mid) / 2) = tanh((t1 - t0) / 4) (2 (s - t0) / (t1 - t0) - 1)``.
    Arguments as for :func:`ellipse_arc` (``X`` transverse, ``a``, ``b`` the semi-axes).
    """
    c = _vector(center, "hyperbola_arc (center)")
    x, y = _orthonormal(x_axis, y_axis, c.size, "hyperbola_arc")
    a = _number(a, "hyperbola_arc (a)", positive=True)
    b = _number(b, "hyperbola_arc (b)", positive=True)
    t0, t1 = _range((t0, t1), "hyperbola_arc (t0, t1)")
    half, mid = 0.5 * (t1 - t0), 0.5 * (t0 + t1)
    tt = np.array([t0, mid, t1])[:, None]
    ctrl = c + a * np.cosh(tt) * x + b * np.sinh(tt) * y
    ctrl[1] = c + (ctrl[1] - c) / np.cosh(half)
    return NurbsCurve(2, [t0, t0, t0, t1, t1, t1], ctrl, [1.0, np.cosh(half), 1.0])


def classify_conic(A: float, B: float, C: float) -> str:
    """Type of the conic ``A x^2 + B x y + C y^2 + D x + E y + F = 0`` from its discriminant.

    ``B^2 - 4 A C`` negative: ``"ellipse"`` (IGES 104 form 1), positive:
    ``"hyperbola"`` (form 2), zero within 1e-10 of ``(|A| + |B| + |C|)^2``:
    ``"parabola"`` (form 3).  Degenerate and imaginary conics are told apart by
    :func:`conic_arc_from_implicit`, which needs the linear terms too.
    """
    A, B, C = (_number(x, "classify_conic") for x in (A, B, C))
    scale = (abs(A) + abs(B) + abs(C)) ** 2
    if scale == 0.0:
        raise GeometryError("classify_conic: A = B = C = 0 describes a line, not a conic")
    disc = B * B - 4.0 * A * C
    if abs(disc) <= 1e-10 * scale:
        return "parabola"
    return "ellipse" if disc < 0 else "hyperbola"


def conic_arc_from_implicit(
    A: float,
    B: float,
    C: float,
    D: float,
    E: float,
    F: float,
    zt: float,
    start: np.ndarray,
    end: np.ndarray,
    tolerance: float | None = None,
) -> NurbsCurve:
    """Exact arc of an IGES 104 conic ``A x^2 + B x y + C y^2 + D x + E y + F = 0`` in ``z = zt``.

    The conic is brought to principal axes (centre and eigenvectors of the quadratic
    form; vertex and axis for a parabola) and built with :func:`ellipse_arc`,
    :func:`hyperbola_arc` or :func:`parabola_arc`.  An ellipse runs counter-clockwise
    (seen from ``+z``) from ``start`` to ``end``, all the way round when they
    coincide; a parabola or hyperbola runs along the bounded piece between them.

    Parameters
    ----------
    A, B, C, D, E, F : float
        Coefficients (definition space, mm).
    zt : float, mm
        Height of the conic's plane.
    start, end : (2,) float, mm
        End points ``(x, y)``; a third coordinate is ignored.
    tolerance : float, mm, optional
        How far the end points may lie off the conic; default 1e-7 of the larger of
        1 and their coordinates.

    Returns
    -------
    NurbsCurve
        3-D, degree 2, from ``start`` to ``end`` (projected on the conic).
    """
    coef = np.array([_number(x, "conic_arc_from_implicit") for x in (A, B, C, D, E, F)])
    zt = _number(zt, "conic_arc_from_implicit (zt)")
    ends = np.stack([_vector(p, f"conic_arc_from_implicit ({n})")[:2] for n, p in (("start", start), ("end", end))])
    kind = classify_conic(*coef[:3])
    A, B, C, D, E, F = coef / np.abs(coef[:3]).max()
    quad, lin = np.array([[A, 0.5 * B], [0.5 * B, C]]), np.array([D, E])
    tol = 1e-7 * max(1.0, float(np.abs(ends).max())) if tolerance is None else float(tolerance)
    value = np.einsum("ij,jk,ik->i", ends, quad, ends) + ends @ lin + F
    off = np.abs(value) / np.maximum(np.linalg.norm(2.0 * ends @ quad + lin, axis=1), 1e-300)
    if np.any(off > tol):
        raise GeometryError(
            f"conic_arc_from_implicit: an end point lies {off.max():.3g} mm off the {kind}, tolerance {tol:.3g}"
        )
    lam, vec = np.linalg.eigh(quad)
    vec[:, 1] *= np.sign(np.linalg.det(vec))  # right-handed principal frame
    if kind == "parabola":
        ia = int(np.argmax(np.abs(lam)))
        ea, e0 = vec[:, ia], vec[:, 1 - ia]
        dp, dq = float(lin @ ea), float(lin @ e0)
        size = float(np.abs(ends).max()) + float(np.linalg.norm(ends[1] - ends[0]))
        if abs(dq) <= 1e-12 * (abs(lam[ia]) * size + abs(dp)):
            raise GeometryError("conic_arc_from_implicit: degenerate parabola (parallel lines)")
        k = -lam[ia] / dq  # q - q_v = k (p - p_v)^2 in the frame (ea, e0)
        vertex = -dp / (2 * lam[ia]) * ea + (dp * dp / (4 * lam[ia]) - F) / dq * e0
        y = ea * np.sign(float((ends[1] - ends[0]) @ ea))
        ts, te = (ends - vertex) @ y
        if not te > ts:
            raise GeometryError("conic_arc_from_implicit: start and end coincide on a parabola")
        x3, y3 = np.append(np.sign(k) * e0, 0.0), np.append(y, 0.0)
        return parabola_arc(np.append(vertex, zt), x3, y3, 1.0 / (4 * abs(k)), ts, te)
    centre = np.linalg.solve(quad, -0.5 * lin)
    f0 = F + 0.5 * float(lin @ centre)  # the form's value at the centre
    local = (ends - centre) @ vec
    if abs(f0) <= 1e-12 * np.abs(lam).max() * max(float(np.sum(local**2, axis=1).max()), 1e-300):
        raise GeometryError(f"conic_arc_from_implicit: degenerate {kind} (a point or two lines)")
    c3 = np.append(centre, zt)
    if kind == "ellipse":
        if np.sign(lam[0]) == np.sign(f0):
            raise GeometryError("conic_arc_from_implicit: imaginary ellipse (no real points)")
        a, b = np.sqrt(-f0 / lam)
        th = np.arctan2(local[:, 1] / b, local[:, 0] / a)
        sweep = float(np.mod(th[1] - th[0], _TWO_PI))
        if sweep <= 1e-12 or np.linalg.norm(ends[1] - ends[0]) <= tol:
            sweep = _TWO_PI
        x3, y3 = np.append(vec[:, 0], 0.0), np.append(vec[:, 1], 0.0)
        return ellipse_arc(c3, x3, y3, a, b, float(th[0]), float(th[0]) + sweep)
    it = int(np.flatnonzero(np.sign(lam) != np.sign(f0))[0])  # transverse axis
    a, b = np.sqrt(-f0 / lam[it]), np.sqrt(f0 / lam[1 - it])
    if np.sign(local[0, it]) != np.sign(local[1, it]):
        raise GeometryError("conic_arc_from_implicit: start and end lie on different branches of the hyperbola")
    x = vec[:, it] * np.sign(local[0, it])
    y = vec[:, 1 - it] * np.sign(local[1, 1 - it] - local[0, 1 - it])
    ts, te = np.arcsinh((ends - centre) @ y / b)
    if not te > ts:
        raise GeometryError("conic_arc_from_implicit: start and end coincide on a hyperbola")
    return hyperbola_arc(c3, np.append(x, 0.0), np.append(y, 0.0), a, b, ts, te)
