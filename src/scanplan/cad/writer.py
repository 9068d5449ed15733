"""Write trimmed NURBS faces as an IGES 5.3 file (entities 128, 126, 142 and 144).

Every face becomes

* a 128 rational B-spline surface (IGES 5.3, section 4.24),
* for each trim loop a 142 curve on a parametric surface (4.32) pointing to a
  126 rational B-spline curve in the surface's parameter space (entity use flag
  05) and to a 126 curve in model space (4.23), the exact image ``S(B(t))`` of the
  parameter-space curve (:func:`scanplan.geometry.composition.curve_on_surface`);
  both being exact, the 142 says so (PREF = 3),
* a 144 trimmed surface (4.34) with ``N1 = 1``, the outer loop and ``N2`` holes.

The file is the fixed-format ASCII form of chapter 2: Start, Global (the 26
parameters of 2.2.4.3), Directory Entry (two 80-column records per entity,
2.2.4.4), Parameter Data (columns 1-64, the entity's DE number in 65-72,
2.2.4.5) and Terminate (2.2.4.6) sections.  Reals are written with Python's
shortest round-trip representation, so every knot, weight and coordinate reads
back bit for bit.  Nothing depends on the clock: the file's dates come from the
``timestamp`` argument, so the same faces always give the same bytes.
"""

from __future__ import annotations

import os
import re
import textwrap
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from scanplan.cad.units import FLAG_UNITS, canonical_unit_name
from scanplan.errors import GeometryError, IgesError, ScanplanError
from scanplan.files import write_atomic
from scanplan.geometry.composition import curve_on_surface
from scanplan.geometry.nurbs import (
    NurbsCurve,
    NurbsSurface,
    curve_derivatives,
    curve_points,
    surface_derivatives,
)
from scanplan.geometry.trim import TrimmedDomain, polygon_signed_area

__all__ = [
    "DEFAULT_TIMESTAMP",
    "TrimmedFace",
    "format_iges",
    "write_iges",
]

#: Date and time written into the global section (parameters 18 and 25) unless
#: the caller gives one: IGES 5.3 form ``YYYYMMDD.HHNNSS``.
DEFAULT_TIMESTAMP = "20000101.000000"

_TIMESTAMP_RE = re.compile(r"[0-9]{8}\.[0-9]{6}")
_DOMAIN_SLACK = 1e-6  # loops may leave the domain by this fraction of its range (then clipped)
_RESOLUTION_MM = 1e-6  # global parameter 19, before conversion to the file's unit
_IGES_5_3 = 11  # global parameter 23
_PREPROCESSOR = "scanplan.cad.writer 1"
_P_WIDTH = 64
_G_WIDTH = 72


# ---------------------------------------------------------------------------
# The faces to write
# ---------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class TrimmedFace:
    """A face to write: a NURBS surface and its trim loops as parameter-space curves.

    Parameters
    ----------
    surface : NurbsSurface
        Control points in mm.
    outer : NurbsCurve or None
        Closed 2D curve in the surface's (u, v) bounding the face; None for the
        parameter rectangle ``surface.domain``.
    holes : tuple of NurbsCurve
        Closed 2D curves inside ``outer``.

    Notes
    -----
    The loops are stored oriented as a 144 entity reads them with the face on
    their left: ``outer`` counter-clockwise and holes clockwise in the (u, v)
    plane; a loop given the other way round is stored reversed (same point set).
    A loop may leave the surface domain by rounding (up to 1e-6 of the parameter
    range); a polyline loop (degree 1) is then stored with its vertices clipped to
    the domain.
    """

    surface: NurbsSurface
    outer: NurbsCurve | None = None
    holes: tuple[NurbsCurve, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.surface, NurbsSurface):
            raise GeometryError(f"TrimmedFace: expected a NurbsSurface, got {type(self.surface).__name__}")
        if self.outer is None:
            u0, u1, v0, v1 = self.surface.domain
            outer = _closed_polyline(np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]]))
        else:
            outer = self.outer
        outer = _oriented_loop(self.surface, outer, counter_clockwise=True, what="outer loop")
        holes = tuple(
            _oriented_loop(self.surface, h, counter_clockwise=False, what=f"hole {k}")
            for k, h in enumerate(self.holes)
        )
        object.__setattr__(self, "outer", outer)
        object.__setattr__(self, "holes", holes)

    @classmethod
    def from_domain(cls, surface: NurbsSurface, domain: TrimmedDomain) -> TrimmedFace:
        """A face whose loops are the closed uv polylines of a :class:`TrimmedDomain`.

        Each polyline becomes a degree-1 curve parametrized by cumulative chord length
        in (u, v).
        """
        if not isinstance(domain, TrimmedDomain):
            raise GeometryError(f"TrimmedFace.from_domain: expected a TrimmedDomain, got {type(domain).__name__}")
        return cls(surface, _closed_polyline(domain.outer), tuple(_closed_polyline(h) for h in domain.holes))

    @property
    def loops(self) -> tuple[NurbsCurve, ...]:
        """Outer loop followed by the holes."""
        return (self.outer, *self.holes)


