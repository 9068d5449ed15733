"""Exact conversion of analytic curves and surfaces to (rational) B-splines.

Every function returns a :class:`~scanplan.geometry.nurbs.NurbsCurve` or
:class:`~scanplan.geometry.nurbs.NurbsSurface` over exactly the parameter range
asked for (never an infinite or oversized base surface).  Lengths are mm, angles
radians.  Circles and circular directions follow The NURBS Book, Algorithm A7.1
(rational quadratic segments of at most 90 degrees, middle weight
``cos(delta / 2)``); surfaces of revolution follow Algorithm A8.1.  Parabolas,
hyperbolas and implicit (IGES 104) conics are in :mod:`scanplan.geometry.conics`,
IGES 112 power-form splines in :mod:`scanplan.geometry.power_basis`.

Parametrization conventions
---------------------------
A frame ``(X, Y, Z)`` is built from ``axis`` (``Z``, normalized) and ``ref_dir``
(``X``: its component orthogonal to ``Z``, normalized); ``Y = Z x X``.  Angles
are measured from ``X`` towards ``Y`` (counter-clockwise seen from ``+Z``).

============  ==========================  ===========================================  ===============
surface       u (first index)             v (second index)                             S(u, v)
============  ==========================  ===========================================  ===============
plane         ``u`` (polynomial, exact)   ``v`` (polynomial, exact)                    ``O + u U + v V``
cylinder      angle ``a`` (circular)      height ``h`` along Z (exact)                 ``O + r (cos a X + sin a Y) + h Z``
cone          angle ``a`` (circular)      height ``h`` along Z (exact)                 ``O + (r0 + h tan(s)) (cos a X + sin a Y) + h Z``
sphere        longitude ``a`` (circular)  latitude ``b`` in [-pi/2, pi/2] (circular)   ``C + R cos b (cos a X + sin a Y) + R sin b Z``
torus         major angle ``a`` (circ.)   minor angle ``b`` (circular)                 ``C + (R + r cos b)(cos a X + sin a Y) + r sin b Z``
revolution    generatrix parameter        rotation angle (circular)                    ``Rot_Z(angle) G(t)``
extrusion     curve parameter             ``v`` (exact)                                ``C(u) + v d``
ruled         ``[0, 1]`` on both curves   ``v`` in ``[0, 1]`` (exact)                  ``(1 - v) A(u) + v B(u)``
============  ==========================  ===========================================  ===============

These agree with IGES 5.3 (190 to 198: u the angle; 120: u the generatrix
parameter, v the angle counter-clockwise about the axis line; 122 and 118 with
normalized parameters).  On cylinder, cone, sphere and torus the normal
``S_u x S_v`` points away from the axis (from the centre, the tube's centre).  Where a direction is polynomial the NURBS parameter
*is* the analytic one.  In a circular direction the knots are angles: a sweep
``[a0, a1]`` is cut into ``n = arc_segment_count(a1 - a0)`` equal segments of
``delta = (a1 - a0) / n`` with knots ``a0 + k delta``, so the NURBS parameter
equals the angle at every segment boundary; in between, within segment ``k``,

    ``tan(psi / 2) = tan(delta / 4) (2 s - 1)``,

with ``s`` the fraction of the segment and ``psi`` the angle from the segment's
middle.  :func:`angle_to_nurbs_parameter` and :func:`nurbs_parameter_to_angle`
apply this map exactly (in arrays).  The inverse parametrizations
(:func:`cylinder_parameters` and the like) return the analytic parameters of
model-space points; pass their angles through :func:`angle_to_nurbs_parameter`
to get the NURBS parameters.
"""

from __future__ import annotations

import math

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsCurve, NurbsSurface
from scanplan.geometry.bspline_kernels import multiply_bsplines
from scanplan.geometry.refine import make_compatible, swap_uv

__all__ = [
    "arc_segment_count", "angle_to_nurbs_parameter", "nurbs_parameter_to_angle", "line_segment",
    "circular_arc", "circular_arc_xy", "ellipse_arc", "plane_patch", "cylinder_patch", "cone_patch",
    "sphere_patch", "torus_patch", "revolution_surface", "extrusion_surface", "ruled_surface",
    "plane_parameters", "cylinder_parameters", "cone_parameters", "sphere_parameters",
    "torus_parameters", "revolution_parameters", "circle_of_arc", "circular_arc_parameters", "rotate_about_axis",
]

_TWO_PI = 2.0 * np.pi
_ANGLE_TOL = 1e-12  # relative slack on a full turn and on 90-degree segments


# ---------------------------------------------------------------------------
# Validation helpers
# ---------------------------------------------------------------------------


