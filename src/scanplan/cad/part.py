"""The part model: faces with exact NURBS surfaces and trimmed domains, and the loader."""

from __future__ import annotations

import os
import warnings as _warnings
from collections import Counter
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from scanplan.errors import GeometryError, IgesError, ScanplanError
from scanplan.geometry.nurbs import NurbsSurface
from scanplan.geometry.trim import TrimmedDomain

__all__ = ["Face", "Part", "load_part", "LoadWarning"]


class LoadWarning(UserWarning):
    """A part loaded with something left out (a face that could not be built, an unsupported entity)."""


@dataclass(frozen=True, eq=False)
class Face:
    """One trimmed face of a part, in millimetres.

    Parameters
    ----------
    id : int
        Stable id: the DE number of the face entity; a face placed several times by
        subfigure instances gets ``DE + k * 10**digits`` for its k-th repeat
        (``digits`` the number of digits of the file's largest DE number).
    surface : NurbsSurface
        Exact rational B-spline covering the trimmed face; S_u x S_v points to the
        outward side where the file says which side that is (B-rep solids).
    domain : TrimmedDomain
        Trimmed parameter domain in ``surface``'s (u, v).
    entity_type : int
        IGES type of the face entity (144, 143, 510, or the surface's own type).
    surface_type : int
        IGES type of the underlying surface entity (128, 190, 192, 120, ...).
    entity : int
        DE number of the face entity in the file.
    instance : tuple of int
        DE numbers of the subfigure instances (408) that place it, outermost first.
    """

    id: int
    surface: NurbsSurface
    domain: TrimmedDomain
    entity_type: int
    surface_type: int
    entity: int
    instance: tuple[int, ...] = ()

    @cached_property
    def area_mm2(self) -> float:
        """Area of the trimmed face, mm^2."""
        from scanplan.geometry.sampling import face_area

        return face_area(self.surface, self.domain)

    @cached_property
    def bbox_mm(self) -> np.ndarray:
        """``(6,)`` ``[xmin, ymin, zmin, xmax, ymax, zmax]`` of the trimmed face, mm."""
        from scanplan.geometry.sampling import face_bbox

        return np.asarray(face_bbox(self.surface, self.domain, self._bbox_tolerance), dtype=float)

    @cached_property
    def _bbox_tolerance(self) -> float:
        """1e-4 of the extent of the face's boundary (not of an oversized base surface's control net)."""
        from scanplan.geometry.nurbs import surface_points

        pts = np.vstack([surface_points(self.surface, lp[:, 0], lp[:, 1]) for lp in self.domain.loops])
        return 1e-4 * float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)) + 1e-9)

    def sample(self, n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """``n`` points uniform by area inside the trims: ``(uv (n, 2), xyz (n, 3) mm)``."""
        from scanplan.geometry.sampling import sample_face

        return sample_face(self.surface, self.domain, n, seed)


@dataclass(frozen=True, eq=False)
class Part:
    """A part read from a CAD file.

    Parameters
    ----------
    faces : tuple of Face
    path : str
        The file it was read from.
    system : str
        The exporting system, from the global or start section.
    unit_name : str
        The file's original unit.
    unit_factor_mm : float
        Factor applied to file coordinates to get millimetres (units and model scale).
    warnings : tuple of str
        What was left out or repaired while loading.
    sha256 : str
        Hash of the file's bytes.
    """

    faces: tuple[Face, ...]
    path: str = ""
    system: str = ""
    unit_name: str = "MM"
    unit_factor_mm: float = 1.0
    warnings: tuple[str, ...] = ()
    sha256: str = ""
    source_counts: dict = field(default_factory=dict)

    @cached_property
    def _by_id(self) -> dict[int, Face]:
        return {f.id: f for f in self.faces}

    def face(self, face_id: int) -> Face:
        """The face with this id."""
        try:
            return self._by_id[int(face_id)]
        except KeyError:
            raise GeometryError(
                f"{self.path or 'part'}: no face with id {face_id}; ids are {sorted(self._by_id)[:20]}"
            ) from None

    @property
    def face_ids(self) -> tuple[int, ...]:
        return tuple(f.id for f in self.faces)

    @cached_property
    def area_mm2(self) -> float:
        """Total area of the trimmed faces, mm^2."""
        return float(sum(f.area_mm2 for f in self.faces))

    @cached_property
    def bbox_mm(self) -> np.ndarray:
        """``(6,)`` bounding box of the trimmed faces, mm: the union of their ``bbox_mm``.

        A face's box exceeds the face by at most its box tolerance
        (:func:`scanplan.geometry.sampling.face_bbox`), and the face lies in its
        control hull's box (:func:`scanplan.geometry.sampling.face_hull_box`). So a
        face whose hull box, grown by that tolerance, lies inside the union of the
        boxes found so far cannot widen the union, and its own box is not
        computed: the faces are taken farthest-reaching hull first. The result is
        the union of all the faces' boxes, to the last bit.
        """
        from scanplan.geometry.sampling import face_hull_box

        if not self.faces:
            return np.full(6, np.nan)
        hulls = np.array([face_hull_box(f.surface, f.domain) for f in self.faces])
        centre = 0.5 * (hulls[:, :3].min(axis=0) + hulls[:, 3:].max(axis=0))
        reach = np.maximum(centre - hulls[:, :3], hulls[:, 3:] - centre)
        reach = (reach / np.maximum(reach.max(axis=0), 1e-300)).max(axis=1)
        lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
        for i in np.argsort(-reach, kind="stable"):
            face = self.faces[i]
            grow = 1.01 * face._bbox_tolerance
            if np.all(hulls[i, :3] - grow >= lo) and np.all(hulls[i, 3:] + grow <= hi):
                continue
            box = face.bbox_mm
            lo, hi = np.minimum(lo, box[:3]), np.maximum(hi, box[3:])
        return np.concatenate([lo, hi])

    @property
    def diagonal_mm(self) -> float:
        b = self.bbox_mm
        return float(np.linalg.norm(b[3:] - b[:3]))

    def transformed(self, matrix: np.ndarray) -> "Part":
        """The same part placed by a rigid 4x4 transform (e.g. part to machine frame)."""
        from scanplan.frames import rigid_motion

        m = rigid_motion(matrix, "part transform")
        faces = tuple(
            Face(f.id, f.surface.transformed(m), f.domain, f.entity_type, f.surface_type, f.entity, f.instance)
            for f in self.faces
        )
        return Part(faces, self.path, self.system, self.unit_name, self.unit_factor_mm, self.warnings, self.sha256, self.source_counts)

    def turned(self, face_ids) -> "Part":
        """The part with some faces turned round (u reversed, so S_u x S_v points the other way).

        Geometry, trims and ids are unchanged; use it where the file does not say
        which side of a face is outside (:func:`scanplan.visibility.orientation.orient_outward`).
        """
        turn = {int(i) for i in face_ids}
        for fid in turn:
            self.face(fid)  # raises with the list of ids
        faces = []
        for f in self.faces:
            if f.id in turn:
                surface, domain = _flip_u(f.surface, f.domain)
                f = Face(f.id, surface, domain, f.entity_type, f.surface_type, f.entity, f.instance)
            faces.append(f)
        return Part(tuple(faces), self.path, self.system, self.unit_name, self.unit_factor_mm, self.warnings, self.sha256, self.source_counts)

    def subset(self, face_ids) -> "Part":
        """The part restricted to some faces (ids checked)."""
        chosen = [self.face(i) for i in face_ids]
        return Part(tuple(chosen), self.path, self.system, self.unit_name, self.unit_factor_mm, self.warnings, self.sha256, self.source_counts)

    def face_types(self) -> dict[str, int]:
        """Count of faces by source entity, e.g. ``{"144/128": 40, "510/192": 2}``."""
        return dict(sorted(Counter(f"{f.entity_type}/{f.surface_type}" for f in self.faces).items()))

    def tessellate(self, tolerance_mm: float):
        """Triangle mesh of the trimmed faces with the face id of every triangle.

        Parameters
        ----------
        tolerance_mm : float
            Largest chordal deviation from the exact surfaces, mm.

        Returns
        -------
        scanplan.mesh.PartMesh
        """
        from scanplan.mesh import tessellate_faces

        return tessellate_faces([(f.id, f.surface, f.domain) for f in self.faces], tolerance_mm)


def _system_name(iges) -> str:
    g = iges.global_section
    for candidate in (g.native_system_id, g.sender_product_id, g.preprocessor_version):
        if candidate and candidate.strip():
            return candidate.strip()
    start = " ".join(iges.start.split())
    return start[:80] if start else "unknown"


def load_part(path: str | os.PathLike, *, tolerance_mm: float | None = None) -> Part:
    """Read an IGES file into a :class:`Part` of trimmed NURBS faces in millimetres.

    Parameters
    ----------
    path : str or path-like
    tolerance_mm : float, optional
        Chordal tolerance of the trimming polylines; default ``5e-5`` of the model's
        extent, at least 1e-4 mm.

    Returns
    -------
    Part

    Raises
    ------
    IgesError
        The file is malformed (names file, section, line and entity).

    Notes
    -----
    A face that cannot be built is left out with a warning naming its DE number and
    the reason; the warnings are kept in ``Part.warnings`` and also issued as
    :class:`LoadWarning`.
    """
    from scanplan.cad.faces import build_face, prepare_boundaries
    from scanplan.cad.sections import read_iges
    from scanplan.cad.topology import find_faces

    path = os.fspath(path)
    iges = read_iges(path)
    unit_name, factor = iges.units
    refs, warns = find_faces(iges)
    extent = _model_extent(iges)
    tol_file = (tolerance_mm / factor) if tolerance_mm else max(5e-5 * extent, 1e-4 / factor)
    scale = np.diag([factor, factor, factor, 1.0])
    faces: list[Face] = []
    max_de = max(iges.entries) if iges.entries else 1
    digits = 10 ** len(str(max_de))
    occurrences: Counter = Counter()
    with _warnings.catch_warnings():
        _warnings.simplefilter("ignore")
        prepare_boundaries(iges, refs, tol_file)
    for ref in refs:
        try:
            with _warnings.catch_warnings():
                _warnings.simplefilter("ignore")
                geom = build_face(iges, ref, tol_file)
            surface = geom.surface.transformed(scale) if factor != 1.0 else geom.surface
            if geom.sense < 0:
                surface, domain = _flip_u(surface, geom.domain)
            else:
                domain = geom.domain
            if factor != 1.0:
                domain = TrimmedDomain(domain.outer, domain.holes, tolerance_mm=domain.tolerance_mm * factor)
        except (IgesError, GeometryError) as exc:
            warns.append(f"face DE {ref.entity} (type {ref.entity_type}) left out: {_reason(exc)}")
            continue
        k = occurrences[ref.entity]
        occurrences[ref.entity] += 1
        faces.append(
            Face(
                id=ref.entity + k * digits,
                surface=surface,
                domain=domain,
                entity_type=ref.entity_type,
                surface_type=geom.surface_type,
                entity=ref.entity,
                instance=ref.instance,
            )
        )
    for w in warns:
        _warnings.warn(f"{path}: {w}", LoadWarning, stacklevel=2)
    return Part(
        faces=tuple(faces),
        path=path,
        system=_system_name(iges),
        unit_name=unit_name,
        unit_factor_mm=float(factor),
        warnings=tuple(warns),
        sha256=iges.sha256,
        source_counts=dict(Counter(e.entity_type for e in iges.entries.values())),
    )


def _reason(exc: ScanplanError) -> str:
    if isinstance(exc, IgesError):
        return exc.message + (f" (entity DE {exc.entity})" if exc.entity is not None else "")
    return str(exc)


def _model_extent(iges) -> float:
    """Extent of the model from its curves' control points (file units).

    The diagonal of the box around the control points of every model-space line,
    arc and B-spline curve (110, 100, 126 not marked 2D parametric) that decodes;
    1.0 when there is none.  The curves are decoded through the file's memo, so the
    faces that use them later find them decoded (most do, the lines and arcs through
    the composite curves of the faces' model-space boundaries: reading those from
    their parameters alone would decode them twice).
    """
    from scanplan.cad.curves import decode_curve

    points = []
    for de, entry in iges.entries.items():
        if entry.entity_type in (126, 110, 100) and entry.entity_use != 5:
            try:
                points.extend(c.control_points for c in decode_curve(iges, de))
            except ScanplanError:
                continue
    if not points:
        return 1.0
    points = np.concatenate(points)
    return float(np.linalg.norm(points.max(axis=0) - points.min(axis=0))) or 1.0


def _flip_u(surface: NurbsSurface, domain: TrimmedDomain) -> tuple[NurbsSurface, TrimmedDomain]:
    """The same face with its u direction reversed, so that S_u x S_v flips side.

    The knot vector ``U`` becomes ``u0 + u1 - reversed(U)`` and trim loops map by
    ``u -> u0 + u1 - u`` (which also reverses their orientation; TrimmedDomain
    re-orients them).
    """
    u0, u1 = surface.knots_u[0], surface.knots_u[-1]
    flipped = NurbsSurface(
        surface.degree_u,
        surface.degree_v,
        (u0 + u1) - surface.knots_u[::-1],
        surface.knots_v,
        surface.control_points[::-1],
        surface.weights[::-1],
    )

    def mirror(loop: np.ndarray) -> np.ndarray:
        out = loop.copy()
        out[:, 0] = u0 + u1 - out[:, 0]
        return out

    return flipped, TrimmedDomain(mirror(domain.outer), tuple(mirror(h) for h in domain.holes), domain.tolerance_mm)