def _closed_polyline(loop: np.ndarray) -> NurbsCurve:
    """Degree-1 closed curve through the vertices of a loop, chord-length parameters."""
    pts = np.vstack([loop, loop[:1]])
    params = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return NurbsCurve(1, np.concatenate([[0.0], params, [params[-1]]]), pts, np.ones(pts.shape[0]))


def _sample_parameters(curve: NurbsCurve, per_span: int) -> np.ndarray:
    """``per_span`` parameters in every non-empty knot span, both ends included."""
    t0, t1 = curve.domain
    knots = np.unique(curve.knots[(curve.knots >= t0) & (curve.knots <= t1)])
    s = np.linspace(0.0, 1.0, per_span, endpoint=False)
    inner = (knots[:-1, None] + s[None, :] * np.diff(knots)[:, None]).ravel()
    return np.concatenate([inner, [t1]])


def _oriented_loop(surface: NurbsSurface, curve: NurbsCurve, counter_clockwise: bool, what: str) -> NurbsCurve:
    if not isinstance(curve, NurbsCurve) or curve.dim != 2:
        got = f"{curve.dim}D NurbsCurve" if isinstance(curve, NurbsCurve) else type(curve).__name__
        raise GeometryError(f"TrimmedFace {what}: expected a 2D NurbsCurve in (u, v), got {got}")
    u0, u1, v0, v1 = surface.domain
    ends = curve_points(curve, np.array(curve.domain))
    gap = np.abs(ends[1] - ends[0])
    if gap[0] > 1e-9 * (u1 - u0) or gap[1] > 1e-9 * (v1 - v0):
        raise GeometryError(f"TrimmedFace {what}: expected a closed curve, got ends {gap.tolist()} apart in (u, v)")
    lo_d, hi_d = np.array([u0, v0]), np.array([u1, v1])
    slack = _DOMAIN_SLACK * (hi_d - lo_d)
    uv = curve_points(curve, _sample_parameters(curve, 16))
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    if np.any(lo < lo_d - slack) or np.any(hi > hi_d + slack):
        raise GeometryError(
            f"TrimmedFace {what}: expected a loop inside the surface domain u [{u0}, {u1}], v [{v0}, {v1}], "
            f"got u [{lo[0]}, {hi[0]}], v [{lo[1]}, {hi[1]}]"
        )
    if curve.degree == 1 and (np.any(lo < lo_d) or np.any(hi > hi_d)):
        curve = NurbsCurve(1, curve.knots, np.clip(curve.control_points, lo_d, hi_d), curve.weights)
        uv = curve_points(curve, _sample_parameters(curve, 16))
    area = polygon_signed_area(uv[:-1])
    if area == 0.0:
        raise GeometryError(f"TrimmedFace {what}: the loop encloses no area")
    if (area > 0) != counter_clockwise:
        lo_t, hi_t = curve.domain
        curve = NurbsCurve(curve.degree, (lo_t + hi_t) - curve.knots[::-1], curve.control_points[::-1],
                           curve.weights[::-1])
    return curve