def _vector(value: np.ndarray, what: str, dims: tuple[int, ...] = (2, 3)) -> np.ndarray:
    vec = np.asarray(value, dtype=float)
    if vec.ndim != 1 or vec.size not in dims or not np.all(np.isfinite(vec)):
        raise GeometryError(f"{what}: expected a finite vector of length {' or '.join(map(str, dims))}, got {vec!r}")
    return vec


def _number(value: float, what: str, positive: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"{what}: expected a number, got {value!r}") from exc
    if not math.isfinite(x) or (positive and x <= 0):
        raise GeometryError(f"{what}: expected a finite{' positive' if positive else ''} number, got {x}")
    return x


def _range(values: tuple[float, float], what: str) -> tuple[float, float]:
    if len(values) != 2:
        raise GeometryError(f"{what}: expected a (start, end) pair, got {values!r}")
    a, b = _number(values[0], what), _number(values[1], what)
    if not b > a:
        raise GeometryError(f"{what}: expected start < end, got ({a}, {b})")
    return a, b


def _sweep(angle0: float, angle1: float, what: str) -> tuple[float, float]:
    a0, a1 = _range((angle0, angle1), what)
    if a1 - a0 > _TWO_PI * (1.0 + _ANGLE_TOL):
        raise GeometryError(f"{what}: a sweep of at most 2 pi is allowed, got {a1 - a0}")
    return a0, min(a1, a0 + _TWO_PI)


def _unit(vec: np.ndarray, what: str) -> np.ndarray:
    norm = float(np.linalg.norm(vec))
    if norm == 0.0:
        raise GeometryError(f"{what}: expected a non-zero vector")
    return vec / norm


def _orthonormal(x_axis: np.ndarray, y_axis: np.ndarray, dim: int, what: str) -> tuple[np.ndarray, np.ndarray]:
    """``X`` normalized and the part of ``y_axis`` orthogonal to it, normalized (Gram-Schmidt)."""
    x = _unit(_vector(x_axis, f"{what} (first axis)", (dim,)), f"{what} (first axis)")
    y0 = _vector(y_axis, f"{what} (second axis)", (dim,))
    y = y0 - np.dot(y0, x) * x
    if np.linalg.norm(y) <= 1e-9 * np.linalg.norm(y0):
        raise GeometryError(f"{what}: the two axes {x} and {y0} are parallel")
    return x, y / np.linalg.norm(y)


