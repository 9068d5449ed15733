"""IGES surface entities decoded into exact descriptions with their parameter spaces.

:func:`decode_surface` reads one IGES 5.3 surface entity into a
:class:`~scanplan.cad.surface_defs.SurfaceDef` (analytic, IGES and NURBS
parametrizations and the exact maps between them, in :mod:`scanplan.cad.surface_defs`).

Each surface is mapped to model space by its own transformation matrix; the
points, directions and curves it points to are first mapped by theirs.  Coordinates
stay in the file's model units.

IGES parameter conventions; those of 128, 120, 190 and 192 are checked against the
142 and 508 parameter curves of the files in ``shared/data/iges`` (SolidWorks,
Spatial, CATIA, EUCLID and Open CASCADE exports; ``tests/test_cad_surfaces.py``):

=====  ========================================================================
type   IGES ``(u, v)`` -> analytic parameters
=====  ========================================================================
128    the B-spline ``(u, v)`` themselves (analytic = IGES)
120    ``u`` the generatrix's IGES parameter, ``v`` the rotation angle in radians
       counter-clockwise about the axis line (start to terminate point)
190    form 1: ``(u, v)`` along REFD and NORMAL x REFD, file units (analytic = IGES)
192    ``u`` the angle in degrees from REFD, ``v`` the height along the axis
122    ``u`` in [0, 1] over the directrix's IGES parameter range, ``v`` in [0, 1]
       along the generatrix
118    ``u`` in [0, 1]: relative IGES parameter (form 1) or relative arc length
       (form 0) on both rails, ``v`` in [0, 1] from the first rail to the second
194    ``u`` the angle in degrees, ``v`` the distance along a ruling from the
       circle of radius RADIUS (the Open CASCADE reading; no file here has one)
196    ``u`` longitude and ``v`` latitude in degrees (Open CASCADE reading)
198    ``u`` the minor angle in degrees, ``v`` 360 minus the major angle in degrees
       (Open CASCADE reading)
108    none: the Plane Entity is not parametric
=====  ========================================================================
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from scanplan.cad.curves import (
    EntityParameters, clamp_range, decode_curve, decode_direction, decode_iges_curve, decode_point,
)
from scanplan.cad.parametrization import IgesCurve, relative_arc_length
from scanplan.cad.surface_defs import (
    _DEG, _TWO_PI, BSplineSurfaceDef, ConeDef, CylinderDef, PlaneDef, RevolutionDef, RuledDef, SphereDef,
    SurfaceDef, TabulatedCylinderDef, TorusDef,
)
from scanplan.cad.transforms import apply_transform, entity_transform
from scanplan.errors import GeometryError, IgesError
from scanplan.geometry import conversion
from scanplan.geometry.nurbs import NurbsSurface
from scanplan.geometry.refine import reverse_curve

if TYPE_CHECKING:
    from scanplan.cad.sections import IgesFile

__all__ = ["SURFACE_TYPES", "SurfaceNotSupported", "decode_surface"]

#: Entity types :func:`decode_surface` decodes.
SURFACE_TYPES = (108, 118, 120, 122, 128, 190, 192, 194, 196, 198)


class SurfaceNotSupported(IgesError):
    """A surface entity (or form, or combination of curves) this module cannot represent exactly."""


def decode_surface(iges: IgesFile, de: int) -> SurfaceDef:
    """Decode an IGES surface entity into its exact description.

    Parameters
    ----------
    iges : IgesFile
    de : int
        DE number of a surface entity (types in :data:`SURFACE_TYPES`).

    Returns
    -------
    SurfaceDef
        With the entity's transformation applied (and those of the points,
        directions and curves it points to).

    Raises
    ------
    SurfaceNotSupported
        For an entity type or form not decoded here, or a ruled surface whose
        rails' correspondence has no exact NURBS form here.
    IgesError
        For a malformed entity.
    """
    memo = iges.decoded
    kept = memo.get(("surface", de))
    if kept is not None:  # decoded once per file (failures are raised again, from scratch)
        return kept
    sdef = _decode_surface(iges, de)
    memo[("surface", de)] = sdef
    return sdef


def _decode_surface(iges: IgesFile, de: int) -> SurfaceDef:
    """:func:`decode_surface` without the memo."""
    entry = iges.entries.get(de)
    if entry is None:
        raise iges.error(f"surface pointer {de} names no directory entry")
    decoder = _DECODERS.get(entry.entity_type)
    if decoder is None:
        base = iges.error(f"entity type {entry.entity_type} (form {entry.form}) is not a supported surface", entity=de)
        raise SurfaceNotSupported(base.message, path=base.path, section=base.section, line=base.line, entity=de)
    matrix = entity_transform(iges, de)
    if abs(np.linalg.det(matrix[:3, :3])) <= 1e-300:
        raise iges.error("the surface's transformation matrix is singular", entity=de)
    try:
        return decoder(iges, de, matrix)
    except GeometryError as exc:
        raise iges.error(f"entity type {entry.entity_type}: {exc}", entity=de) from exc


def _unit(vec: np.ndarray) -> np.ndarray:
    return vec / np.linalg.norm(vec)


def _perpendicular(axis: np.ndarray) -> np.ndarray:
    """A fixed unit vector orthogonal to ``axis`` (for unparametrized forms)."""
    z = _unit(axis)
    helper = np.eye(3)[int(np.argmin(np.abs(z)))]
    x = helper - np.dot(helper, z) * z
    return _unit(x)


def _decode_128(iges: IgesFile, de: int, matrix: np.ndarray) -> SurfaceDef:
    """Rational B-Spline Surface Entity (Type 128).

    Parameters K1, K2 (upper indices of the control points in u and v), M1, M2
    (degrees), PROP1-PROP5 (closed u, closed v, polynomial, periodic u, periodic v),
    the K1 + M1 + 2 knots in u and K2 + M2 + 2 in v, the weights and then the
    control points with the u index running fastest, and U0 U1 V0 V1.  PROP3 = 1
    (polynomial) gives unit weights.
    """
    p = EntityParameters(iges, de)
    k1, k2, m1, m2 = (p.integer(i, n) for i, n in enumerate(("K1", "K2", "M1", "M2")))
    if m1 < 1 or m2 < 1 or k1 < m1 or k2 < m2:
        raise iges.error(f"B-spline surface needs M >= 1 and K >= M, got K1={k1} K2={k2} M1={m1} M2={m2}", entity=de)
    polynomial = p.integer(6, "PROP3", 0) == 1
    nu, nv, a = k1 + 1, k2 + 1, 9
    knots_u = p.reals(a, k1 + m1 + 2, "knots in u")
    knots_v = p.reals(a + k1 + m1 + 2, k2 + m2 + 2, "knots in v")
    a += k1 + m1 + k2 + m2 + 4
    weights = p.reals(a, nu * nv, "weights").reshape(nv, nu).T
    ctrl = p.reals(a + nu * nv, 3 * nu * nv, "control points").reshape(nv, nu, 3).transpose(1, 0, 2)
    a += 4 * nu * nv
    if np.any(np.diff(knots_u) < 0) or np.any(np.diff(knots_v) < 0):
        raise iges.error("B-spline surface knots decrease", entity=de)
    if polynomial:
        weights = np.ones((nu, nv))
    elif np.any(weights <= 0):
        raise iges.error("B-spline surface has non-positive weights (PROP3 = 0)", entity=de)
    surface = NurbsSurface(m1, m2, knots_u, knots_v, ctrl, weights)
    if not np.array_equal(matrix, np.eye(4)):
        surface = surface.transformed(matrix)
    d = surface.domain
    bounds = [p.real(a + k, name, d[k]) for k, name in enumerate(("U0", "U1", "V0", "V1"))]
    u0, u1 = clamp_range(iges, de, bounds[0], bounds[1], d[0], d[1])
    v0, v1 = clamp_range(iges, de, bounds[2], bounds[3], d[2], d[3])
    return BSplineSurfaceDef(de, 128, matrix, surface=surface, natural_bounds=(u0, u1, v0, v1))


def _decode_108(iges: IgesFile, de: int, matrix: np.ndarray) -> SurfaceDef:
    """Plane Entity (Type 108): ``A x + B y + C z = D``.

    Form 0 is unbounded; forms 1 (bounded) and -1 (a hole) point (PTR) to a closed
    boundary curve, exposed as :attr:`PlaneDef.boundary`.  The display symbol (X, Y,
    Z, SIZE) is not geometry.  The plane has no IGES parametrization; its analytic
    parameters run along two orthonormal axes through the point nearest the origin.
    """
    entry = iges.entries[de]
    if entry.form not in (-1, 0, 1):
        raise iges.error(f"plane form must be -1, 0 or 1, got {entry.form}", entity=de)
    p = EntityParameters(iges, de)
    normal = np.array([p.real(0, "A"), p.real(1, "B"), p.real(2, "C")])
    d = p.real(3, "D", 0.0)
    if not np.linalg.norm(normal) > 0:
        raise iges.error("plane has a zero normal (A = B = C = 0)", entity=de)
    origin = d * normal / np.dot(normal, normal)
    u_axis = _perpendicular(normal)
    v_axis = np.cross(_unit(normal), u_axis)
    boundary = p.pointer(4, "PTR", required=False) if entry.form != 0 else 0
    plane = PlaneDef(de, 108, matrix, origin=origin, u_axis=u_axis, v_axis=v_axis, boundary=boundary)
    if boundary:
        ctrl = np.vstack([c.control_points for c in decode_curve(iges, boundary)])
        uv = plane.analytic_parameters(ctrl)
        box = (float(uv[:, 0].min()), float(uv[:, 0].max()), float(uv[:, 1].min()), float(uv[:, 1].max()))
        if box[1] > box[0] and box[3] > box[2]:
            object.__setattr__(plane, "natural_bounds", box)
    return plane


#: Parameter layouts of 190-198: indices of DELOC, DEAXIS (or DENRML), DEREFD and the reals.
_AXIAL_LAYOUTS = {
    190: (0, 1, 2, {}),
    192: (0, 1, 3, {"radius": (2, "RADIUS")}),
    194: (0, 1, 4, {"radius": (2, "RADIUS"), "semi_angle": (3, "SANGLE")}),
    196: (0, 2, 3, {"radius": (1, "RADIUS")}),
    198: (0, 1, 4, {"major_radius": (2, "MAJRAD"), "minor_radius": (3, "MINRAD")}),
}


def _decode_axial(iges: IgesFile, de: int, matrix: np.ndarray) -> SurfaceDef:
    """Plane (190), cylindrical (192), conical (194), spherical (196) and toroidal (198) surfaces.

    Parameters: DELOC (a 116 point), DEAXIS (a 123 direction; the normal DENRML of a
    190), the radii (196: RADIUS before DEAXIS; 194: RADIUS and the semi-angle
    SANGLE in degrees), and for form 1 DEREFD (the reference direction, made
    orthogonal to the axis).  Form 0 is unparametrized; a 196 of form 0 has no
    axis (+z is taken).  A 190 of form 1 is ``L + u R + v (N x R)``.
    """
    entry = iges.entries[de]
    if entry.form not in (0, 1):
        raise iges.error(f"entity type {entry.entity_type} form must be 0 or 1, got {entry.form}", entity=de)
    loc_i, axis_i, ref_i, reals = _AXIAL_LAYOUTS[entry.entity_type]
    p = EntityParameters(iges, de)
    location = decode_point(iges, p.pointer(loc_i, "DELOC"))
    if entry.entity_type == 196 and entry.form == 0:
        axis = np.array([0.0, 0.0, 1.0])
    else:
        axis = _unit(decode_direction(iges, p.pointer(axis_i, "DEAXIS")))
    if entry.form == 1:
        ref = decode_direction(iges, p.pointer(ref_i, "DEREFD"))
        ref = ref - np.dot(ref, axis) * axis
        if not np.linalg.norm(ref) > 1e-9 * np.linalg.norm(ref + axis):
            raise iges.error("the reference direction is parallel to the axis", entity=de)
        ref = _unit(ref)
    else:
        ref = _perpendicular(axis)
    values = {name: p.real(i, iges_name) for name, (i, iges_name) in reals.items()}
    if entry.entity_type == 190:
        return PlaneDef(de, 190, matrix, origin=location, u_axis=ref, v_axis=np.cross(axis, ref), parametrized=entry.form == 1)
    if any(v < 0 for v in values.values()) or values.get("radius", 1.0) == 0 and entry.entity_type != 194:
        raise iges.error(f"expected positive radii, got {values}", entity=de)
    kind = {192: CylinderDef, 194: ConeDef, 196: SphereDef, 198: TorusDef}[entry.entity_type]
    if entry.entity_type == 194:
        if not 0 < values["semi_angle"] < 90:
            raise iges.error(f"cone semi-angle must lie in (0, 90) degrees, got {values['semi_angle']}", entity=de)
        values["semi_angle"] *= _DEG
    if entry.entity_type == 198 and not values["minor_radius"] < values["major_radius"]:
        raise iges.error(f"torus needs MINRAD < MAJRAD, got {values}", entity=de)
    return kind(de, entry.entity_type, matrix, location=location, axis=axis, ref_dir=ref, form=entry.form, **values)


def _curve_for_surface(iges: IgesFile, de: int, what: str) -> IgesCurve:
    curve = decode_iges_curve(iges, de)
    if not curve.pieces:
        raise iges.error(f"the {what} (DE {de}) is unbounded", entity=de)
    if not curve.parametrized:
        raise _unsupported(iges, de, f"the IGES parametrization of the {what} (type {curve.entity_type}) is not supported")
    return curve


def _decode_120(iges: IgesFile, de: int, matrix: np.ndarray) -> SurfaceDef:
    """Surface of Revolution Entity (Type 120): L (axis, a 110 line), C (generatrix), SA, TA.

    The generatrix turns counter-clockwise about the axis, directed from the line's
    start to its terminate point, from the start angle SA to the terminate angle TA
    (radians).  IGES parameters: ``(t, theta)``, ``t`` the generatrix's own parameter.
    """
    p = EntityParameters(iges, de)
    line = p.pointer(0, "L")
    if iges.entries[line].entity_type != 110:
        raise iges.error(f"the axis of a surface of revolution must be a line (110), got type "
                         f"{iges.entries[line].entity_type}", entity=de)
    lp = EntityParameters(iges, line)
    ends = apply_transform(entity_transform(iges, line), np.stack([lp.reals(0, 3, "X1 Y1 Z1"), lp.reals(3, 3, "X2 Y2 Z2")]))
    axis_dir = ends[1] - ends[0]
    if not np.linalg.norm(axis_dir) > 0:
        raise iges.error("the axis line of the surface of revolution has zero length", entity=de)
    sa, ta = p.real(2, "SA", 0.0), p.real(3, "TA", _TWO_PI)
    if not ta > sa or ta - sa > _TWO_PI * (1 + 1e-9):
        raise iges.error(f"surface of revolution needs SA < TA <= SA + 2 pi, got {sa}, {ta}", entity=de)
    ta = min(ta, sa + _TWO_PI)
    gen = _curve_for_surface(iges, p.pointer(1, "C"), "generatrix")
    s0, s1 = gen.joined[0].domain
    return RevolutionDef(de, 120, matrix, natural_bounds=(s0, s1, sa, ta), generatrix=gen, axis_point=ends[0],
                         axis_dir=axis_dir)


def _decode_122(iges: IgesFile, de: int, matrix: np.ndarray) -> SurfaceDef:
    """Tabulated Cylinder Entity (Type 122): DE (directrix), LX LY LZ (terminate point of the generatrix).

    ``S(u, v) = C(t) + v (L - C(a))`` with ``t = a + u (b - a)`` over the directrix's
    parameter range ``[a, b]``; ``u, v`` in [0, 1].
    """
    p = EntityParameters(iges, de)
    directrix = _curve_for_surface(iges, p.pointer(0, "DE"), "directrix")
    curve = directrix.joined[0]
    direction = p.reals(1, 3, "LX LY LZ") - curve.control_points[0]
    if not np.linalg.norm(direction) > 0:
        raise iges.error("the generatrix of the tabulated cylinder has zero length", entity=de)
    s0, s1 = curve.domain
    return TabulatedCylinderDef(de, 122, matrix, natural_bounds=(s0, s1, 0.0, 1.0), directrix=directrix,
                                direction=direction)


def _decode_118(iges: IgesFile, de: int, matrix: np.ndarray) -> SurfaceDef:
    """Ruled Surface Entity (Type 118): DE1, DE2 (rails), DIRFLG, DEVFLG.

    Form 1 joins points of equal relative IGES parameter, form 0 points of equal
    relative arc length; DIRFLG = 1 joins the first rail's start to the second's
    end.  The NURBS ruled surface joins points of equal relative NURBS parameter of
    the compatible rails, so it is the IGES surface exactly when the two
    correspondences agree; this is checked on 257 samples (relative deviation
    1e-9) and :class:`SurfaceNotSupported` raised otherwise.
    """
    entry = iges.entries[de]
    if entry.form not in (0, 1):
        raise iges.error(f"ruled surface form must be 0 or 1, got {entry.form}", entity=de)
    p = EntityParameters(iges, de)
    rail_a = _curve_for_surface(iges, p.pointer(0, "DE1"), "first rail")
    rail_b = _curve_for_surface(iges, p.pointer(1, "DE2"), "second rail")
    reverse = p.integer(2, "DIRFLG", 0) == 1
    curve_a, curve_b = rail_a.joined[0], rail_b.joined[0]
    if reverse:
        curve_b = reverse_curve(curve_b)
    arc_table = None
    if entry.form == 1:
        # the normalized NURBS parameter each rail reaches at equal relative IGES parameter
        u = np.linspace(0.0, 1.0, 257)
        rel = []
        for rail, x in ((rail_a, u), (rail_b, 1.0 - u if reverse else u)):
            lo, hi = rail.joined[0].domain
            rel.append((rail.relative_parameters(x) - lo) / (hi - lo))
        deviation = np.abs(rel[0] - (1.0 - rel[1] if reverse else rel[1])).max()
    else:
        s = np.linspace(0.0, 1.0, 1025)
        lam = [relative_arc_length(c, c.domain[0] + s * (c.domain[1] - c.domain[0])) for c in (curve_a, curve_b)]
        deviation = np.abs(lam[0] - lam[1]).max()
        arc_table = (s, lam[0])
    if deviation > 1e-9:
        kind = "parameter" if entry.form == 1 else "arc length"
        raise _unsupported(iges, de, f"the rails' correspondence by relative {kind} differs from the NURBS ruled "
                           f"surface's by {deviation:.3g}")
    return RuledDef(de, 118, matrix, natural_bounds=(0.0, 1.0, 0.0, 1.0), surface=conversion.ruled_surface(curve_a, curve_b),
                    rail=rail_a, form=entry.form, arc_table=arc_table)


def _unsupported(iges: IgesFile, de: int, message: str) -> SurfaceNotSupported:
    base = iges.error(message, entity=de)
    return SurfaceNotSupported(base.message, path=base.path, section=base.section, line=base.line, entity=de)


_DECODERS = {108: _decode_108, 118: _decode_118, 120: _decode_120, 122: _decode_122, 128: _decode_128,
             **{t: _decode_axial for t in _AXIAL_LAYOUTS}}