def _as_face(item: object, index: int) -> TrimmedFace:
    if isinstance(item, TrimmedFace):
        return item
    if isinstance(item, tuple) and len(item) == 2:
        surface, domain = item
    elif hasattr(item, "surface") and hasattr(item, "domain"):
        surface, domain = item.surface, item.domain
    else:
        raise GeometryError(
            f"write_iges: face {index}: expected a TrimmedFace, a (NurbsSurface, TrimmedDomain) pair or an "
            f"object with .surface and .domain, got {type(item).__name__}"
        )
    if not isinstance(surface, NurbsSurface):
        raise GeometryError(f"write_iges: face {index}: expected a NurbsSurface, got {type(surface).__name__}")
    return TrimmedFace.from_domain(surface, domain)


# ---------------------------------------------------------------------------
# Property flags
# ---------------------------------------------------------------------------


def _close(a: np.ndarray, b: np.ndarray, atol: float) -> bool:
    return bool(np.all(np.linalg.norm(a - b, axis=-1) <= atol + 1e-9 * np.maximum(
        np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1))))


def _curve_flags(curve: NurbsCurve, resolution: float) -> tuple[int, int, int, int, np.ndarray]:
    """PROP1-PROP4 of a 126 entity and its plane normal (IGES 5.3, 4.23).

    Planar: the control points lie within ``resolution`` of one plane (a 2D curve
    always, normal +z), the plane through the first control point, the one
    farthest from it and the one farthest from their line (elementwise
    arithmetic only, so the written normal does not depend on a LAPACK build).
    Closed: ``C(t0) = C(t1)``.  Polynomial: all weights equal.  Periodic: closed
    with equal derivatives of orders 1 to ``p - 1`` at both ends.
    """
    if curve.dim == 2:
        planar, normal = 1, np.array([0.0, 0.0, 1.0])
    else:
        rel = curve.control_points - curve.control_points[0]
        far = rel[np.argmax(np.einsum("ij,ij->i", rel, rel))]
        cross = np.cross(far, rel)
        normal = cross[np.argmax(np.einsum("ij,ij->i", cross, cross))]
        if not np.linalg.norm(normal) > 1e-12 * float(far @ far):  # a straight line: any perpendicular
            normal = np.cross(far, np.eye(3)[np.argmin(np.abs(far))])
        normal = normal / np.linalg.norm(normal)
        normal = normal if normal[np.argmax(np.abs(normal))] > 0 else -normal
        planar = int(np.abs(rel @ normal).max() <= resolution)
        if not planar:
            normal = np.zeros(3)
    ders = curve_derivatives(curve, np.array(curve.domain), max(curve.degree - 1, 0))
    closed = int(_close(ders[0, 0], ders[1, 0], resolution))
    periodic = int(closed and curve.degree > 1 and _close(ders[0, 1:], ders[1, 1:], 0.0))
    polynomial = int(np.all(curve.weights == curve.weights[0]))
    return planar, closed, polynomial, periodic, normal


def _surface_flags(surface: NurbsSurface, resolution: float) -> tuple[int, int, int, int, int]:
    """PROP1-PROP5 of a 128 entity (IGES 5.3, 4.24).

    Closed in u: ``S(u0, v) = S(u1, v)`` at 8 parameters in every v span (and
    likewise in v).  Polynomial: all weights equal.  Periodic in u: closed in u
    with equal u-derivatives of orders 1 to ``p - 1`` across the seam.
    """
    u0, u1, v0, v1 = surface.domain
    flags = []
    for axis in (0, 1):
        other = surface.knots_v if axis == 0 else surface.knots_u
        lo, hi = (v0, v1) if axis == 0 else (u0, u1)
        knots = np.unique(other[(other >= lo) & (other <= hi)])
        s = np.linspace(0.0, 1.0, 8, endpoint=False)
        w = np.concatenate([(knots[:-1, None] + s * np.diff(knots)[:, None]).ravel(), [hi]])
        a = np.full(w.size, u0 if axis == 0 else v0)
        b = np.full(w.size, u1 if axis == 0 else v1)
        order = max((surface.degree_u if axis == 0 else surface.degree_v) - 1, 0)
        if axis == 0:
            da, db = surface_derivatives(surface, a, w, order), surface_derivatives(surface, b, w, order)
            da, db = da[:, :, 0], db[:, :, 0]
        else:
            da, db = surface_derivatives(surface, w, a, order), surface_derivatives(surface, w, b, order)
            da, db = da[:, 0, :], db[:, 0, :]
        closed = _close(da[:, 0], db[:, 0], resolution)
        periodic = closed and order > 0 and _close(da[:, 1:], db[:, 1:], 0.0)
        flags.append((int(closed), int(periodic)))
    polynomial = int(np.all(surface.weights == surface.weights.flat[0]))
    return flags[0][0], flags[1][0], polynomial, flags[0][1], flags[1][1]