def _frame(axis: np.ndarray, ref_dir: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Right-handed ``(X, Y, Z)``: ``Z`` along ``axis``, ``X`` the part of ``ref_dir`` orthogonal to it."""
    z, x = _orthonormal(axis, ref_dir, 3, what)
    return x, np.cross(z, x), z


def _points(points: np.ndarray, what: str) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    pts = pts[None, :] if pts.shape == (3,) else pts
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise GeometryError(f"{what}: expected finite (m, 3) points, got shape {pts.shape}")
    return pts


def _wrap(angle: np.ndarray, start: float) -> np.ndarray:
    return start + np.mod(angle - start, _TWO_PI)


# ---------------------------------------------------------------------------
# Circular directions (A7.1) and their parameter maps
# ---------------------------------------------------------------------------


def arc_segment_count(sweep: float) -> int:
    """Number of A7.1 segments (1 to 4, each <= 90 degrees) for a sweep in ``(0, 2 pi]`` rad."""
    sweep = _number(sweep, "arc_segment_count", positive=True)
    return min(4, max(1, math.ceil(sweep / (0.5 * np.pi) - _ANGLE_TOL * 4)))


#: Per segment count ``n`` of :func:`_unit_arc`: the angles' steps from the start in segments
#: (ends at even places, middles at odd ones), and the places of the knots among the angles
#: (the segment ends, the first and last three times, the inner ones twice).
_ARC_STEPS = {n: 0.5 * np.arange(2 * n + 1) for n in range(1, 5)}
_ARC_KNOT_PLACES = {n: np.repeat(2 * np.arange(n + 1), [3] + [2] * (n - 1) + [3]) for n in range(1, 5)}


def _unit_arc(a0: float, a1: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A7.1 on the unit circle: knots (angles), 2-D control points and weights."""
    n = arc_segment_count(a1 - a0)
    delta = (a1 - a0) / n
    angles = a0 + delta * _ARC_STEPS[n]  # the ends a0 + k delta and the middles a0 + (k + 1/2) delta
    angles[-1] = a1
    half = np.cos(0.5 * delta)
    ctrl = np.empty((2 * n + 1, 2))
    ctrl[:, 0] = np.cos(angles)
    ctrl[:, 1] = np.sin(angles)
    ctrl[1::2] /= half
    weights = np.ones(2 * n + 1)
    weights[1::2] = half
    return angles[_ARC_KNOT_PLACES[n]], ctrl, weights


def _segments(t: np.ndarray, a0: float, a1: float) -> tuple[np.ndarray, float, np.ndarray]:
    n = arc_segment_count(a1 - a0)
    delta = (a1 - a0) / n
    k = np.clip(np.floor((t - a0) / delta), 0, n - 1)
    return k, delta, a0 + (k + 0.5) * delta


def angle_to_nurbs_parameter(angles: np.ndarray, angle0: float, angle1: float) -> np.ndarray:
    """NURBS parameter of given angles on a circular direction built over ``[angle0, angle1]``.

    Inverts ``tan(psi / 2) = tan(delta / 4) (2 s - 1)`` segment by segment (see the
    module docstring).  Angles outside the sweep are mapped with the end segments.

    Parameters
    ----------
    angles : (m,) float, rad
    angle0, angle1 : float, rad
        The sweep the arc or surface was built with.

    Returns
    -------
    (m,) float
        Parameters; equal to the angle at the segment boundaries.
    """
    a0, a1 = _sweep(angle0, angle1, "angle_to_nurbs_parameter")
    theta = np.asarray(angles, dtype=float)
    k, delta, mid = _segments(theta, a0, a1)
    s = 0.5 + 0.5 * np.tan(0.5 * (theta - mid)) / np.tan(0.25 * delta)
    return a0 + (k + s) * delta


def nurbs_parameter_to_angle(parameters: np.ndarray, angle0: float, angle1: float) -> np.ndarray:
    """Angles (m,) rad reached at NURBS parameters (m,) of a circular direction over ``[angle0, angle1]``.

    The inverse of :func:`angle_to_nurbs_parameter`.
    """
    a0, a1 = _sweep(angle0, angle1, "nurbs_parameter_to_angle")
    t = np.asarray(parameters, dtype=float)
    k, delta, mid = _segments(t, a0, a1)
    s = (t - a0) / delta - k
    return mid + 2.0 * np.arctan(np.tan(0.25 * delta) * (2.0 * s - 1.0))


# ---------------------------------------------------------------------------
# Curves
# ---------------------------------------------------------------------------


def line_segment(p0: np.ndarray, p1: np.ndarray, t0: float = 0.0, t1: float = 1.0) -> NurbsCurve:
    """The segment ``C(t) = p0 + (t - t0) / (t1 - t0) (p1 - p0)``; ``p0, p1`` (dim,) mm, dim 2 or 3.

    IGES 110 uses ``[t0, t1] = [0, 1]``.
    """
    a = _vector(p0, "line_segment (p0)")
    b = _vector(p1, "line_segment (p1)", (a.size,))
    t0, t1 = _range((t0, t1), "line_segment (t0, t1)")
    return NurbsCurve(1, [t0, t0, t1, t1], np.stack([a, b]), np.ones(2))


def _conic_arc(center, x_axis, y_axis, a, b, angle0, angle1, what) -> NurbsCurve:
    c = _vector(center, f"{what} (center)")
    x, y = _orthonormal(x_axis, y_axis, c.size, what)
    knots, unit, weights = _unit_arc(*_sweep(angle0, angle1, what))
    return NurbsCurve(2, knots, c + a * unit[:, :1] * x + b * unit[:, 1:] * y, weights)


def circular_arc(
    center: np.ndarray, x_axis: np.ndarray, y_axis: np.ndarray, radius: float, angle0: float, angle1: float
) -> NurbsCurve:
    """Circular arc ``C + r (cos a X + sin a Y)``, ``a`` in ``[angle0, angle1]`` (Algorithm A7.1).

    Parameters
    ----------
    center : (dim,) float, mm
        Dim 2 (parameter space) or 3.
    x_axis, y_axis : (dim,) float
        ``X`` and the side ``a = 90 deg`` lies on (``y_axis`` is made orthogonal to ``X``).
    radius : float, mm
    angle0, angle1 : float, rad
        ``angle0 < angle1 <= angle0 + 2 pi``.

    Returns
    -------
    NurbsCurve
        Degree 2, rational; knots are angles (see :func:`angle_to_nurbs_parameter`).
    """
    r = _number(radius, "circular_arc (radius)", positive=True)
    return _conic_arc(center, x_axis, y_axis, r, r, angle0, angle1, "circular_arc")


def circular_arc_xy(center: np.ndarray, radius: float, angle0: float, angle1: float) -> NurbsCurve:
    """:func:`circular_arc` about the first two coordinate axes: ``C + r (cos a e_1 + sin a e_2)``.

    The same curve, bit for bit, and the same errors as ``circular_arc(center,
    e_1, e_2, radius, angle0, angle1)``, without making fixed axes orthonormal
    (IGES 100 arcs lie so in their definition space).

    Parameters
    ----------
    center : (dim,) float, mm
        Dim 2 or 3 (the arc in the plane ``z = C_z``).
    radius : float, mm
    angle0, angle1 : float, rad
        ``angle0 < angle1 <= angle0 + 2 pi``.
    """
    r = _number(radius, "circular_arc (radius)", positive=True)
    c = _vector(center, "circular_arc (center)")
    knots, unit, weights = _unit_arc(*_sweep(angle0, angle1, "circular_arc"))
    ctrl = np.empty((unit.shape[0], c.size))
    ctrl[:, :2] = c[:2] + r * unit
    ctrl[:, 2:] = c[2:]
    return NurbsCurve(2, knots, ctrl, weights)


def ellipse_arc(
    center: np.ndarray, x_axis: np.ndarray, y_axis: np.ndarray, a: float, b: float, angle0: float, angle1: float
) -> NurbsCurve:
    """Elliptic arc ``C + a cos t X + b sin t Y``, eccentric angle ``t`` in ``[angle0, angle1]``.

    The affine image of the A7.1 unit arc, so the maps of
    :func:`angle_to_nurbs_parameter` hold for the eccentric angle.  Arguments as for
    :func:`circular_arc`, with semi-axes ``a`` along ``X`` and ``b`` (mm).
    """
    a = _number(a, "ellipse_arc (a)", positive=True)
    b = _number(b, "ellipse_arc (b)", positive=True)
    return _conic_arc(center, x_axis, y_axis, a, b, angle0, angle1, "ellipse_arc")


# ---------------------------------------------------------------------------
# Surfaces
# ---------------------------------------------------------------------------


def _revolve(gen: NurbsCurve, axis_point: np.ndarray, z: np.ndarray, a0: float, a1: float) -> NurbsSurface:
    """Algorithm A8.1: each generatrix control point swept along its own A7.1 arc.

    u: generatrix, v: rotation angle in ``[a0, a1]``; weights ``w_j w_arc``.
    """
    rel = gen.control_points - axis_point
    foot = axis_point + np.outer(rel @ z, z)
    radial = gen.control_points - foot
    rho = np.linalg.norm(radial, axis=1)
    on_axis = rho <= 1e-14 * max(1.0, float(np.abs(rel).max()))
    helper = np.cross(z, np.eye(3)[int(np.argmin(np.abs(z)))])
    x = np.where(on_axis[:, None], helper / np.linalg.norm(helper), radial / np.where(on_axis, 1.0, rho)[:, None])
    y = np.cross(z, x)
    knots_v, unit, w_arc = _unit_arc(a0, a1)
    rho = np.where(on_axis, 0.0, rho)[:, None, None]
    ctrl = foot[:, None] + rho * (unit[None, :, :1] * x[:, None] + unit[None, :, 1:] * y[:, None])
    return NurbsSurface(gen.degree, 2, gen.knots, knots_v, ctrl, np.outer(gen.weights, w_arc))


def _angle_first(gen: NurbsCurve, origin: np.ndarray, z: np.ndarray, angles: tuple[float, float], what: str):
    a0, a1 = _sweep(angles[0], angles[1], f"{what} (angle range)")
    return swap_uv(_revolve(gen, origin, z, a0, a1))


def plane_patch(
    origin: np.ndarray, u_axis: np.ndarray, v_axis: np.ndarray, u_range: tuple[float, float],
    v_range: tuple[float, float],
) -> NurbsSurface:
    """Planar patch ``S(u, v) = O + u U + v V`` over ``u_range x v_range`` (bilinear, exact).

    Parameters
    ----------
    origin : (3,) float, mm
    u_axis, v_axis : (3,) float
        Not parallel; their lengths are kept (mm per unit of parameter).
    u_range, v_range : (2,) float
    """
    o = _vector(origin, "plane_patch (origin)", (3,))
    du = _vector(u_axis, "plane_patch (u_axis)", (3,))
    dv = _vector(v_axis, "plane_patch (v_axis)", (3,))
    _orthonormal(du, dv, 3, "plane_patch")
    (u0, u1), (v0, v1) = _range(u_range, "plane_patch (u_range)"), _range(v_range, "plane_patch (v_range)")
    ctrl = o + np.array([u0, u1])[:, None, None] * du + np.array([v0, v1])[None, :, None] * dv
    return NurbsSurface(1, 1, [u0, u0, u1, u1], [v0, v0, v1, v1], ctrl, np.ones((2, 2)))


def cylinder_patch(
    origin: np.ndarray, axis: np.ndarray, ref_dir: np.ndarray, radius: float, angle_range: tuple[float, float],
    height_range: tuple[float, float],
) -> NurbsSurface:
    """Cylindrical patch (IGES 192): u = angle (circular), v = height along the axis (exact).

    Parameters
    ----------
    origin : (3,) float, mm
        Point on the axis at height 0.
    axis, ref_dir : (3,) float
        ``Z`` and the angle origin ``X`` (module docstring).
    radius : float, mm
    angle_range : (2,) float, rad
        A sweep of at most 2 pi.
    height_range : (2,) float, mm
    """
    o = _vector(origin, "cylinder_patch (origin)", (3,))
    x, _, z = _frame(axis, ref_dir, "cylinder_patch")
    r = _number(radius, "cylinder_patch (radius)", positive=True)
    h0, h1 = _range(height_range, "cylinder_patch (height_range)")
    gen = line_segment(o + r * x + h0 * z, o + r * x + h1 * z, h0, h1)
    return _angle_first(gen, o, z, angle_range, "cylinder_patch")


def cone_patch(
    origin: np.ndarray, axis: np.ndarray, ref_dir: np.ndarray, radius_at_origin: float, half_angle: float,
    angle_range: tuple[float, float], height_range: tuple[float, float],
) -> NurbsSurface:
    """Conical patch (IGES 194): u = angle (circular), v = height ``h`` along the axis (exact).

    The radius at height ``h`` is ``r0 + h tan(half_angle)`` and must not turn
    negative over ``height_range`` (the apex is at ``h = -r0 / tan(half_angle)``).

    Parameters
    ----------
    origin : (3,) float, mm
        Point on the axis at height 0 (the apex when ``radius_at_origin`` is 0).
    axis, ref_dir : (3,) float
    radius_at_origin : float, mm
        ``r0 >= 0``.
    half_angle : float, rad
        In ``(0, pi / 2)``; the radius grows towards ``+axis``.
    angle_range : (2,) float, rad
    height_range : (2,) float, mm
    """
    o = _vector(origin, "cone_patch (origin)", (3,))
    x, _, z = _frame(axis, ref_dir, "cone_patch")
    r0 = _number(radius_at_origin, "cone_patch (radius_at_origin)")
    s = _number(half_angle, "cone_patch (half_angle)")
    if not 0.0 < s < 0.5 * np.pi:
        raise GeometryError(f"cone_patch: half_angle must lie in (0, pi/2), got {s}")
    h0, h1 = _range(height_range, "cone_patch (height_range)")
    radii = r0 + np.array([h0, h1]) * np.tan(s)
    if r0 < 0 or radii.min() < -1e-12 * max(1.0, abs(h0), abs(h1), r0):
        raise GeometryError(f"cone_patch: the radius must stay >= 0 over the heights, got {radii[0]} .. {radii[1]}")
    radii = np.maximum(radii, 0.0)
    gen = line_segment(o + radii[0] * x + h0 * z, o + radii[1] * x + h1 * z, h0, h1)
    return _angle_first(gen, o, z, angle_range, "cone_patch")


def sphere_patch(
    center: np.ndarray, radius: float, axis: np.ndarray, ref_dir: np.ndarray, longitude_range: tuple[float, float],
    latitude_range: tuple[float, float],
) -> NurbsSurface:
    """Spherical patch (IGES 196): u = longitude, v = latitude, both circular.

    Parameters
    ----------
    center : (3,) float, mm
    radius : float, mm
    axis, ref_dir : (3,) float
        North pole direction ``Z`` and longitude origin ``X``.
    longitude_range : (2,) float, rad
    latitude_range : (2,) float, rad
        Inside ``[-pi/2, pi/2]``.
    """
    c = _vector(center, "sphere_patch (center)", (3,))
    r = _number(radius, "sphere_patch (radius)", positive=True)
    x, _, z = _frame(axis, ref_dir, "sphere_patch")
    b0, b1 = _range(latitude_range, "sphere_patch (latitude_range)")
    if min(b0, -b1) < -0.5 * np.pi * (1 + _ANGLE_TOL):
        raise GeometryError(f"sphere_patch: latitudes must lie in [-pi/2, pi/2], got ({b0}, {b1})")
    gen = circular_arc(c, x, z, r, max(b0, -0.5 * np.pi), min(b1, 0.5 * np.pi))
    return _angle_first(gen, c, z, longitude_range, "sphere_patch")


def torus_patch(
    center: np.ndarray, axis: np.ndarray, ref_dir: np.ndarray, major_radius: float, minor_radius: float,
    angle_range_major: tuple[float, float], angle_range_minor: tuple[float, float],
) -> NurbsSurface:
    """Toroidal patch (IGES 198): u = major angle, v = minor angle, both circular.

    Parameters
    ----------
    center : (3,) float, mm
    axis, ref_dir : (3,) float
    major_radius, minor_radius : float, mm
        ``R`` (axis to tube centre) and ``r`` (tube).
    angle_range_major : (2,) float, rad
        About the axis, from ``ref_dir``.
    angle_range_minor : (2,) float, rad
        About the tube centre: 0 on the outer equator, pi/2 on top (``+Z``).
    """
    c = _vector(center, "torus_patch (center)", (3,))
    x, _, z = _frame(axis, ref_dir, "torus_patch")
    big = _number(major_radius, "torus_patch (major_radius)", positive=True)
    small = _number(minor_radius, "torus_patch (minor_radius)", positive=True)
    gen = circular_arc(c + big * x, x, z, small, *angle_range_minor)
    return _angle_first(gen, c, z, angle_range_major, "torus_patch")


def revolution_surface(
    generatrix: NurbsCurve, axis_point: np.ndarray, axis_dir: np.ndarray, angle0: float, angle1: float
) -> NurbsSurface:
    """Surface of revolution (IGES 120, Algorithm A8.1): u = generatrix parameter, v = angle.

    ``S(u, v)`` is ``G(u)`` turned counter-clockwise about ``axis_dir`` (right-hand
    rule) by the angle of ``v`` in ``[angle0, angle1]``; angle 0 is the generatrix.

    Parameters
    ----------
    generatrix : NurbsCurve
        3-D, any degree, rational or not.
    axis_point : (3,) float, mm
    axis_dir : (3,) float
        For IGES 120: terminate minus start point of the axis line.
    angle0, angle1 : float, rad
    """
    if not isinstance(generatrix, NurbsCurve) or generatrix.dim != 3:
        raise GeometryError("revolution_surface: expected a 3-D NurbsCurve as the generatrix")
    a = _vector(axis_point, "revolution_surface (axis_point)", (3,))
    z = _unit(_vector(axis_dir, "revolution_surface (axis_dir)", (3,)), "revolution_surface (axis_dir)")
    return _revolve(generatrix, a, z, *_sweep(angle0, angle1, "revolution_surface (angles)"))


def extrusion_surface(curve: NurbsCurve, direction: np.ndarray, v_range: tuple[float, float] = (0.0, 1.0)) -> NurbsSurface:
    """Tabulated cylinder (IGES 122): ``S(u, v) = C(u) + v d``, u the curve parameter.

    Parameters
    ----------
    curve : NurbsCurve
        3-D directrix.
    direction : (3,) float, mm
        ``d``; for IGES 122 the generatrix terminate point minus the curve's start.
    v_range : (2,) float
        IGES uses ``[0, 1]``.
    """
    if not isinstance(curve, NurbsCurve) or curve.dim != 3:
        raise GeometryError("extrusion_surface: expected a 3-D NurbsCurve")
    d = _vector(direction, "extrusion_surface (direction)", (3,))
    if not np.any(d):
        raise GeometryError("extrusion_surface: the direction is zero")
    v0, v1 = _range(v_range, "extrusion_surface (v_range)")
    ctrl = curve.control_points[:, None, :] + np.array([v0, v1])[None, :, None] * d
    return NurbsSurface(curve.degree, 1, curve.knots, [v0, v0, v1, v1], ctrl, np.repeat(curve.weights[:, None], 2, 1))


def ruled_surface(curve_a: NurbsCurve, curve_b: NurbsCurve) -> NurbsSurface:
    """Ruled surface (IGES 118 form 0): ``S(u, v) = (1 - v) A(u) + v B(u)``, ``u, v`` in ``[0, 1]``.

    The curves are made compatible (:func:`~scanplan.geometry.refine.make_compatible`:
    one degree, one knot vector on ``[0, 1]``, equal relative parameter).  With
    proportional weight functions (polynomial curves, equal rational structure) the
    surface is degree 1 in v on those control points.  Otherwise its exact
    denominator is ``w_A(u) w_B(u)``: the rows are ``A^w w_B`` and ``B^w w_A``
    (:func:`~scanplan.geometry.bspline_kernels.multiply_bsplines`), degree ``2 p`` in u.

    Parameters
    ----------
    curve_a, curve_b : NurbsCurve
        3-D; ``v = 0`` is ``curve_a``.  For IGES DIRFLG = 1 reverse ``curve_b`` first
        (:func:`~scanplan.geometry.refine.reverse_curve`).
    """
    if not all(isinstance(c, NurbsCurve) and c.dim == 3 for c in (curve_a, curve_b)):
        raise GeometryError("ruled_surface: expected two 3-D NurbsCurves")
    a, b = make_compatible([curve_a, curve_b])
    wa, wb = a.weights, b.weights
    if np.abs(wb - wa * float(wa @ wb / (wa @ wa))).max() <= 1e-12 * wb.max():
        ctrl = np.stack([a.control_points, b.control_points], axis=1)
        return NurbsSurface(a.degree, 1, a.knots, [0, 0, 1, 1], ctrl, np.stack([wb, wb], axis=1))
    rows = [
        multiply_bsplines(a.degree, a.knots, np.column_stack([c.control_points * c.weights[:, None], c.weights]), w)
        for c, w in ((a, wb), (b, wa))
    ]
    pw = np.stack([rows[0][2], rows[1][2]], axis=1)
    return NurbsSurface(rows[0][0], 1, rows[0][1], [0, 0, 1, 1], pw[..., :3] / pw[..., 3:], pw[..., 3])


# ---------------------------------------------------------------------------
# Inverse parametrizations (model-space points to analytic parameters)
# ---------------------------------------------------------------------------


def _local(points, origin, axis, ref_dir, what) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rel = _points(points, what) - _vector(origin, f"{what} (origin)", (3,))
    x, y, z = _frame(axis, ref_dir, what)
    return rel @ x, rel @ y, rel @ z


def plane_parameters(points: np.ndarray, origin: np.ndarray, u_axis: np.ndarray, v_axis: np.ndarray) -> np.ndarray:
    """``(u, v)`` of points for :func:`plane_patch`, (m, 2); least squares, exact on the plane.

    Parameters
    ----------
    points : (m, 3) float, mm
    origin, u_axis, v_axis : (3,) float
        As given to :func:`plane_patch`.
    """
    pts = _points(points, "plane_parameters")
    o = _vector(origin, "plane_parameters (origin)", (3,))
    basis = np.stack([_vector(a, "plane_parameters (axes)", (3,)) for a in (u_axis, v_axis)])
    _orthonormal(basis[0], basis[1], 3, "plane_parameters")
    return np.linalg.solve(basis @ basis.T, basis @ (pts - o).T).T


def cylinder_parameters(
    points: np.ndarray, origin: np.ndarray, axis: np.ndarray, ref_dir: np.ndarray, angle_start: float = 0.0
) -> np.ndarray:
    """``(angle, height)`` of points for :func:`cylinder_patch` and IGES 192.

    Parameters
    ----------
    points : (m, 3) float, mm
    origin, axis, ref_dir : (3,) float
    angle_start : float, rad
        Angles come back in ``[angle_start, angle_start + 2 pi)``.

    Returns
    -------
    (m, 2) float
        Angle (rad), height along the axis (mm).
    """
    x, y, z = _local(points, origin, axis, ref_dir, "cylinder_parameters")
    return np.column_stack([_wrap(np.arctan2(y, x), float(angle_start)), z])


def cone_parameters(
    points: np.ndarray, origin: np.ndarray, axis: np.ndarray, ref_dir: np.ndarray, angle_start: float = 0.0
) -> np.ndarray:
    """``(angle, height)`` for :func:`cone_patch` and IGES 194, as :func:`cylinder_parameters`.

    At the apex the angle is undefined; ``angle_start`` is returned there.
    """
    x, y, z = _local(points, origin, axis, ref_dir, "cone_parameters")
    return np.column_stack([_wrap(np.arctan2(y, x), float(angle_start)), z])


def sphere_parameters(
    points: np.ndarray, center: np.ndarray, axis: np.ndarray, ref_dir: np.ndarray, angle_start: float = 0.0
) -> np.ndarray:
    """``(longitude, latitude)`` (m, 2) rad for :func:`sphere_patch` and IGES 196.

    Longitude in ``[angle_start, angle_start + 2 pi)``, latitude in ``[-pi/2, pi/2]``.
    """
    x, y, z = _local(points, center, axis, ref_dir, "sphere_parameters")
    return np.column_stack([_wrap(np.arctan2(y, x), float(angle_start)), np.arctan2(z, np.hypot(x, y))])


def torus_parameters(
    points: np.ndarray, center: np.ndarray, axis: np.ndarray, ref_dir: np.ndarray, major_radius: float,
    angle_start: float = 0.0, minor_angle_start: float = 0.0,
) -> np.ndarray:
    """``(major angle, minor angle)`` (m, 2) rad for :func:`torus_patch` and IGES 198.

    Each in ``[start, start + 2 pi)`` with starts ``angle_start`` and ``minor_angle_start``.
    """
    x, y, z = _local(points, center, axis, ref_dir, "torus_parameters")
    big = _number(major_radius, "torus_parameters (major_radius)", positive=True)
    return np.column_stack([
        _wrap(np.arctan2(y, x), float(angle_start)),
        _wrap(np.arctan2(z, np.hypot(x, y) - big), float(minor_angle_start)),
    ])


def revolution_parameters(
    points: np.ndarray, axis_point: np.ndarray, axis_dir: np.ndarray, ref_dir: np.ndarray, angle_start: float = 0.0
) -> np.ndarray:
    """Angle about the axis and meridian coordinates of points on a surface of revolution.

    With ``ref_dir`` pointing from the axis to a planar generatrix, the angle is the
    v of :func:`revolution_surface` (before :func:`angle_to_nurbs_parameter`).  The
    generatrix parameter u then follows from a closest-point search on the generatrix
    for the point turned back by that angle (:func:`rotate_about_axis`), or from
    ``(axial, radial)`` in the meridian plane.

    Returns
    -------
    (m, 3) float
        Angle (rad, in ``[angle_start, angle_start + 2 pi)``), axial coordinate and
        distance to the axis (mm).
    """
    x, y, z = _local(points, axis_point, axis_dir, ref_dir, "revolution_parameters")
    return np.column_stack([_wrap(np.arctan2(y, x), float(angle_start)), z, np.hypot(x, y)])


def circle_of_arc(curve: NurbsCurve) -> tuple[np.ndarray, np.ndarray, np.ndarray, float] | None:
    """``(center, X, Y, radius)`` where a curve is exactly :func:`circular_arc` of them over its knots.

    The circle through the curve's start and the points a third and two thirds along
    its domain gives the frame (the start at angle ``U[0]``, turning from ``X`` to ``Y``);
    the curve is the arc only if :func:`circular_arc` over ``[U[0], U[-1]]`` rebuilds
    its knots, weights and control points to ``1e-12`` of their extent (so its knots
    are angles and :func:`circular_arc_parameters` inverts it).  None otherwise.
    """
    from scanplan.geometry.nurbs import curve_points

    if curve.degree != 2 or curve.dim not in (2, 3) or curve.weights.size % 2 == 0:
        return None
    a0, a1 = float(curve.knots[0]), float(curve.knots[-1])
    if not 0.0 < a1 - a0 <= _TWO_PI * (1.0 + _ANGLE_TOL):
        return None
    pts = curve_points(curve, a0 + (a1 - a0) * np.array([0.0, 1.0 / 3.0, 2.0 / 3.0]))
    pts = np.pad(pts, ((0, 0), (0, 3 - curve.dim)))
    u, v = pts[1] - pts[0], pts[2] - pts[0]
    n = np.cross(u, v)
    nn = float(n @ n)
    if not nn > 0.0:
        return None
    center = pts[0] + (np.cross(n, u) * (v @ v) - np.cross(n, v) * (u @ u)) / (2.0 * nn)  # circumcenter
    radius = float(np.linalg.norm(pts[0] - center))
    toward = (pts[0] - center) / radius  # the start, at angle a0
    side = np.cross(n / np.sqrt(nn), toward)
    x = np.cos(a0) * toward - np.sin(a0) * side
    y = np.sin(a0) * toward + np.cos(a0) * side
    center, x, y = center[: curve.dim], x[: curve.dim], y[: curve.dim]
    try:
        arc = circular_arc(center, x, y, radius, a0, a1)
    except GeometryError:
        return None
    scale = _ANGLE_TOL * max(float(np.abs(curve.control_points).max()), radius)
    same = (
        arc.knots.shape == curve.knots.shape
        and np.abs(arc.knots - curve.knots).max() <= _ANGLE_TOL * max(1.0, abs(a0), abs(a1))
        and np.abs(arc.weights - curve.weights).max() <= _ANGLE_TOL
        and np.abs(arc.control_points - curve.control_points).max() <= scale
    )
    return (center, x, y, radius) if same else None


def circular_arc_parameters(points: np.ndarray, circle: tuple, angle0: float, angle1: float) -> np.ndarray:
    """NURBS parameters (m,) of the closest points of :func:`circular_arc` ``(*circle, angle0, angle1)``.

    The angle of each point about the centre in the arc's plane, those outside the
    sweep set to the nearer end (the distance to a circle point grows with the angle
    between them), mapped by :func:`angle_to_nurbs_parameter`.
    """
    center, x, y, _ = circle
    a0, a1 = _sweep(angle0, angle1, "circular_arc_parameters")
    rel = np.asarray(points, dtype=float) - center
    turn = np.mod(np.arctan2(rel @ y, rel @ x) - a0, _TWO_PI)
    past = turn - (a1 - a0)
    turn = np.where(past > 0.0, np.where(past < _TWO_PI - turn, a1 - a0, 0.0), turn)
    return angle_to_nurbs_parameter(a0 + turn, a0, a1)


def rotate_about_axis(
    points: np.ndarray, axis_point: np.ndarray, axis_dir: np.ndarray, angles: np.ndarray | float
) -> np.ndarray:
    """Points turned counter-clockwise about an axis (Rodrigues' formula), (m, 3) mm.

    Parameters
    ----------
    points : (m, 3) float, mm
    axis_point, axis_dir : (3,) float
    angles : float or (m,) float, rad
    """
    rel = _points(points, "rotate_about_axis") - _vector(axis_point, "rotate_about_axis (axis_point)", (3,))
    k = _unit(_vector(axis_dir, "rotate_about_axis (axis_dir)", (3,)), "rotate_about_axis (axis_dir)")
    th = np.broadcast_to(np.asarray(angles, dtype=float), rel.shape[:1])[:, None]
    return (
        _vector(axis_point, "rotate_about_axis", (3,))
        + rel * np.cos(th) + np.cross(k, rel) * np.sin(th) + np.outer(rel @ k, k) * (1 - np.cos(th))
    )
