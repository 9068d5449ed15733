"""IGES curve entities decoded into exact NURBS curves.

Each decoder reads the parameter layout of one IGES 5.3 curve entity, builds the
exact NURBS of its definition-space geometry, and maps it to model space with the
entity's transformation matrix (:func:`scanplan.cad.transforms.entity_transform`).
Affine maps move control points and keep weights, so every result is exact.

Supported entities (IGES 5.3 chapter 4):

====  ==========================================  ====================================
type  entity                                      IGES parameter ``t`` kept here
====  ==========================================  ====================================
100   Circular Arc                                angle in radians from the definition
                                                  x axis, counter-clockwise
102   Composite Curve                             constituents' ranges concatenated
104   Conic Arc (forms 1 ellipse, 2 hyperbola,    not mapped (trace only)
      3 parabola)
106   Copious Data, forms 1-3, 11-13, 63          not mapped (trace only)
110   Line (form 0)                               ``P1 + t (P2 - P1)``, ``t`` in [0, 1]
112   Parametric Spline Curve                     the spline parameter ``u``
126   Rational B-Spline Curve                     the B-spline parameter in [V0, V1]
====  ==========================================  ====================================

Lines of forms 1 and 2 (semi-bounded and unbounded) are skipped with an
:class:`~scanplan.cad.sections.IgesWarning`.  Entity 116 (Point) and 123
(Direction) are not curves; :func:`decode_point` and :func:`decode_direction` read
them.  Any other type raises :class:`CurveNotSupported`, which a caller may catch to
skip the entity with a warning.

Coordinates stay in the file's model units; :attr:`IgesFile.units` gives the
factor to millimetres.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Callable

import numpy as np

from scanplan.cad.parametrization import IgesCurve
from scanplan.cad.sections import IgesWarning
from scanplan.cad.transforms import apply_to_vectors, apply_transform, entity_transform
from scanplan.errors import GeometryError, IgesError
from scanplan.geometry import conics, conversion, power_basis
from scanplan.geometry.nurbs import NurbsCurve
from scanplan.geometry.refine import curve_from_polyline, extract_curve

if TYPE_CHECKING:
    from scanplan.cad.sections import IgesFile

__all__ = [
    "CURVE_TYPES",
    "CurveNotSupported",
    "EntityParameters",
    "decode_curve",
    "decode_iges_curve",
    "decode_point",
    "decode_direction",
    "clamp_range",
]

#: Entity types :func:`decode_curve` decodes.
CURVE_TYPES = (100, 102, 104, 106, 110, 112, 126)

#: Copious Data forms read as polylines: point lists (1-3) and linear paths (11-13),
#: and the simple closed planar curve (63).
_COPIOUS_FORMS = (1, 2, 3, 11, 12, 13, 63)

#: Relative distance below which the start and end of an arc or conic coincide.
_CLOSED_RTOL = 1e-12


class CurveNotSupported(IgesError):
    """An entity that is not a curve this module decodes (or not in a supported form).

    Attributes
    ----------
    entity_type : int
    form : int
    """

    def __init__(self, message: str, *, entity_type: int, form: int, **where) -> None:
        self.entity_type = int(entity_type)
        self.form = int(form)
        super().__init__(message, **where)


def _not_supported(iges: IgesFile, de: int, message: str) -> CurveNotSupported:
    base = iges.error(message, entity=de)
    entry = iges.entries[de]
    return CurveNotSupported(
        base.message,
        entity_type=entry.entity_type,
        form=entry.form,
        path=base.path,
        section=base.section,
        line=base.line,
        entity=base.entity,
    )


@dataclass(frozen=True, eq=False)
class EntityParameters:
    """Typed access to one entity's parameter list, with errors that name the entity.

    Parameters
    ----------
    iges : IgesFile
    de : int
        DE number of the entity.
    """

    iges: IgesFile
    de: int

    @cached_property
    def values(self) -> tuple:
        """The raw parameter values after the entity type number."""
        return self.iges.parameters.get(self.de, ())

    def __len__(self) -> int:
        return len(self.values)

    def _error(self, message: str) -> IgesError:
        entry = self.iges.entries.get(self.de)
        kind = f"entity type {entry.entity_type}" if entry is not None else "entity"
        return self.iges.error(f"{kind}: {message}", entity=self.de)

    def real(self, index: int, name: str, default: float | None = None) -> float:
        """Parameter ``index`` (0-based, after the type number) as a real.

        A defaulted (empty) field or one past the end gives ``default``; without a
        default it raises :class:`IgesError`.
        """
        vals = self.values
        value = vals[index] if index < len(vals) else None
        if value is None:
            if default is None:
                raise self._error(f"parameter {index + 1} ({name}) is missing")
            return float(default)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self._error(f"parameter {index + 1} ({name}): expected a number, got {value!r}")
        return float(value)

    def integer(self, index: int, name: str, default: int | None = None) -> int:
        """Parameter ``index`` as an integer (a real with an integral value is accepted)."""
        vals = self.values
        value = vals[index] if index < len(vals) else None
        if value is None:
            if default is None:
                raise self._error(f"parameter {index + 1} ({name}) is missing")
            return int(default)
        if isinstance(value, float) and value.is_integer():
            return int(value)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self._error(f"parameter {index + 1} ({name}): expected an integer, got {value!r}")
        return value

    def pointer(self, index: int, name: str, *, required: bool = True) -> int:
        """Parameter ``index`` as a DE pointer; 0 (null) allowed only when not ``required``."""
        de = abs(self.integer(index, name, default=0))
        if de == 0:
            if required:
                raise self._error(f"parameter {index + 1} ({name}) is a null pointer")
            return 0
        if de not in self.iges.entries:
            raise self._error(f"parameter {index + 1} ({name}) points to DE {de}, which does not exist")
        return de

    def reals(self, start: int, count: int, name: str) -> np.ndarray:
        """``count`` consecutive reals from ``start``, as a (count,) array."""
        vals = self.values
        if start + count > len(vals):
            raise self._error(
                f"expected {count} values of {name} from parameter {start + 1}, "
                f"the entity has only {len(vals)} parameters"
            )
        chunk = vals[start : start + count]
        try:
            arr = np.array(chunk, dtype=float)
        except (TypeError, ValueError):
            bad = next(k for k, v in enumerate(chunk) if isinstance(v, (str, type(None))))
            raise self._error(f"parameter {start + bad + 1} ({name}): expected a number, got {chunk[bad]!r}") from None
        if not np.isfinite(arr).all():
            raise self._error(f"non-finite values among {name}")
        return arr

    def real_runs(self, start: int, runs: tuple[tuple[int, str], ...]) -> np.ndarray:
        """Consecutive runs of reals from ``start`` as one array, converted in one step.

        Parameters
        ----------
        start : int
        runs : tuple of (int, str)
            ``(count, name)`` of each run, in order.

        Returns
        -------
        (total,) float
            The runs end to end.  Where the values do not convert in one step they
            are read run by run with :meth:`reals`, whose errors name the run.
        """
        total = sum(count for count, _ in runs)
        vals = self.values
        if start + total <= len(vals):
            try:
                arr = np.array(vals[start : start + total], dtype=float)
            except (TypeError, ValueError, OverflowError):
                arr = None
            if arr is not None and np.isfinite(arr).all():
                return arr
        parts = []
        for count, name in runs:
            parts.append(self.reals(start, count, name))
            start += count
        return np.concatenate(parts)


def _affine_map(t0: float, t1: float, s0: float, s1: float) -> Callable[[np.ndarray], np.ndarray]:
    scale = (s1 - s0) / (t1 - t0)

    def f(t: np.ndarray) -> np.ndarray:
        return s0 + (np.asarray(t, dtype=float) - t0) * scale

    return f


def _shifted(f: Callable[[np.ndarray], np.ndarray], shift: float) -> Callable[[np.ndarray], np.ndarray]:
    def g(t: np.ndarray) -> np.ndarray:
        return f(np.asarray(t, dtype=float) - shift)

    return g


# ---------------------------------------------------------------------------
# Public entry points
# ---------------------------------------------------------------------------


def decode_curve(iges: IgesFile, de: int, *, parametric: bool = False) -> list[NurbsCurve]:
    """Decode an IGES curve entity into exact NURBS curves.

    Parameters
    ----------
    iges : IgesFile
    de : int
        DE number of a curve entity (types in :data:`CURVE_TYPES`).
    parametric : bool
        True for a curve of a surface's parameter space (a 142's BPTR, a 508's
        parameter curves; entity use 05): the transform is applied, then z dropped,
        and 2D curves come back.

    Returns
    -------
    list of NurbsCurve
        The pieces from the curve's start to its end in the IGES direction; 3D
        model-space curves (file units), or 2D parameter-space curves.  Empty for a
        line of form 1 or 2 (skipped with a warning).

    Raises
    ------
    CurveNotSupported
        For an entity type or form not decoded here.
    IgesError
        For a malformed entity (missing parameters, bad counts, cycles in 102s).
    """
    pieces = decode_iges_curve(iges, de).pieces
    if not parametric:
        return list(pieces)
    return [c.with_control_points(c.control_points[:, :2]) for c in pieces]


def decode_iges_curve(iges: IgesFile, de: int) -> IgesCurve:
    """Decode a curve entity together with its IGES parametrization.

    Surfaces defined from curves (120, 122, 118) are parametrized by the IGES
    parameter of those curves; :meth:`IgesCurve.nurbs_parameters` maps it to the
    parameter of the NURBS pieces.

    Parameters
    ----------
    iges : IgesFile
    de : int

    Returns
    -------
    IgesCurve
        Model-space (file units) 3D pieces.
    """
    return _decode(iges, de, ())


def decode_point(iges: IgesFile, de: int) -> np.ndarray:
    """The model-space position of a Point Entity (Type 116).

    Parameters
    ----------
    iges : IgesFile
    de : int

    Returns
    -------
    (3,) float
        ``(X, Y, Z)`` mapped by the entity's transform (file units).
    """
    _expect(iges, de, 116)
    p = EntityParameters(iges, de)
    xyz = np.array([p.real(0, "X", 0.0), p.real(1, "Y", 0.0), p.real(2, "Z", 0.0)])
    return apply_transform(entity_transform(iges, de), xyz)


def decode_direction(iges: IgesFile, de: int) -> np.ndarray:
    """The model-space vector of a Direction Entity (Type 123), not normalized.

    The entity's transform acts on it as on a vector: its rotation part only.

    Parameters
    ----------
    iges : IgesFile
    de : int

    Returns
    -------
    (3,) float

    Raises
    ------
    IgesError
        When the direction is the zero vector.
    """
    _expect(iges, de, 123)
    p = EntityParameters(iges, de)
    vec = np.array([p.real(0, "X"), p.real(1, "Y"), p.real(2, "Z")])
    vec = apply_to_vectors(entity_transform(iges, de), vec)
    if not np.linalg.norm(vec) > 0:
        raise iges.error("direction entity is the zero vector", entity=de)
    return vec


# ---------------------------------------------------------------------------
# Dispatch and the decoders per type
# ---------------------------------------------------------------------------


def _expect(iges: IgesFile, de: int, entity_type: int) -> None:
    entry = iges.entries.get(de)
    if entry is None:
        raise iges.error(f"no directory entry {de} (expected type {entity_type})")
    if entry.entity_type != entity_type:
        raise iges.error(f"expected entity type {entity_type} at DE {de}, got {entry.entity_type}", entity=de)


def _decode(iges: IgesFile, de: int, stack: tuple[int, ...]) -> IgesCurve:
    """Decode once per file (:attr:`IgesFile.decoded`), repeating the decoder's warnings on every call.

    Failures are not kept: they are raised again, from scratch, each time.  A kept
    curve decoded without a cycle, so ``stack`` (the composites being decoded,
    for cycle detection) cannot meet it again.
    """
    memo = iges.decoded
    key = ("curve", de)
    if key in memo:
        curve, notes = memo[key]
    else:
        failure = None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                curve = _decode_entity(iges, de, stack)
            except Exception as exc:  # raised again below, after the decoder's warnings
                failure = exc
        notes = tuple((w.message, w.category) for w in caught)
        if failure is not None:
            for message, category in notes:
                warnings.warn(message, category, stacklevel=3)
            raise failure
        memo[key] = (curve, notes)
    for message, category in notes:
        warnings.warn(message, category, stacklevel=3)
    return curve


def _decode_entity(iges: IgesFile, de: int, stack: tuple[int, ...]) -> IgesCurve:
    entry = iges.entries.get(de)
    if entry is None:
        raise iges.error(f"curve pointer {de} names no directory entry")
    t = entry.entity_type
    decoder = _DECODERS.get(t)
    if decoder is None:
        raise _not_supported(iges, de, f"entity type {t} (form {entry.form}) is not a supported curve")
    try:
        local = decoder(iges, de, stack)
    except GeometryError as exc:
        raise iges.error(f"entity type {t}: {exc}", entity=de) from exc
    if entry.entity_type != 124 and not entry.transform:
        return local  # no transform pointer: the identity (entity_transform's own shortcut)
    matrix = entity_transform(iges, de)
    if (matrix == _IDENTITY).all():
        return local
    moved = tuple(_transformed(c, matrix) for c in local.pieces)
    return IgesCurve(de, t, moved, local.breaks, local.maps)


_IDENTITY = np.eye(4)
_IDENTITY.setflags(write=False)
_LINE_KNOTS = np.array([0.0, 0.0, 1.0, 1.0])  # IGES 110: t in [0, 1]
_LINE_KNOTS.setflags(write=False)


def _transformed(curve: NurbsCurve, matrix: np.ndarray) -> NurbsCurve:
    return curve.with_control_points(apply_transform(matrix, curve.control_points))


def _as3d(curve: NurbsCurve) -> NurbsCurve:
    if curve.dim == 3:
        return curve
    return curve.with_control_points(np.column_stack([curve.control_points, np.zeros(curve.control_points.shape[0])]))


def _decode_arc(iges: IgesFile, de: int, stack: tuple[int, ...]) -> IgesCurve:
    """Circular Arc Entity (Type 100).

    Parameters ZT, X1 Y1 (centre), X2 Y2 (start), X3 Y3 (terminate) in the
    definition plane z = ZT; the arc runs counter-clockwise (about +z of the
    definition space) from start to terminate, and is a full circle when the two
    points coincide.  The radius is the centre-start distance; the terminate point
    gives the end angle only.  IGES parameter: the angle ``t``,
    ``(X1 + R cos t, Y1 + R sin t, ZT)`` for ``t`` from the start angle to the end
    angle.
    """
    p = EntityParameters(iges, de)
    zt = p.real(0, "ZT", 0.0)
    x1, y1, x2, y2, x3, y3 = p.reals(1, 6, "X1 Y1 X2 Y2 X3 Y3")
    radius = float(np.hypot(x2 - x1, y2 - y1))
    if not radius > 0:
        raise iges.error("circular arc has zero radius (start point at the centre)", entity=de)
    a0 = float(np.arctan2(y2 - y1, x2 - x1)) % (2.0 * np.pi)
    if np.hypot(x3 - x2, y3 - y2) <= _CLOSED_RTOL * radius:
        sweep = 2.0 * np.pi
    else:
        a1 = float(np.arctan2(y3 - y1, x3 - x1))
        sweep = (a1 - a0) % (2.0 * np.pi)
        if sweep <= _CLOSED_RTOL:
            sweep = 2.0 * np.pi
    curve = conversion.circular_arc_xy(np.array([x1, y1, zt]), radius, a0, a0 + sweep)

    def to_nurbs(t: np.ndarray) -> np.ndarray:
        # angles inside [a0, a0 + sweep] (start angle in [0, 2 pi) as the IGES
        # convention has it) are taken as they are; others by whole turns
        rel = np.asarray(t, dtype=float) - a0
        slack = 1e-9 * sweep
        outside = (rel < -slack) | (rel > sweep + slack)
        rel = np.where(outside, np.mod(rel, 2.0 * np.pi), rel)
        return conversion.angle_to_nurbs_parameter(a0 + np.clip(rel, 0.0, sweep), a0, a0 + sweep)

    return IgesCurve(de, 100, (curve,), np.array([a0, a0 + sweep]), (to_nurbs,))


def _decode_composite(iges: IgesFile, de: int, stack: tuple[int, ...]) -> IgesCurve:
    """Composite Curve Entity (Type 102).

    Parameters N, then N pointers to the constituents, in order.  Each constituent
    is decoded recursively with its own transform; the composite's transform acts
    on top (see :func:`_decode`).  IGES parameter: the constituents' parameter
    ranges laid end to end, starting at the first constituent's start value.
    Constituents that yield nothing (unbounded lines) are left out.
    """
    if de in stack:
        chain = " -> ".join(str(s) for s in [*stack, de])
        raise iges.error(f"composite curves contain each other in a cycle ({chain})", entity=de)
    p = EntityParameters(iges, de)
    n = p.integer(0, "N")
    if n < 0 or n + 1 > len(p):
        raise iges.error(f"composite curve declares {n} constituents, has {len(p) - 1} pointers", entity=de)
    pieces: list[NurbsCurve] = []
    breaks: list[float] = []
    maps: list[Callable[[np.ndarray], np.ndarray]] | None = []
    for k in range(n):
        sub_de = p.pointer(1 + k, f"constituent {k + 1}")
        sub = _decode(iges, sub_de, (*stack, de))
        if not sub.pieces:
            continue
        if maps is not None and sub.parametrized:
            b = sub.breaks.tolist()
            shift = (breaks[-1] if breaks else b[0]) - b[0]
            breaks.extend([x + shift for x in (b[1:] if breaks else b)])
            maps.extend([_shifted(f, shift) for f in sub.maps])
        else:
            maps = None
        pieces.extend(sub.pieces)
    if maps is None or not pieces:
        return IgesCurve(de, 102, tuple(pieces))
    return IgesCurve(de, 102, tuple(pieces), np.asarray(breaks), tuple(maps))


def _decode_conic(iges: IgesFile, de: int, stack: tuple[int, ...]) -> IgesCurve:
    """Conic Arc Entity (Type 104), forms 1 (ellipse), 2 (hyperbola), 3 (parabola).

    Parameters A, B, C, D, E, F of ``A x^2 + B x y + C y^2 + D x + E y + F = 0`` in
    the definition plane z = ZT, then X1 Y1 (start) and X2 Y2 (terminate).  An
    ellipse runs counter-clockwise from start to terminate (a full ellipse when they
    coincide); hyperbola and parabola arcs run from start to terminate.
    """
    entry = iges.entries[de]
    if entry.form not in (0, 1, 2, 3):
        raise _not_supported(iges, de, f"conic arc form {entry.form} (expected 1, 2 or 3)")
    p = EntityParameters(iges, de)
    a, b, c, d, e, f = p.reals(0, 6, "A B C D E F")
    zt = p.real(6, "ZT", 0.0)
    x1, y1, x2, y2 = p.reals(7, 4, "X1 Y1 X2 Y2")
    curve = conics.conic_arc_from_implicit(a, b, c, d, e, f, zt, (x1, y1), (x2, y2))
    return IgesCurve(de, 104, (_as3d(curve),))


def _decode_copious(iges: IgesFile, de: int, stack: tuple[int, ...]) -> IgesCurve:
    """Copious Data Entity (Type 106) as a degree-1 polyline.

    Parameters IP (1: x, y pairs at a common z = ZT; 2: x, y, z triples; 3: sextuples
    of a point and a vector), N, then the data.  Forms 1-3 (point lists), 11-13
    (linear paths) and 63 (simple closed planar curve, closed here if the file
    leaves it open); the other forms are annotation and not supported.
    """
    entry = iges.entries[de]
    if entry.form not in _COPIOUS_FORMS:
        raise _not_supported(iges, de, f"copious data form {entry.form} is annotation, not geometry")
    p = EntityParameters(iges, de)
    ip = p.integer(0, "IP")
    n = p.integer(1, "N")
    if ip not in (1, 2, 3):
        raise iges.error(f"copious data IP must be 1, 2 or 3, got {ip}", entity=de)
    if n < 2:
        raise iges.error(f"copious data needs at least 2 points for a curve, got N = {n}", entity=de)
    if ip == 1:
        zt = p.real(2, "ZT", 0.0)
        xy = p.reals(3, 2 * n, "x, y pairs").reshape(n, 2)
        pts = np.column_stack([xy, np.full(n, zt)])
    else:
        stride = 3 if ip == 2 else 6
        pts = p.reals(2, stride * n, "tuples").reshape(n, stride)[:, :3]
    if entry.form == 63 and np.any(pts[0] != pts[-1]):
        pts = np.vstack([pts, pts[:1]])
    return IgesCurve(de, 106, (curve_from_polyline(pts),))


def _decode_line(iges: IgesFile, de: int, stack: tuple[int, ...]) -> IgesCurve:
    """Line Entity (Type 110), form 0: the segment from P1 to P2.

    Parameters X1 Y1 Z1 (start) and X2 Y2 Z2 (terminate).  IGES parameter
    ``P1 + t (P2 - P1)``, ``t`` in [0, 1].  Forms 1 (ray from P1 through P2) and 2
    (line through both) are unbounded: skipped with a warning (no pieces).
    """
    entry = iges.entries[de]
    p = EntityParameters(iges, de)
    ends = p.real_runs(0, ((3, "X1 Y1 Z1"), (3, "X2 Y2 Z2"))).reshape(2, 3)
    if entry.form in (1, 2):
        kind = "semi-bounded" if entry.form == 1 else "unbounded"
        warnings.warn(f"{iges.path}: line DE {de} is {kind} (form {entry.form}); skipped", IgesWarning, stacklevel=4)
        return IgesCurve(de, 110, ())
    if entry.form != 0:
        raise _not_supported(iges, de, f"line form {entry.form} (expected 0, 1 or 2)")
    if (ends[0] == ends[1]).all():
        raise iges.error("line has coincident end points", entity=de)
    # conversion.line_segment without its checks: real_runs() gave two finite 3-vectors
    curve = NurbsCurve(1, _LINE_KNOTS, ends, np.ones(2))
    s0, s1 = 0.0, 1.0
    return IgesCurve(de, 110, (curve,), np.array([0.0, 1.0]), (_affine_map(0.0, 1.0, s0, s1),))


def _decode_parametric_spline(iges: IgesFile, de: int, stack: tuple[int, ...]) -> IgesCurve:
    """Parametric Spline Curve Entity (Type 112).

    Parameters CTYPE (1 linear, 2 quadratic, 3 cubic, 4 Wilson-Fowler, 5 modified
    Wilson-Fowler, 6 B-spline), H (continuity), NDIM (2 or 3), N (segments), the
    N + 1 breakpoints T(1..N+1), then per segment the twelve coefficients
    ``AX BX CX DX AY BY CY DY AZ BZ CZ DZ`` of
    ``X(u) = AX + BX s + CX s^2 + DX s^3``, ``s = u - T(i)`` (the trailing terminal
    values are not needed).  All types are cubic polynomials in this form; the
    degree is the CTYPE's (1, 2 or 3) when the higher coefficients vanish, else 3.
    IGES parameter: ``u`` itself.
    """
    p = EntityParameters(iges, de)
    ctype = p.integer(0, "CTYPE")
    ndim = p.integer(2, "NDIM")
    n = p.integer(3, "N")
    if ctype not in (1, 2, 3, 4, 5, 6):
        raise iges.error(f"parametric spline CTYPE must be 1-6, got {ctype}", entity=de)
    if ndim not in (2, 3):
        raise iges.error(f"parametric spline NDIM must be 2 or 3, got {ndim}", entity=de)
    if n < 1:
        raise iges.error(f"parametric spline needs at least one segment, got N = {n}", entity=de)
    breakpoints = p.reals(4, n + 1, "breakpoints")
    if np.any(np.diff(breakpoints) <= 0):
        raise iges.error("parametric spline breakpoints must increase strictly", entity=de)
    # (n, 3 coordinates, 4 powers)
    coefficients = p.reals(5 + n, 12 * n, "segment coefficients").reshape(n, 3, 4)
    if ndim == 2:
        coefficients[:, 2, 1:] = 0.0
    degree = 3
    hint = {1: 1, 2: 2, 3: 3}.get(ctype, 3)
    if hint < 3 and not np.any(coefficients[:, :, hint + 1 :]):
        degree = hint
    curve = power_basis.polynomial_spline(breakpoints, coefficients[:, :, : degree + 1], degree)
    s0, s1 = curve.domain
    return IgesCurve(
        de, 112, (curve,), breakpoints[[0, -1]], (_affine_map(breakpoints[0], breakpoints[-1], s0, s1),)
    )


def _decode_bspline(iges: IgesFile, de: int, stack: tuple[int, ...]) -> IgesCurve:
    """Rational B-Spline Curve Entity (Type 126).

    Parameters K (upper index of the control points), M (degree), PROP1 (planar),
    PROP2 (closed), PROP3 (1: polynomial, all weights equal), PROP4 (periodic), then
    the K + M + 2 knots T(-M)..T(N+M) with N = 1 + K - M, the K + 1 weights, the
    K + 1 control points (x, y, z), the parameter range V0 V1, and for a planar
    curve its unit normal.  The curve is kept over [V0, V1], extracted exactly by
    knot insertion when that is narrower than the knot range.  IGES parameter: the
    B-spline parameter.
    """
    p = EntityParameters(iges, de)
    k = p.integer(0, "K")
    m = p.integer(1, "M")
    if m < 1:
        raise iges.error(f"B-spline curve degree M must be >= 1, got {m}", entity=de)
    if k < m:
        raise iges.error(f"B-spline curve needs K >= M, got K = {k}, M = {m}", entity=de)
    polynomial = p.integer(4, "PROP3", 0) == 1
    n_knots = k + m + 2
    data = p.real_runs(6, ((n_knots, "knots"), (k + 1, "weights"), (3 * (k + 1), "control points")))
    knots, weights = data[:n_knots], data[n_knots : n_knots + k + 1]
    ctrl = data[n_knots + k + 1 :].reshape(k + 1, 3)
    base = 7 + n_knots + 4 * k + 3
    if polynomial:
        weights = np.ones(k + 1)
    try:
        curve = NurbsCurve(m, knots, ctrl, weights)
    except GeometryError:  # it checks knot order and weights too; these errors say it in IGES terms
        if (knots[1:] < knots[:-1]).any():
            raise iges.error("B-spline curve knots decrease", entity=de) from None
        if (weights <= 0).any():
            raise iges.error("B-spline curve has non-positive weights (PROP3 = 0)", entity=de) from None
        raise
    lo, hi = curve.domain
    v0 = p.real(base, "V0", lo)
    v1 = p.real(base + 1, "V1", hi)
    v0, v1 = clamp_range(iges, de, v0, v1, lo, hi)
    if v0 > lo or v1 < hi:
        curve = extract_curve(curve, v0, v1)
    return IgesCurve(de, 126, (curve,), np.array([v0, v1]), (_identity,))


def _identity(t: np.ndarray) -> np.ndarray:
    return np.asarray(t, dtype=float)


def clamp_range(iges: IgesFile, de: int, v0: float, v1: float, lo: float, hi: float) -> tuple[float, float]:
    """A parameter range ``[v0, v1]`` of entity ``de`` checked against the knot range ``[lo, hi]``.

    Ends within 1e-9 of the knot range's length outside it (rounding in the file)
    are moved onto it; a range that is empty or reaches further raises IgesError.
    """
    slack = 1e-9 * max(hi - lo, 1e-300)
    if v0 < lo - slack or v1 > hi + slack or not v1 > v0:
        raise iges.error(
            f"parameter range [{v0}, {v1}] must be increasing and inside the knot range [{lo}, {hi}]", entity=de
        )
    v0, v1 = max(v0, lo), min(v1, hi)
    if v0 - lo <= slack:
        v0 = lo
    if hi - v1 <= slack:
        v1 = hi
    return v0, v1


_DECODERS: dict[int, Callable[[IgesFile, int, tuple[int, ...]], IgesCurve]] = {
    100: _decode_arc,
    102: _decode_composite,
    104: _decode_conic,
    106: _decode_copious,
    110: _decode_line,
    112: _decode_parametric_spline,
    126: _decode_bspline,
}