# ---------------------------------------------------------------------------
# Formatting (IGES 5.3, chapter 2)
# ---------------------------------------------------------------------------


def _real(x: float) -> str:
    """A real in IGES form from Python's shortest round-trip ``repr``: ``1.5``, ``1.0E-7``."""
    text = repr(float(x) + 0.0)
    mantissa, _, exponent = text.partition("e")
    if "." not in mantissa:
        mantissa += ".0"
    return f"{mantissa}E{int(exponent)}" if exponent else mantissa


def _reals(values: Iterable[float]) -> list[str]:
    return [_real(x) for x in np.asarray(values, dtype=float).ravel().tolist()]


def _hollerith(text: str) -> str:
    return f"{len(text)}H{text}" if text else ""


def _records(tokens: Sequence[str], width: int) -> list[str]:
    """Pack ``token, token, ...;`` into records of ``width`` columns without splitting
    a token across records, except a Hollerith string longer than a whole record."""
    lines: list[str] = []
    current = ""
    for token in tokens:
        if len(current) + len(token) > width:
            if current:
                lines.append(current)
            current = ""
            while len(token) > width:
                lines.append(token[:width])
                token = token[width:]
        current += token
    if current:
        lines.append(current)
    return lines


def _delimited(values: Sequence[str]) -> list[str]:
    return [v + "," for v in values[:-1]] + [values[-1] + ";"]


@dataclass(frozen=True)
class _Entity:
    """One entity before numbering: type, form, status digits, label and parameters."""

    entity_type: int
    form: int
    status: str
    label: str
    subscript: int
    parameters: tuple[str, ...]


def _surface_entity(surface: NurbsSurface, to_file: float, resolution: float, subscript: int) -> _Entity:
    """128 rational B-spline surface (IGES 5.3, 4.24): weights and points with u fastest."""
    n_u, n_v = surface.weights.shape
    p, q = surface.degree_u, surface.degree_v
    prop = _surface_flags(surface, resolution)
    u0, u1, v0, v1 = surface.domain
    params = [
        "128", str(n_u - 1), str(n_v - 1), str(p), str(q), *map(str, prop),
        *_reals(surface.knots_u), *_reals(surface.knots_v),
        *_reals(surface.weights.T),
        *_reals(surface.control_points.transpose(1, 0, 2) * to_file),
        *_reals([u0, u1, v0, v1]),
    ]
    return _Entity(128, 0, "00010000", "SURFACE", subscript, tuple(params))


def _curve_entity(curve: NurbsCurve, to_file: float, resolution: float, parametric: bool, subscript: int) -> _Entity:
    """126 rational B-spline curve (IGES 5.3, 4.23); 2D curves get z = 0 and normal +z."""
    planar, closed, polynomial, periodic, normal = _curve_flags(curve, resolution)
    pts = curve.control_points
    if parametric:
        pts = np.column_stack([pts, np.zeros(pts.shape[0])])
    else:
        pts = pts * to_file
    t0, t1 = curve.domain
    params = [
        "126", str(curve.weights.size - 1), str(curve.degree), str(planar), str(closed), str(polynomial),
        str(periodic), *_reals(curve.knots), *_reals(curve.weights), *_reals(pts), *_reals([t0, t1]),
        *_reals(normal),
    ]
    status = "00010500" if parametric else "00010000"
    return _Entity(126, 0, status, "UVCURVE" if parametric else "CURVE", subscript, tuple(params))


