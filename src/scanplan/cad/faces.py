"""Build a face: its surface as an exact NURBS and its trimmed parameter domain.

The boundary of a face comes as IGES curves: parameter-space curves (142 BPTR,
141 and 508 parameter curves) or model-space curves (142 CPTR, 141 and 504 edges).
Each boundary curve is discretized within the chordal tolerance and mapped to the
surface's analytic parameters: parameter-space curves through the entity's own
parametrization, model-space curves through the surface's exact inverse (Newton
projection for freeform surfaces); a 142's parameter-space curve is taken only
where it follows its model-space curve (:mod:`scanplan.cad.curve_agreement`). The
pieces of a loop are chained end to end in model space (:mod:`scanplan.cad.pieces`),
unwrapped across periodic seams, pole points are spread along the pole line, and
loops that wind once around a periodic direction are closed along the seam
(:mod:`scanplan.cad.trim_domains`). The analytic surface is then converted to a
NURBS over the parameter range the loops cover, and the loops are mapped to the
NURBS parameters.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanplan.cad.curve_agreement import _agreements
from scanplan.cad.curves import decode_curve
from scanplan.cad.sections import IgesFile
from scanplan.cad.surfaces import decode_surface
from scanplan.cad.topology import FaceRef, _int
from scanplan.cad.transforms import entity_transform
from scanplan.cad.pieces import _chain, _chained, _Piece
from scanplan.cad.trim_domains import (
    _assemble_domain,
    _closed_periods,
    _closed_periods_many,
    _fix_singular,
    _moved_seam,
    _scale,
    _singular_probes,
    _unwrap,
)
from scanplan.errors import GeometryError, IgesError, ScanplanError
from scanplan.geometry.curve_sets import CurveSet, curve_breaks
from scanplan.geometry.discretize import adaptive_samples_many
from scanplan.geometry.nurbs import NurbsCurve, NurbsSurface
from scanplan.geometry.trim import TrimmedDomain

__all__ = ["FaceGeometry", "build_face", "prepare_boundaries"]


@dataclass(frozen=True, eq=False)
class FaceGeometry:
    """A face in model space (file units), before units are applied.

    Parameters
    ----------
    surface : NurbsSurface
    domain : TrimmedDomain
        In the NURBS surface's own parameters.
    surface_type : int
        IGES type of the underlying surface entity.
    surface_entity : int
        DE number of the underlying surface entity.
    sense : int
        +1 when the outward side is the side of S_u x S_v.
    """

    surface: NurbsSurface
    domain: TrimmedDomain
    surface_type: int
    surface_entity: int
    sense: int


def _by_curve(curves: CurveSet, t: np.ndarray, owner: np.ndarray, dim: int) -> np.ndarray:
    """Points ``curves[owner[i]](t[i])`` (first ``dim`` coordinates), one evaluation per degree."""
    return curves.points(owner, t)[:, :dim]


def _discretize_model_curve(curves: list[NurbsCurve], tolerance: float) -> list[np.ndarray]:
    """Polylines within the tolerance, one per curve (all curves refined together)."""
    dims = {c.dim for c in curves}
    if len(dims) > 1:  # tolerances are measured in each curve's own space
        return [p for c in curves for p in _discretize_model_curve([c], tolerance)]
    if not curves:
        return []
    dim = dims.pop()
    batch = CurveSet(tuple(curves))
    return adaptive_samples_many(
        lambda s, owner: _by_curve(batch, s, owner, dim), curve_breaks(curves), tolerance
    )[1]


def _cached_polylines(iges: IgesFile, curves: list[NurbsCurve], tolerance: float) -> list[np.ndarray]:
    """Model-space polylines of decoded curves within the tolerance, each discretized once per file.

    A polyline depends only on its curve and the tolerance, so a curve shared by
    several faces (a B-rep edge, a face placed twice) or discretized ahead by
    :func:`prepare_boundaries` is looked up in :attr:`IgesFile.decoded`
    (keyed by the curve object, which that memo keeps alive); the others are
    discretized together (:func:`_discretize_model_curve`).
    """
    memo = iges.decoded
    out: list[np.ndarray | None] = []
    missing = []
    for i, c in enumerate(curves):
        hit = memo.get(("polyline", id(c), tolerance))
        out.append(hit[1] if hit is not None and hit[0] is c else None)
        if out[-1] is None:
            missing.append(i)
    if missing:
        for i, xyz in zip(missing, _discretize_model_curve([curves[i] for i in missing], tolerance)):
            xyz.setflags(write=False)
            memo[("polyline", id(curves[i]), tolerance)] = (curves[i], xyz)
            out[i] = xyz
    return out


def _model_boundary_calls(
    iges: IgesFile, ref: FaceRef
) -> tuple[int, list[list[tuple[int, bool]]], list[tuple[int, int]], list[int]]:
    """The surface DE of a face, the model-space boundary curves :func:`build_face` projects,
    the 142 curves whose model-space curve it projects only if the parameter-space one
    disagrees, and the parameter-space curves it discretizes.

    One list of ``(curve DE, reversed)`` per projection call, in the order the call
    stacks their polylines: a 510 loop's edges; a 142 curve on a surface whose
    model-space curve is taken first (the choice of :func:`_curve_on_surface_pieces`);
    each edge of a 141 boundary whose parameter-space curves are not tried first.
    The checks are ``(BPTR, CPTR)`` pairs, the parameter-space curves DE numbers
    (142 BPTRs, 141 parameter curves); 141 parameter curves that fail and fall back
    to the model-space ones are left to the face.
    """
    p = iges.parameters.get(ref.entity, ())
    calls: list[list[tuple[int, bool]]] = []
    checks: list[tuple[int, int]] = []
    params: list[int] = []
    surf_de = 0
    if ref.entity_type == 510:
        surf_de = _int(p[0])
        for q in p[3 : 3 + _int(p[1])]:
            calls.append(list(_loop_508_edges(iges, _int(q))))
    elif ref.entity_type == 144:
        surf_de = _int(p[0])
        entry = iges.entries.get(surf_de)
        prefer = entry is not None and entry.entity_type == 128
        n1, n2, pto = _int(p[1]), _int(p[2]), _int(p[3])
        for q in ([pto] if n1 and pto else []) + [_int(x) for x in p[4 : 4 + n2]]:
            c = iges.parameters.get(q, ())
            if iges.entries.get(q) is None or iges.entries[q].entity_type != 142 or len(c) < 4:
                continue
            bptr, cptr, pref = _int(c[2]), _int(c[3]), _int(c[4], 0) if len(c) > 4 else 0
            use_param = bptr > 0 and (prefer or cptr <= 0) and pref != 2 or (cptr <= 0 and bptr > 0)
            if not use_param and cptr > 0:
                calls.append([(cptr, False)])
            elif use_param:
                params.append(bptr)
                if cptr > 0 and pref != 1:
                    checks.append((bptr, cptr))
    elif ref.entity_type == 143:
        surf_de = _int(p[1])
        entry = iges.entries.get(surf_de)
        prefer = entry is not None and entry.entity_type == 128
        for q in p[3 : 3 + _int(p[2])]:
            b = iges.parameters[_int(q)]
            btype, k = _int(b[0]), 4
            for _ in range(_int(b[3])):
                crv, sense, m = _int(b[k]), _int(b[k + 1], 1), _int(b[k + 2])
                if not (btype == 1 and prefer and m > 0):
                    calls.append([(crv, sense == 2)])
                else:
                    params.extend(_int(x) for x in b[k + 3 : k + 3 + m])
                k += 3 + m
    return surf_de, calls, checks, params


def _boundary_calls(iges: IgesFile, refs: list[FaceRef], tolerance: float) -> list[tuple[int, list[list[tuple[int, bool]]]]]:
    """Per face whose entities can be read: its surface DE and the model-space boundary calls
    :func:`build_face` makes (:func:`_model_boundary_calls`).

    A 142 curve whose parameter-space curve is checked against the model-space one
    gets that check here (:func:`_disagrees`, its parameter-space pieces and verdict
    kept in the file's memo for the face), and its model-space call where they
    disagree or the parameter-space curve gives no piece.
    """
    from scanplan.cad.surfaces import decode_surface as _decode_surface

    faces = []
    for ref in refs:
        try:
            faces.append(_model_boundary_calls(iges, ref))
        except (IndexError, KeyError, TypeError, ScanplanError):
            continue
    surfaces = {}
    for surf_de, _, _, params in faces:
        if params and surf_de not in surfaces:
            try:
                surfaces[surf_de] = _decode_surface(iges, surf_de)
            except ScanplanError:
                continue
    _param_pieces_ahead(iges, [(q, surfaces[de]) for de, _, _, params in faces if de in surfaces for q in params], tolerance)
    checked = [(bptr, cptr, surfaces[de]) for de, _, checks, _ in faces if de in surfaces for bptr, cptr in checks]
    _disagreements_ahead(iges, checked, tolerance)
    out = []
    for surf_de, calls, checks, _ in faces:
        if checks and surf_de in surfaces:
            try:
                sdef = surfaces[surf_de]
                for bptr, cptr in checks:
                    pieces = _param_pieces_kept(iges, bptr, sdef, tolerance)
                    if not pieces or _disagrees(iges, pieces, bptr, cptr, sdef, tolerance):
                        calls.append([(cptr, False)])
            except (IndexError, KeyError, TypeError, ScanplanError):
                pass  # the face meets the failure itself
        out.append((surf_de, calls))
    return out


def prepare_boundaries(iges: IgesFile, refs: list[FaceRef], tolerance: float) -> None:
    """Discretize and project ahead, in one batch each, the model-space boundaries of all faces.

    What :func:`build_face` then finds in the file's memo: the polylines
    (:func:`_discretize_ahead`), their analytic surface parameters
    (:func:`_project_ahead`), the checks of parameter-space curves against
    model-space ones (:func:`_boundary_calls`), the surfaces' closed directions
    (:func:`_closed_ahead`) and the chained loops (:func:`_loops_ahead`); every
    result is the one the face gets alone, the parameters up to the
    continuation's accepted distance.
    """
    plans = _boundary_calls(iges, refs, tolerance)
    _discretize_ahead(iges, plans, tolerance)
    _project_ahead(iges, plans, tolerance)
    _closed_ahead(iges, [surf_de for surf_de, _ in plans])
    _loops_ahead(iges, refs, tolerance)


def _closed_surface(iges: IgesFile, surf_de: int):
    """A face's surface definition as its trim loops see it (:func:`_closed_periods`), once per file."""
    sdef = decode_surface(iges, surf_de)
    kept = iges.decoded.get(("closed periods", surf_de))
    if kept is None or kept[0] is not sdef:
        kept = iges.decoded[("closed periods", surf_de)] = (sdef, _closed_periods(sdef))
    return kept[1]


def _closed_ahead(iges: IgesFile, surfaces: list[int]) -> None:
    """:func:`_closed_surface` of several surface entities, their B-spline edges compared in one
    evaluation (:func:`_closed_periods_many`); surfaces that cannot be decoded are left to their faces."""
    sdefs = {}
    for de in dict.fromkeys(surfaces):
        try:
            sdef = decode_surface(iges, de)
        except (IndexError, KeyError, TypeError, ScanplanError):
            continue
        kept = iges.decoded.get(("closed periods", de))
        if kept is None or kept[0] is not sdef:
            sdefs[de] = sdef
    for (de, sdef), closed in zip(sdefs.items(), _closed_periods_many(list(sdefs.values()))):
        iges.decoded[("closed periods", de)] = (sdef, closed)


def _discretize_ahead(iges: IgesFile, plans: list, tolerance: float) -> None:
    """Discretize ahead, all in one batch, the model-space boundary curves of all faces.

    The adaptive refinement (:func:`scanplan.geometry.discretize.adaptive_samples_many`)
    then runs its rounds once for the whole file instead of once per face; every
    polyline is the one its curve gets alone, and :func:`build_face` finds them in
    the file's memo (:func:`_cached_polylines`).  Entities that cannot be read or
    curves that cannot be discretized are skipped here: the face that needs them
    meets the failure itself and reports it as before.
    """
    curves: list[NurbsCurve] = []
    seen: set[int] = set()
    for _, calls in plans:
        for de in (de for call in calls for de, _ in call):
            if de in seen:
                continue
            seen.add(de)
            try:
                curves.extend(c for c in decode_curve(iges, de) if c.dim == 3)
            except ScanplanError:
                continue
    try:
        _cached_polylines(iges, curves, tolerance)
    except GeometryError:
        pass  # one curve beyond the point limit: each face discretizes its own curves and reports it


#: continuation results kept within this fraction of the chordal tolerance of the surface
#: (:func:`scanplan.geometry.chain_projection.closest_points_along_chains`); farther points,
#: off the surface or astray, take the multi-start search
_ACCEPT = 1e-1


def _projection_key(sdef, points: np.ndarray) -> tuple:
    """Memo key of the analytic parameters of stacked boundary points on a surface definition."""
    return ("analytic parameters", sdef.de, points.tobytes())


def _project_ahead(iges: IgesFile, plans: list, tolerance: float) -> None:
    """Map ahead the model-space boundary polylines of all faces to their surfaces' parameters.

    Where a surface's inverse is a Newton projection (B-splines, surfaces built from
    curves: :meth:`SurfaceDef.projection_target`), the polylines of all faces are
    projected in one batch, each polyline seeded along itself
    (:func:`scanplan.geometry.chain_projection.closest_points_along_chains`: every
    point within ``_ACCEPT`` times the tolerance of its surface point, or given the
    multi-start search), and kept in the file's memo, where
    :func:`_project_polylines` finds them.  Faces whose entities cannot be read
    are skipped, and a batch that fails leaves every face to its own projections.
    """
    from scanplan.cad.surfaces import decode_surface as _decode_surface
    from scanplan.geometry.chain_projection import closest_points_along_chains

    memo = iges.decoded
    requests: dict[tuple, tuple[np.ndarray, tuple]] = {}
    for surf_de, calls in plans:
        if not calls:
            continue
        try:
            sdef = _decode_surface(iges, surf_de)
            target = sdef.projection_target()
            if target is None:
                continue
            for call in calls:
                parts = _polylines_of(iges, [(decode_curve(iges, de), rev) for de, rev in call], tolerance)
                if not parts:
                    continue
                pts = np.vstack(parts)
                key = _projection_key(sdef, pts)
                if key not in memo:
                    requests[key] = (pts, target)
        except ScanplanError:
            continue
    if not requests:
        return
    items = list(requests.items())
    try:
        results = closest_points_along_chains(
            [target[0] for _, (_, target) in items],
            [pts for _, (pts, _) in items],
            [target[1] for _, (_, target) in items],
            accept_distance=_ACCEPT * tolerance,
        )
    except GeometryError:
        return
    for (key, (_, target)), (uv, _, _) in zip(items, results):
        memo[key] = uv if target[2] is None else target[2](uv)


def _discretize_parameter_curve(curves: list[NurbsCurve], sdef, tolerance: float) -> list[tuple[np.ndarray, np.ndarray]]:
    """Model-space and analytic-parameter polylines within the tolerance, one per curve.

    The curves are refined together: each round maps all their new parameters to
    the surface in one call.
    """
    if not curves:
        return []
    if len({c.dim for c in curves}) > 1:
        return [pair for c in curves for pair in _discretize_parameter_curve([c], sdef, tolerance)]
    batch = CurveSet(tuple(curves))

    def to_model(s, owner):
        return sdef.points(sdef.from_iges_parameters(_by_curve(batch, s, owner, 2)))

    ts, xyz = adaptive_samples_many(to_model, curve_breaks(curves), tolerance)
    # the final parameters of all curves in one evaluation (each is mapped on its own)
    owner = np.repeat(np.arange(len(curves)), [t.size for t in ts])
    uv = sdef.from_iges_parameters(_by_curve(batch, np.concatenate(ts), owner, 2))
    return list(zip(xyz, np.split(uv, np.cumsum([t.size for t in ts])[:-1])))


def _model_polylines(iges: IgesFile, de: int, tolerance: float, reverse: bool = False) -> list[np.ndarray]:
    """One model-space polyline per curve of an entity (composites give several), in loop order."""
    return _polylines_of(iges, [(decode_curve(iges, de), reverse)], tolerance)


def _polylines_of(
    iges: IgesFile, entities: list[tuple[list[NurbsCurve], bool]], tolerance: float
) -> list[np.ndarray]:
    """Model-space polylines of several entities' curves (each list reversed where asked), in order.

    All the curves not yet discretized are discretized together
    (:func:`_cached_polylines`); each polyline is the one its curve gets alone.
    """
    flat = [c for curves, _ in entities for c in curves]
    lines = iter(_cached_polylines(iges, flat, tolerance))
    parts = []
    for curves, reverse in entities:
        own = [xyz for xyz in (next(lines) for _ in curves) if xyz.shape[0] >= 2]
        parts.extend([xyz[::-1] for xyz in own[::-1]] if reverse else own)
    return parts


def _project_polylines(iges: IgesFile, parts: list[np.ndarray], sdef) -> list[_Piece]:
    """Pieces of model-space polylines, with one projection call for all their points.

    The parameters come from the file's memo where :func:`prepare_boundaries`
    found them ahead.
    """
    if not parts:
        return []
    pts = np.vstack(parts)
    uv = iges.decoded.get(_projection_key(sdef, pts))
    if uv is None:
        uv = sdef.analytic_parameters(pts)
    else:
        uv = uv.copy()
    bounds = np.cumsum([0] + [xyz.shape[0] for xyz in parts])
    return [_Piece(xyz, uv[a:b]) for xyz, a, b in zip(parts, bounds[:-1], bounds[1:])]


def _model_pieces(iges: IgesFile, de: int, sdef, tolerance: float, reverse: bool = False) -> list[_Piece]:
    """One piece per model-space curve of an entity (composites give several)."""
    return _project_polylines(iges, _model_polylines(iges, de, tolerance, reverse), sdef)


def _param_pieces(iges: IgesFile, de: int, sdef, tolerance: float, reverse: bool = False) -> list[_Piece]:
    """One piece per parameter-space curve of an entity."""
    curves = decode_curve(iges, de, parametric=True)
    parts = [(xyz, uv) for xyz, uv in _discretize_parameter_curve(curves, sdef, tolerance) if xyz.shape[0] >= 2]
    if reverse:
        parts = [(xyz[::-1], uv[::-1]) for xyz, uv in parts[::-1]]
    return [_Piece(xyz, uv) for xyz, uv in parts]


def _param_pieces_kept(iges: IgesFile, de: int, sdef, tolerance: float) -> list[_Piece]:
    """:func:`_param_pieces` of a parameter-space curve on a surface, computed once per file."""
    key = ("parameter pieces", de, sdef.de, tolerance)
    pieces = iges.decoded.get(key)
    if pieces is None:
        pieces = iges.decoded[key] = tuple(_param_pieces(iges, de, sdef, tolerance))
    return list(pieces)


def _param_pieces_ahead(iges: IgesFile, requests: list[tuple[int, object]], tolerance: float) -> None:
    """:func:`_param_pieces` of parameter-space curves on B-spline surfaces of many faces, in one batch.

    ``requests`` are ``(curve DE, surface definition)`` pairs; those on a
    :class:`~scanplan.cad.surface_defs.BSplineSurfaceDef` (whose points are its
    B-spline's, its IGES parameters its own) are refined together, every round
    one evaluation of all their curves (:class:`CurveSet`) and surfaces
    (:class:`~scanplan.geometry.surface_sets.SurfaceSet`), and kept in the file's
    memo for :func:`_param_pieces_kept`: each polyline is the one its curve gets
    alone on its face.  Curves that cannot be read are left to their faces, and a
    batch that fails leaves them all to their faces.
    """
    from scanplan.cad.surface_defs import BSplineSurfaceDef
    from scanplan.geometry.surface_sets import SurfaceSet

    memo = iges.decoded
    todo, seen = [], set()
    for de, sdef in requests:
        key = ("parameter pieces", de, sdef.de, tolerance)
        if type(sdef) is not BSplineSurfaceDef or key in memo or key in seen:
            continue
        try:
            curves = decode_curve(iges, de, parametric=True)
        except ScanplanError:
            continue
        seen.add(key)
        todo.append((key, curves, sdef))
    flat = [c for _, curves, _ in todo for c in curves]
    if not flat or len({c.dim for c in flat}) > 1:
        return
    batch = CurveSet(tuple(flat))
    members = {id(sdef.surface): sdef.surface for _, _, sdef in todo}  # each surface once
    place = {key: i for i, key in enumerate(members)}
    surfaces = SurfaceSet(tuple(members.values()))
    face_of = np.repeat([place[id(sdef.surface)] for _, _, sdef in todo], [len(curves) for _, curves, _ in todo])

    def to_model(t, owner):
        uv = _by_curve(batch, t, owner, 2)
        return surfaces.derivatives(face_of[owner], uv[:, 0], uv[:, 1], 0)[:, 0, 0]

    try:
        ts, xyz = adaptive_samples_many(to_model, curve_breaks(flat), tolerance)
    except GeometryError:
        return
    owner = np.repeat(np.arange(len(flat)), [t.size for t in ts])
    uv = _by_curve(batch, np.concatenate(ts), owner, 2)
    pairs = iter(zip(xyz, np.split(uv, np.cumsum([t.size for t in ts])[:-1])))
    for key, curves, _ in todo:
        own = [next(pairs) for _ in curves]
        memo[key] = tuple(_Piece(p, q) for p, q in own if p.shape[0] >= 2)


def _check_of(
    iges: IgesFile, pieces: list[_Piece], cptr: int, tolerance: float
) -> tuple[list[NurbsCurve], np.ndarray, float]:
    """What :func:`_disagrees` compares: the model-space curves, the parameter-space pieces
    joined into one polyline, and the distance allowed between them."""
    joined = _chain(list(pieces), 10 * tolerance) if len(pieces) > 1 else pieces[0]
    return decode_curve(iges, cptr), joined.xyz, max(50 * tolerance, 1e-6 * _scale(joined.xyz))


def _disagrees(iges: IgesFile, pieces: list[_Piece], bptr: int, cptr: int, sdef, tolerance: float) -> bool:
    """Whether a 142's parameter-space pieces stray from its model-space curve
    (:func:`scanplan.cad.curve_agreement._agrees`), once per file."""
    key = ("disagrees", bptr, cptr, sdef.de, tolerance)
    verdict = iges.decoded.get(key)
    if verdict is None:
        model, polyline, tol = _check_of(iges, pieces, cptr, tolerance)
        verdict = iges.decoded[key] = bool(model) and not _agreements([polyline], [model], [tol])[0]
    return verdict


def _disagreements_ahead(iges: IgesFile, checks: list[tuple[int, int, object]], tolerance: float) -> None:
    """:func:`_disagrees` of several ``(BPTR, CPTR, surface definition)`` checks, all compared in
    one batch (:func:`scanplan.cad.curve_agreement._agreements`) and kept in the file's memo;
    checks whose entities cannot be read are left to their faces."""
    memo = iges.decoded
    todo = {}
    for bptr, cptr, sdef in checks:
        key = ("disagrees", bptr, cptr, sdef.de, tolerance)
        if key in memo or key in todo:
            continue
        try:
            pieces = _param_pieces_kept(iges, bptr, sdef, tolerance)
            if pieces:
                todo[key] = _check_of(iges, pieces, cptr, tolerance)
        except (IndexError, KeyError, TypeError, ScanplanError):
            continue
    compared = [(key, check) for key, check in todo.items() if check[0]]
    for key, (model, _, _) in todo.items():
        if not model:
            memo[key] = False  # no model-space curve to stray from
    if compared:
        polylines = [polyline for _, (_, polyline, _) in compared]
        agrees = _agreements(polylines, [model for _, (model, _, _) in compared], [tol for _, (_, _, tol) in compared])
        for (key, _), agreed in zip(compared, agrees):
            memo[key] = not agreed


def _curve_on_surface_pieces(iges: IgesFile, de: int, sdef, tolerance: float, prefer_parametric: bool) -> list[_Piece]:
    """Pieces of a 142 curve on a surface (IGES 5.3, 4.32)."""
    entry = iges.entries.get(de)
    if entry is None or entry.entity_type != 142:
        raise iges.error(f"expected a 142 curve on a surface, found {None if entry is None else entry.entity_type}", entity=de)
    p = iges.parameters[de]
    bptr, cptr, pref = _int(p[2]), _int(p[3]), _int(p[4], 0) if len(p) > 4 else 0
    use_param = bptr > 0 and (prefer_parametric or cptr <= 0) and pref != 2 or (cptr <= 0 and bptr > 0)
    pieces: list[_Piece] = []
    if use_param:
        pieces = _param_pieces_kept(iges, bptr, sdef, tolerance)
        # unless the file prefers it, check the parameter-space curve against the model-space one
        if cptr > 0 and pieces and pref != 1 and _disagrees(iges, pieces, bptr, cptr, sdef, tolerance):
            pieces = []
    if not pieces:
        if cptr <= 0:
            raise iges.error("curve on surface without a usable model-space or parameter-space curve", entity=de)
        pieces = _model_pieces(iges, cptr, sdef, tolerance)
    return pieces


def _boundary_141(iges: IgesFile, de: int, sdef, tolerance: float, prefer_parametric: bool) -> list[_Piece]:
    """Pieces of a 141 boundary entity (IGES 5.3, 4.30).

    Where the parameter-space curves are taken, those of all edges are discretized
    together (each polyline is the one its curve gets alone); when one of them
    cannot be read the edges are taken one by one, each falling back to its
    model-space curve.
    """
    p = iges.parameters[de]
    btype = _int(p[0])
    n = _int(p[3])
    edges = []
    k = 4
    for _ in range(n):
        crv, sense, m = _int(p[k]), _int(p[k + 1], 1), _int(p[k + 2])
        edges.append((crv, sense, [_int(x) for x in p[k + 3 : k + 3 + m]]))
        k += 3 + m
    together = None
    if btype == 1 and prefer_parametric and any(params for _, _, params in edges):
        try:
            together = iter(_param_pieces_many(iges, [q for _, _, params in edges for q in params], sdef, tolerance))
        except IgesError:
            together = None
    pieces = []
    for crv, sense, params in edges:
        sub: list[_Piece] = []
        if btype == 1 and prefer_parametric and params:
            if together is not None:
                for _ in params:
                    sub.extend(next(together))
            else:
                try:
                    for q in params:
                        sub.extend(_param_pieces(iges, q, sdef, tolerance))
                except IgesError:
                    sub = []
        if not sub:
            sub = _model_pieces(iges, crv, sdef, tolerance, reverse=(sense == 2))
        pieces.extend(sub)
    return pieces


def _param_pieces_many(iges: IgesFile, des: list[int], sdef, tolerance: float) -> list[list[_Piece]]:
    """:func:`_param_pieces` of several parameter-space curve entities, all discretized together
    (those not found in the file's memo, :func:`_param_pieces_kept`)."""
    memo = iges.decoded
    kept = [memo.get(("parameter pieces", q, sdef.de, tolerance)) for q in des]
    per_entity = [decode_curve(iges, q, parametric=True) if k is None else [] for q, k in zip(des, kept)]
    pairs = iter(_discretize_parameter_curve([c for curves in per_entity for c in curves], sdef, tolerance))
    out = []
    for curves, k in zip(per_entity, kept):
        if k is not None:
            out.append(list(k))
            continue
        own = [next(pairs) for _ in curves]
        out.append([_Piece(xyz, uv) for xyz, uv in own if xyz.shape[0] >= 2])
    return out


def _loop_508_edges(iges: IgesFile, de: int):
    """``(curve DE, reversed)`` of the edges of a 508 loop, in loop order (IGES 5.3, 4.148).

    A generator: a malformed edge raises when it is reached.
    """
    p = iges.parameters[de]
    n = _int(p[0])
    k = 1
    for _ in range(n):
        etype, edge_list, index, orient, m = (_int(p[k + j]) for j in range(5))
        k += 5 + 2 * m
        if etype == 1:
            continue  # a vertex loop entry
        entry = iges.entries.get(edge_list)
        if entry is None or entry.entity_type != 504:
            raise iges.error(f"loop edge points to DE {edge_list}, not a 504 edge list", entity=de)
        q = iges.parameters[edge_list]
        if not 1 <= index <= _int(q[0]):
            raise iges.error(f"edge index {index} outside the edge list DE {edge_list}", entity=de)
        yield _int(q[1 + 5 * (index - 1)]), orient == 0


def _loop_508(iges: IgesFile, de: int, sdef, tolerance: float) -> list[_Piece]:
    """Pieces of a 508 loop (IGES 5.3, 4.148); edges from 504 edge lists."""
    edges = [(decode_curve(iges, curve_de), rev) for curve_de, rev in _loop_508_edges(iges, de)]
    # all edges discretized together and projected in one call (both map every point on its own)
    return _project_polylines(iges, _polylines_of(iges, edges, tolerance), sdef)


def build_face(iges: IgesFile, ref: FaceRef, tolerance: float) -> FaceGeometry:
    """The exact geometry of one face occurrence, in model space (file units).

    Parameter lists that are too short, pointers to entries that do not exist and
    values of the wrong kind (from a malformed file) raise :class:`IgesError`
    naming the face's entity; see :func:`_build_face` for the construction.
    """
    try:
        return _build_face(iges, ref, tolerance)
    except (IndexError, KeyError, TypeError) as exc:
        kind = {IndexError: "a parameter list is too short", KeyError: f"a pointer to a missing entry ({exc})",
                TypeError: "a parameter of the wrong kind"}[type(exc)]
        raise iges.error(f"cannot build the face: {kind}", entity=ref.entity) from None


def _face_pieces(iges: IgesFile, ref: FaceRef, tolerance: float) -> tuple:
    """What a face is built from: its surface definition and DE, the pieces of each
    boundary loop in file order, the outer loop's index (None: the largest), whether
    the surface's natural bounds are the outer loop, and the face entity's placement."""
    de = ref.entity
    t = ref.entity_type
    p = iges.parameters.get(de, ())
    loops_pieces: list[list[_Piece]] = []
    outer_index: int | None = None
    natural_outer = False
    if t == 144:
        surf_de, n1, n2, pto = _int(p[0]), _int(p[1]), _int(p[2]), _int(p[3])
        inner = [_int(x) for x in p[4 : 4 + n2]]
        sdef = _closed_surface(iges, surf_de)
        prefer = sdef.entity_type == 128
        if n1 == 0 or pto == 0:
            natural_outer = True
        else:
            loops_pieces.append(_curve_on_surface_pieces(iges, pto, sdef, tolerance, prefer))
            outer_index = 0
        for q in inner:
            loops_pieces.append(_curve_on_surface_pieces(iges, q, sdef, tolerance, prefer))
        placement = entity_transform(iges, de)
    elif t == 143:
        surf_de, n = _int(p[1]), _int(p[2])
        sdef = _closed_surface(iges, surf_de)
        prefer = sdef.entity_type == 128
        for q in p[3 : 3 + n]:
            loops_pieces.append(_boundary_141(iges, _int(q), sdef, tolerance, prefer))
        placement = entity_transform(iges, de)
    elif t == 510:
        surf_de, n, of = _int(p[0]), _int(p[1]), _int(p[2])
        sdef = _closed_surface(iges, surf_de)
        for q in p[3 : 3 + n]:
            loops_pieces.append(_loop_508(iges, _int(q), sdef, tolerance))
        outer_index = 0 if of == 1 else None
        placement = entity_transform(iges, de)
    else:
        surf_de = de
        sdef = decode_surface(iges, de)
        natural_outer = True
        placement = np.eye(4)
        if t == 108 and hasattr(sdef, "boundary") and sdef.boundary:
            natural_outer = False
            loops_pieces.append(_model_pieces(iges, sdef.boundary, sdef, tolerance))
    return sdef, surf_de, loops_pieces, outer_index, natural_outer, placement


#: loops with up to this many probe points (:func:`_singular_probes`) are evaluated together;
#: a surface set costs more per point than one surface, so longer loops are evaluated alone
_PROBES_TOGETHER = 256


def _loops_ahead(iges: IgesFile, refs: list[FaceRef], tolerance: float) -> None:
    """Chain ahead the loops of all faces and look for poles on short B-spline ones in one evaluation.

    Per face entity, its :func:`_face_pieces` and per loop the chained parameters,
    the scale so far and the points of :func:`~scanplan.cad.trim_domains._singular_probes`
    (evaluated together for the loops on
    :class:`~scanplan.cad.surface_defs.BSplineSurfaceDef` surfaces with at most
    :data:`_PROBES_TOGETHER` of them, :class:`~scanplan.geometry.surface_sets.SurfaceSet`;
    None for the others) go into the file's memo for :func:`_build_face`. Faces
    that fail are left to fail on their own.
    """
    from scanplan.cad.surface_defs import BSplineSurfaceDef
    from scanplan.geometry.surface_sets import SurfaceSet

    faces, probes = {}, []  # probes: (face entity, loop, B-spline surface, probe parameters)
    for ref in refs:
        if ref.entity in faces or ("face loops", ref.entity, tolerance) in iges.decoded:
            continue
        try:
            face = _face_pieces(iges, ref, tolerance)
            loops, scale = [], 1.0
            for pieces in face[2]:
                chained, scale = _chained(pieces, tolerance, scale)
                if chained is not None:
                    loops.append([chained.uv, scale, None])
        except (IndexError, KeyError, TypeError, ScanplanError):
            continue
        faces[ref.entity] = (face, loops)
        sdef = face[0]
        if type(getattr(sdef, "_sdef", sdef)) is BSplineSurfaceDef:
            for k, (uv, _, _) in enumerate(loops):
                at = _singular_probes(sdef, uv)
                # non-finite ones fail in the face's own evaluation, larger ones cost less there
                if at.shape[0] <= _PROBES_TOGETHER and np.all(np.isfinite(at)):
                    probes.append((ref.entity, k, sdef.surface, at))
    if probes:
        members = {id(surface): surface for _, _, surface, _ in probes}  # each surface once
        place = {key: i for i, key in enumerate(members)}
        uv = np.vstack([at for _, _, _, at in probes])
        which = np.repeat([place[id(surface)] for _, _, surface, _ in probes], [at.shape[0] for _, _, _, at in probes])
        points = SurfaceSet(tuple(members.values())).derivatives(which, uv[:, 0], uv[:, 1], 0)[:, 0, 0]
        for (entity, k, _, _), pts in zip(probes, np.split(points, np.cumsum([at.shape[0] for *_, at in probes])[:-1])):
            faces[entity][1][k][2] = pts
    for entity, kept in faces.items():
        iges.decoded[("face loops", entity, tolerance)] = kept


def _build_face(iges: IgesFile, ref: FaceRef, tolerance: float) -> FaceGeometry:
    """The exact geometry of one face occurrence, in model space (file units).

    The loops come from the file's memo where :func:`prepare_boundaries` chained them.

    Parameters
    ----------
    iges : IgesFile
    ref : FaceRef
    tolerance : float
        Chordal tolerance for the trimming polylines, file units.

    Raises
    ------
    IgesError, GeometryError
        When the face cannot be built; the caller leaves it out with a warning.
    """
    kept = iges.decoded.get(("face loops", ref.entity, tolerance))
    face = kept[0] if kept is not None else _face_pieces(iges, ref, tolerance)
    sdef, surf_de, loops_pieces, outer_index, natural_outer, placement = face
    loops: list[np.ndarray] = []
    if kept is not None:
        for uv, scale, probes in kept[1]:
            loops.append(_unwrap(_fix_singular(sdef, uv, scale, probes), sdef.period_u, sdef.period_v))
    else:
        scale = 1.0
        for pieces in loops_pieces:
            chained, scale = _chained(pieces, tolerance, scale)
            if chained is not None:
                loops.append(_unwrap(_fix_singular(sdef, chained.uv, scale), sdef.period_u, sdef.period_v))

    if natural_outer:
        b = sdef.bounds
        if not all(np.isfinite(b)):
            raise GeometryError(f"surface DE {surf_de} is unbounded and the face gives no outer boundary")
        rect = np.array([[b[0], b[2]], [b[1], b[2]], [b[1], b[3]], [b[0], b[3]]])
        loops.insert(0, rect)
        outer_index = 0
    if not loops:
        raise GeometryError("face without a boundary loop")
    outer, holes, bounds, seams = _assemble_domain(loops, outer_index, sdef, ref.sense)
    surface, uv_map = sdef.to_nurbs(bounds)
    for axis, c in seams.items():
        surface, uv_map = _moved_seam(surface, uv_map, sdef, axis, c)
    outer_n = uv_map(outer)
    holes_n = [uv_map(h) for h in holes]
    domain = TrimmedDomain(outer_n, tuple(holes_n), tolerance_mm=tolerance)
    m = ref.transform @ placement
    if not np.all(np.abs(m - np.eye(4)) <= 1e-8 + 1e-5 * np.eye(4)):  # np.allclose(m, np.eye(4)), fewer calls
        surface = surface.transformed(m)
    sense = ref.sense if np.linalg.det(m[:3, :3]) > 0 else -ref.sense
    return FaceGeometry(surface, domain, sdef.entity_type, surf_de, sense)