def _entities(faces: Sequence[TrimmedFace], to_file: float, resolution: float) -> list[_Entity]:
    """The entities of all faces in file order.

    A pointer parameter is kept as ``"@k"``, the index of an earlier entity, until
    the DE numbers are known.
    """
    entities: list[_Entity] = []
    for k, face in enumerate(faces, start=1):
        surface_index = len(entities)
        entities.append(_surface_entity(face.surface, to_file, resolution, k))
        loop_indices = []
        for loop in face.loops:
            model = curve_on_surface(face.surface, loop)
            entities.append(_curve_entity(loop, to_file, resolution, True, k))
            entities.append(_curve_entity(model, to_file, resolution, False, k))
            b, c = len(entities) - 2, len(entities) - 1
            # 142: CRTN 0 (unspecified), SPTR, BPTR, CPTR, PREF 3 (both exact: equally preferred)
            entities.append(_Entity(142, 0, "00010000", "TRIMLOOP", k,
                                    ("142", "0", f"@{surface_index}", f"@{b}", f"@{c}", "3")))
            loop_indices.append(len(entities) - 1)
        holes = loop_indices[1:]
        entities.append(_Entity(144, 0, "00000000", "FACE", k, (
            "144", f"@{surface_index}", "1", str(len(holes)), f"@{loop_indices[0]}", *(f"@{i}" for i in holes),
        )))
    return entities


def _directory_and_parameters(entities: list[_Entity]) -> tuple[list[str], list[str], list[int]]:
    """D and P records; returns them and the DE number of every entity."""
    de_numbers = [2 * i + 1 for i in range(len(entities))]
    d_lines: list[str] = []
    p_lines: list[str] = []
    for entity, de in zip(entities, de_numbers):
        values = [str(de_numbers[int(v[1:])]) if v.startswith("@") else v for v in entity.parameters]
        records = _records(_delimited(values), _P_WIDTH)
        pointer = len(p_lines) + 1
        for rec in records:
            p_lines.append(f"{rec:<{_P_WIDTH}}{de:>8}P{len(p_lines) + 1:>7}")
        fields1 = [entity.entity_type, pointer, 0, 0, 0, 0, 0, 0]
        d_lines.append("".join(f"{f:>8}" for f in fields1) + f"{entity.status:>8}D{de:>7}")
        fields2 = [entity.entity_type, 0, 0, len(records), entity.form]
        d_lines.append("".join(f"{f:>8}" for f in fields2) + " " * 16 + f"{entity.label:>8}{entity.subscript:>8}"
                       + f"D{de + 1:>7}")
    return d_lines, p_lines, de_numbers


def _check_text(value: str, what: str) -> str:
    if not isinstance(value, str) or not value.isascii() or not value.isprintable():
        raise IgesError(f"write_iges: {what} must be printable ASCII text, got {value!r}")
    return value


def _build(
    faces: Sequence[object], file_name: str, units: str, system: str, author: str, organization: str,
    timestamp: str,
) -> tuple[str, tuple[int, ...]]:
    if isinstance(faces, (str, bytes)) or not isinstance(faces, Iterable):
        raise GeometryError(f"write_iges: expected a sequence of faces, got {type(faces).__name__}")
    faces = [_as_face(f, k) for k, f in enumerate(faces)]
    if not faces:
        raise GeometryError("write_iges: expected at least one face, got none")
    name = canonical_unit_name(units)
    flags = {unit: flag for flag, (unit, _) in FLAG_UNITS.items()}
    if name is None:
        raise IgesError(f"write_iges: expected a unit name such as 'MM' or 'IN', got {units!r}")
    factor = dict(FLAG_UNITS.values())[name]
    for value, what in ((file_name, "file name"), (system, "system"), (author, "author"),
                        (organization, "organization")):
        _check_text(value, what)
    if not isinstance(timestamp, str) or not _TIMESTAMP_RE.fullmatch(timestamp):
        raise IgesError(f"write_iges: expected a timestamp YYYYMMDD.HHNNSS, got {timestamp!r}")
    to_file = 1.0 / factor
    resolution = _RESOLUTION_MM  # mm: flags are computed on the mm geometry
    entities = _entities(faces, to_file, resolution)
    d_lines, p_lines, de_numbers = _directory_and_parameters(entities)
    max_coord = max(float(np.abs(f.surface.control_points).max()) for f in faces) * to_file

    start_text = f"{system} IGES 5.3 file: {len(faces)} trimmed NURBS faces (entities 128, 126, 142, 144)."
    s_lines = [f"{rec:<{_G_WIDTH}}S{k:>7}" for k, rec in enumerate(textwrap.wrap(start_text, _G_WIDTH), start=1)]
    globals_ = [
        "1H,", "1H;", _hollerith(os.path.splitext(file_name)[0]), _hollerith(file_name), _hollerith(system),
        _hollerith(_PREPROCESSOR), "32", "38", "6", "308", "15", _hollerith(os.path.splitext(file_name)[0]),
        "1.0", str(flags[name]), _hollerith(name), "1", _real(0.1 * to_file), _hollerith(timestamp),
        _real(resolution * to_file), _real(max_coord), _hollerith(author), _hollerith(organization),
        str(_IGES_5_3), "0", _hollerith(timestamp), "",
    ]
    g_lines = [f"{rec:<{_G_WIDTH}}G{k:>7}" for k, rec in enumerate(_records(_delimited(globals_), _G_WIDTH), start=1)]
    terminate = f"S{len(s_lines):>7}G{len(g_lines):>7}D{len(d_lines):>7}P{len(p_lines):>7}"
    t_line = f"{terminate:<{_G_WIDTH}}T{1:>7}"
    text = "\n".join([*s_lines, *g_lines, *d_lines, *p_lines, t_line]) + "\n"
    face_des = tuple(de for e, de in zip(entities, de_numbers) if e.entity_type == 144)
    return text, face_des


def format_iges(
    faces: Sequence[object],
    *,
    file_name: str = "part.igs",
    units: str = "MM",
    system: str = "scanplan",
    author: str = "",
    organization: str = "",
    timestamp: str = DEFAULT_TIMESTAMP,
) -> str:
    """The text of an IGES 5.3 file holding the faces; see :func:`write_iges`.

    Parameters
    ----------
    file_name : str
        Written into global parameters 3, 4 and 12.
    """
    return _build(faces, file_name, units, system, author, organization, timestamp)[0]


def write_iges(
    path: str | os.PathLike,
    faces: Sequence[object],
    *,
    units: str = "MM",
    system: str = "scanplan",
    author: str = "",
    organization: str = "",
    timestamp: str = DEFAULT_TIMESTAMP,
) -> tuple[int, ...]:
    """Write trimmed NURBS faces to an IGES 5.3 file, atomically.

    Parameters
    ----------
    path : str or path-like
        The file; written to a temporary file beside it, then renamed over it.
    faces : sequence
        Each a :class:`TrimmedFace`, a ``(NurbsSurface, TrimmedDomain)`` pair, or
        an object with ``.surface`` and ``.domain`` (such as
        :class:`scanplan.cad.part.Face`); geometry in mm.
    units : str
        Unit of the file (global parameters 14 and 15): ``"MM"``, ``"IN"``, ``"M"``, ...;
        model-space coordinates are converted from mm.
    system : str
        Native system id (global parameter 5), also in the start section.
    author, organization : str
        Global parameters 21 and 22.
    timestamp : str
        ``YYYYMMDD.HHNNSS`` for the file's generation and modification dates
        (global parameters 18 and 25); fixed by default so that output is
        reproducible.

    Returns
    -------
    tuple of int
        DE number of each face's 144 entity, in the order of ``faces`` (the
        face ids :func:`scanplan.load_part` gives them).

    Raises
    ------
    GeometryError
        A face is malformed (loop not closed, outside the surface domain, ...).
    IgesError
        Unknown units, non-ASCII text, a malformed timestamp, or the file cannot
        be written.
    """
    target = os.fspath(path)
    file_name = os.path.basename(target)
    text, face_des = _build(faces, file_name, units, system, author, organization, timestamp)
    try:
        write_atomic(target, text.encode("ascii"))
    except ScanplanError as exc:
        raise IgesError(str(exc), path=target) from None
    return face_des
