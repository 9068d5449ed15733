"""Tests of scanplan.cad.curves and scanplan.cad.transforms.

Truth comes from outside the decoders: the IGES parameters themselves through
analytic formulas (arcs, lines, splines, conics), geomdl's evaluator (126 ranges),
Open CASCADE's reading of the same entities (every curve type in the real files),
and matrices composed by hand (124 chains).
"""

from __future__ import annotations

import functools
import glob
import importlib.util
import os
import warnings
from collections import Counter

import numpy as np
import pytest
from geomdl import NURBS

from scanplan.cad.curves import (
    CURVE_TYPES,
    CurveNotSupported,
    decode_curve,
    decode_direction,
    decode_iges_curve,
    decode_point,
)
from scanplan.cad.parametrization import join_curves
from scanplan.cad.sections import DirectoryEntry, GlobalSection, IgesFile, IgesWarning, read_iges
from scanplan.cad.transforms import apply_to_vectors, apply_transform, entity_transform
from scanplan.errors import IgesError
from scanplan.geometry.nurbs import curve_points
from scanplan.geometry.projection import closest_point_on_curve

DATA = "/work/shared/data/iges"
FILES = sorted(glob.glob(os.path.join(DATA, "**", "*.ig*s"), recursive=True))
HAVE_OCCT = importlib.util.find_spec("OCP") is not None


@functools.lru_cache(maxsize=None)
def _read(path: str) -> IgesFile:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgesWarning)
        return read_iges(path)


def make_iges(entities: dict[int, tuple]) -> IgesFile:
    """An in-memory IgesFile: ``{de: (type, params, form, transform, use)}`` (last three optional)."""
    entries, parameters, lines = {}, {}, {}
    for de, spec in entities.items():
        etype, params, form, transform, use = (*spec, 0, 0, 0)[:5] if len(spec) < 5 else spec
        entries[de] = DirectoryEntry(
            number=de, entity_type=etype, parameter_pointer=de, structure=0, line_font=0, level=0, view=0,
            transform=transform, label_display=0, blank_status=0, subordinate=0, entity_use=use, hierarchy=0,
            line_weight=0, color=0, parameter_line_count=1, form=form, label="", subscript=0, line=de,
        )
        parameters[de] = tuple(params)
        lines[de] = 100 + de
    return IgesFile("<test>", "", GlobalSection(), entries, parameters, lines)


def _rotation(axis: np.ndarray, angle: float, shift: np.ndarray) -> tuple:
    """A 124 parameter list for a rotation about ``axis`` then a translation, and its 4x4 matrix."""
    k = np.asarray(axis, float) / np.linalg.norm(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    r = np.eye(3) + np.sin(angle) * kx + (1 - np.cos(angle)) * kx @ kx
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, shift
    return tuple(np.column_stack([r, shift]).ravel()), m


def _size(iges: IgesFile) -> float:
    pts = []
    for de, e in iges.entries.items():
        if e.entity_type in (100, 110, 126) and e.entity_use != 5:
            pts.extend(c.control_points for c in decode_curve(iges, de))
    pts = np.vstack(pts) if pts else np.zeros((1, 3))
    return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0))) or 1.0


# ---------------------------------------------------------------------------
# Real files
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("path", FILES, ids=os.path.basename)
def test_every_curve_in_the_real_files_decodes(path):
    iges = _read(path)
    failures: Counter = Counter()
    decoded: Counter = Counter()
    for de, entry in iges.entries.items():
        if entry.entity_type not in CURVE_TYPES:
            continue
        try:
            curves = decode_curve(iges, de, parametric=entry.entity_use == 5)
        except IgesError:
            failures[entry.entity_type] += 1
            continue
        decoded[entry.entity_type] += 1
        assert curves, f"DE {de} gave no pieces"
        dim = 2 if entry.entity_use == 5 else 3
        assert all(c.dim == dim for c in curves)
        assert all(np.all(np.isfinite(c.control_points)) for c in curves)
    assert failures == Counter(), f"decoded {dict(decoded)}, failed {dict(failures)}"


@pytest.mark.parametrize("path", [f for f in FILES if "bracket" in f or "impeller" in f or "model1" in f], ids=os.path.basename)
def test_arcs_in_real_files_match_their_parameters(path):
    """Every 100: radius, plane, end points and counter-clockwise sense from the raw parameters."""
    iges = _read(path)
    arcs = [de for de, e in iges.entries.items() if e.entity_type == 100]
    assert arcs
    for de in arcs:
        zt, x1, y1, x2, y2, x3, y3 = (float(v) for v in iges.parameters[de][:7])
        m = entity_transform(iges, de)
        r = np.hypot(x2 - x1, y2 - y1)
        center = apply_transform(m, np.array([x1, y1, zt]))
        normal = apply_to_vectors(m, np.array([0.0, 0.0, 1.0]))
        (curve,) = decode_curve(iges, de)
        t = np.linspace(*curve.domain, 41)
        pts = curve_points(curve, t)
        np.testing.assert_allclose(np.linalg.norm(pts - center, axis=1), r, rtol=1e-12, atol=1e-12 * r)
        np.testing.assert_allclose((pts - center) @ normal, 0.0, atol=1e-12 * r)
        np.testing.assert_allclose(pts[0], apply_transform(m, np.array([x2, y2, zt])), atol=1e-12 * r)
        end_dir = np.array([x3 - x1, y3 - y1, 0.0]) / np.hypot(x3 - x1, y3 - y1)
        np.testing.assert_allclose(pts[-1], apply_transform(m, np.array([x1, y1, zt]) + r * end_dir), atol=1e-9 * r)
        # counter-clockwise about the definition z axis: (p - c) x p' along +normal
        turn = np.cross(pts[:-1] - center, np.diff(pts, axis=0)) @ normal
        assert np.all(turn > 0), f"DE {de} is not counter-clockwise"


# ---------------------------------------------------------------------------
# Open CASCADE as an independent reader of the same entities
# ---------------------------------------------------------------------------


@functools.lru_cache(maxsize=None)
def _occt_reader(path: str):
    from OCP.IGESControl import IGESControl_Reader
    from OCP.Interface import Interface_Static
    from OCP.Message import Message

    for printer in list(Message.DefaultMessenger_s().Printers()):
        Message.DefaultMessenger_s().RemovePrinter(printer)
    reader = IGESControl_Reader()
    Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
    reader.ReadFile(path)
    return reader


def _occt_edges(path: str, de: int):
    """(sample points (k, 3), per-edge (curve, first, last)) of Open CASCADE's transfer of one entity, mm."""
    from OCP.BRep import BRep_Tool
    from OCP.BRepAdaptor import BRepAdaptor_Curve
    from OCP.TopAbs import TopAbs_EDGE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    reader = _occt_reader(path)
    if not reader.TransferOne((de + 1) // 2):
        return None
    shape = reader.Shape(reader.NbShapes())
    explorer = TopExp_Explorer(shape, TopAbs_EDGE)
    samples, edges = [], []
    while explorer.More():
        edge = TopoDS.Edge(explorer.Current())
        adaptor = BRepAdaptor_Curve(edge)
        a, b = adaptor.FirstParameter(), adaptor.LastParameter()
        for t in np.linspace(a, b, 9):
            p = adaptor.Value(float(t))
            samples.append((p.X(), p.Y(), p.Z()))
        edges.append((BRep_Tool.Curve_s(edge, a, b), a, b, adaptor))
        explorer.Next()
    return np.array(samples), edges


def _distance_to_edges(edges, points: np.ndarray) -> np.ndarray:
    from OCP.GeomAPI import GeomAPI_ProjectPointOnCurve
    from OCP.gp import gp_Pnt

    out = np.full(points.shape[0], np.inf)
    for curve, a, b, adaptor in edges:
        ends = [adaptor.Value(a), adaptor.Value(b)]
        for i, p in enumerate(points):
            q = gp_Pnt(*map(float, p))
            d = min(q.Distance(e) for e in ends)
            proj = GeomAPI_ProjectPointOnCurve(q, curve, a, b)
            if proj.NbPoints() > 0:
                d = min(d, proj.LowerDistance())
            out[i] = min(out[i], d)
    return out


@pytest.mark.skipif(not HAVE_OCCT, reason="Open CASCADE (cadquery-ocp) is not installed")
@pytest.mark.parametrize("path", FILES, ids=os.path.basename)
def test_curves_match_open_cascade(path):
    """Up to 12 curves of each type per file: both point sets lie on the other's curve."""
    iges = _read(path)
    factor = iges.units[1]
    size = _size(iges) * factor
    by_type: dict[int, list[int]] = {}
    for de, e in iges.entries.items():
        if e.entity_type in CURVE_TYPES and e.entity_use != 5:
            by_type.setdefault(e.entity_type, []).append(de)
    if not by_type:
        pytest.skip("no model-space curves in this file")
    worst: dict[int, float] = {}
    for etype, des in by_type.items():
        for de in des[:: max(1, len(des) // 12)][:12]:
            reference = _occt_edges(path, de)
            assert reference is not None, f"Open CASCADE did not transfer DE {de}"
            occ_points, edges = reference
            curves = decode_curve(iges, de)
            mine = np.vstack([curve_points(c, np.linspace(*c.domain, 9)) for c in curves]) * factor
            d_mine = _distance_to_edges(edges, mine).max()
            d_occ = np.full(occ_points.shape[0], np.inf)
            for c in curves:
                d_occ = np.minimum(d_occ, closest_point_on_curve(c, occ_points / factor)[2] * factor)
            worst[etype] = max(worst.get(etype, 0.0), d_mine, d_occ.max())
    assert max(worst.values()) <= 1e-7 * size, f"relative deviation per type: { {k: v / size for k, v in worst.items()} }"


# ---------------------------------------------------------------------------
# Hand-built entities
# ---------------------------------------------------------------------------


def test_arc_quarter_full_circle_and_iges_parameter():
    iges = make_iges({
        1: (100, (2.0, 1.0, 1.0, 3.0, 1.0, 1.0, 3.0)),  # centre (1, 1), start (3, 1), end (1, 3): a quarter
        3: (100, (0.0, 0.0, 0.0, 0.0, -2.0, 0.0, -2.0)),  # start == end: a full circle from -90 degrees
        5: (100, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, -1.0)),  # from 0 to 270 degrees counter-clockwise
    })
    (quarter,) = decode_curve(iges, 1)
    t = np.linspace(*quarter.domain, 50)
    pts = curve_points(quarter, t)
    np.testing.assert_allclose(np.hypot(pts[:, 0] - 1, pts[:, 1] - 1), 2.0, rtol=1e-14)
    np.testing.assert_allclose(pts[:, 2], 2.0)
    assert np.all(pts[:, 0] >= 1 - 1e-12) and np.all(pts[:, 1] >= 1 - 1e-12)
    np.testing.assert_allclose(pts[[0, -1]], [[3, 1, 2], [1, 3, 2]], atol=1e-14)

    full = decode_iges_curve(iges, 3)
    np.testing.assert_allclose(full.iges_range, (1.5 * np.pi, 3.5 * np.pi))
    angles = np.linspace(1.5 * np.pi, 3.5 * np.pi, 33)
    np.testing.assert_allclose(full.points(angles), np.column_stack([2 * np.cos(angles), 2 * np.sin(angles), 0 * angles]), atol=1e-14)
    # the IGES angle is defined up to whole turns
    np.testing.assert_allclose(full.points(angles[5:6] - 2 * np.pi), full.points(angles[5:6]), atol=1e-14)

    three = decode_iges_curve(iges, 5)
    np.testing.assert_allclose(three.iges_range, (0.0, 1.5 * np.pi))
    mid = three.points([0.75 * np.pi])[0]
    np.testing.assert_allclose(mid, [np.cos(0.75 * np.pi), np.sin(0.75 * np.pi), 0.0], atol=1e-15)


def test_line_forms_and_parametrization():
    iges = make_iges({
        1: (110, (1.0, 2.0, 3.0, 4.0, 6.0, 3.0)),
        3: (110, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0), 1),
        5: (110, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0), 2),
    })
    line = decode_iges_curve(iges, 1)
    t = np.array([0.0, 0.25, 1.0])
    np.testing.assert_allclose(line.points(t), np.array([1.0, 2.0, 3.0]) + t[:, None] * [3.0, 4.0, 0.0])
    for de in (3, 5):
        with pytest.warns(IgesWarning, match="bounded"):
            assert decode_curve(iges, de) == []


def test_decoding_is_kept_per_file_and_repeats_its_warnings():
    iges = make_iges({
        1: (110, (1.0, 2.0, 3.0, 4.0, 6.0, 3.0)),
        3: (110, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0), 1),
        5: (110, (0.0, 0.0, 0.0)),  # too short
    })
    assert decode_iges_curve(iges, 1) is decode_iges_curve(iges, 1)
    for _ in range(2):  # a kept curve warns on every call, as a fresh decode does
        with pytest.warns(IgesWarning, match="bounded"):
            assert decode_curve(iges, 3) == []
    for _ in range(2):  # failures are not kept
        with pytest.raises(IgesError):
            decode_curve(iges, 5)
    assert ("curve", 5) not in iges.decoded


def test_parametric_curve_drops_z_after_the_transform():
    params, m = _rotation([1.0, 0.0, 0.0], 0.5 * np.pi, np.array([1.0, 2.0, 3.0]))
    iges = make_iges({
        1: (124, params),
        3: (110, (0.0, 0.0, 5.0, 1.0, 1.0, 5.0), 0, 1, 5),
    })
    (curve,) = decode_curve(iges, 3, parametric=True)
    assert curve.dim == 2
    expect = apply_transform(m, np.array([[0.0, 0.0, 5.0], [1.0, 1.0, 5.0]]))[:, :2]
    np.testing.assert_allclose(curve_points(curve, np.array(curve.domain)), expect, atol=1e-14)


def test_transform_chains_compose_inner_first_and_cycles_are_errors():
    p1, m1 = _rotation([0.0, 0.0, 1.0], 0.3, np.array([1.0, 0.0, 0.0]))
    p2, m2 = _rotation([1.0, 1.0, 0.0], 1.1, np.array([0.0, -2.0, 5.0]))
    p3, m3 = _rotation([0.0, 1.0, 0.0], -0.7, np.array([3.0, 0.0, 0.0]))
    iges = make_iges({
        1: (124, p1, 0, 3),  # 124 #1 points to #3, which points to #5
        3: (124, p2, 0, 5),
        5: (124, p3),
        7: (116, (1.0, 2.0, 3.0, 0), 0, 1),
        9: (124, p1, 0, 11),  # a cycle 9 -> 11 -> 9
        11: (124, p2, 0, 9),
        13: (116, (0.0, 0.0, 0.0, 0), 0, 9),
        15: (123, (0.0, 0.0, 2.0), 0, 1),
    })
    chain = m3 @ m2 @ m1
    np.testing.assert_allclose(entity_transform(iges, 7), chain, atol=1e-15)
    np.testing.assert_allclose(decode_point(iges, 7), (chain @ [1.0, 2.0, 3.0, 1.0])[:3], atol=1e-14)
    np.testing.assert_allclose(decode_direction(iges, 15), chain[:3, :3] @ [0.0, 0.0, 2.0], atol=1e-14)
    with pytest.raises(IgesError, match="cycle") as info:
        entity_transform(iges, 13)
    assert info.value.entity == 13
    bad = make_iges({1: (124, p1, 5), 3: (116, (0.0, 0.0, 0.0, 0), 0, 1), 5: (116, (0.0,) * 3, 0, 3)})
    with pytest.raises(IgesError, match="form"):
        entity_transform(bad, 3)
    with pytest.raises(IgesError, match="type 124"):
        entity_transform(bad, 5)


def test_reflection_matrix_with_wrong_form_warns():
    params = (1.0, 0, 0, 0, 0, 1.0, 0, 0, 0, 0, -1.0, 0)  # det = -1 written as form 0
    iges = make_iges({1: (124, params, 0), 3: (116, (0.0, 0.0, 1.0, 0), 0, 1), 5: (124, params, 1), 7: (116, (0, 0, 1, 0), 0, 5)})
    with pytest.warns(UserWarning, match="not a rotation"):
        entity_transform(iges, 3)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_allclose(decode_point(iges, 7), [0.0, 0.0, -1.0])


def test_rotation_matrix_warnings_give_the_deviation_and_determinant():
    p, m = _rotation([1.0, 2.0, 0.5], 0.8, np.array([1.0, 2.0, 3.0]))
    nearly = tuple(x * (1 + 1e-8) for x in p)  # orthonormal within the tolerance, det R > 0
    doubled = tuple(2.0 * x if i % 4 != 3 else x for i, x in enumerate(p))
    iges = make_iges({1: (124, nearly, 0), 3: (124, nearly, 1), 5: (124, doubled, 0)})
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        np.testing.assert_allclose(entity_transform(iges, 1), m, atol=1e-7)
    with pytest.warns(UserWarning, match=r"form 1\) is not a reflection \(\|R\^T R - I\| = 2e-08, det R = 1\)"):
        entity_transform(iges, 3)
    with pytest.warns(UserWarning, match=r"not a rotation \(\|R\^T R - I\| = 3, det R = 8\)"):
        entity_transform(iges, 5)


def test_composite_concatenates_constituents_with_their_transforms():
    p1, m1 = _rotation([0.0, 0.0, 1.0], 0.5 * np.pi, np.array([0.0, 0.0, 0.0]))
    p2, m2 = _rotation([0.0, 0.0, 1.0], 0.0, np.array([0.0, 0.0, 10.0]))
    iges = make_iges({
        1: (124, p1),
        3: (124, p2),
        5: (110, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0)),
        7: (100, (0.0, 0.0, 1.0, 1.0, 1.0, 0.0, 2.0), 0, 1),  # arc centre (0, 1) turned by 90 degrees
        9: (102, (2, 5, 7), 0, 3),
        11: (102, (2, 9, 13)),
        13: (110, (0.0, 0.0, 0.0, 0.0, 0.0, 1.0)),
        15: (102, (1, 17)),
        17: (102, (1, 15)),
    })
    comp = decode_iges_curve(iges, 9)
    assert [c.degree for c in comp.pieces] == [1, 2]
    # the line, then the quarter arc: IGES parameter runs [0, 1] then the arc's angles shifted
    np.testing.assert_allclose(comp.breaks, [0.0, 1.0, 1.0 + 0.5 * np.pi])
    arc_start = m2 @ m1 @ [1.0, 1.0, 0.0, 1.0]
    np.testing.assert_allclose(comp.points([1.0])[0], arc_start[:3], atol=1e-14)
    np.testing.assert_allclose(comp.points([0.0])[0], [0.0, 0.0, 10.0], atol=1e-14)
    centre = (m2 @ m1 @ [0.0, 1.0, 0.0, 1.0])[:3]
    theta = np.linspace(1.0, 1.0 + 0.5 * np.pi, 9)
    np.testing.assert_allclose(np.linalg.norm(comp.points(theta) - centre, axis=1), 1.0, rtol=1e-14)
    nested = decode_curve(iges, 11)
    assert len(nested) == 3
    np.testing.assert_allclose(curve_points(nested[-1], [nested[-1].domain[1]])[0], [0.0, 0.0, 1.0])
    with pytest.raises(IgesError, match="cycle"):
        decode_curve(iges, 15)


def test_conic_ellipse_points_satisfy_the_implicit_equation():
    # x^2 / 16 + y^2 / 4 = 1 from (4, 0) to (0, 2), counter-clockwise
    a, b, c, d, e, f = 1 / 16, 0.0, 1 / 4, 0.0, 0.0, -1.0
    iges = make_iges({1: (104, (a, b, c, d, e, f, 3.0, 4.0, 0.0, 0.0, 2.0), 1)})
    (curve,) = decode_curve(iges, 1)
    pts = curve_points(curve, np.linspace(*curve.domain, 40))
    x, y = pts[:, 0], pts[:, 1]
    np.testing.assert_allclose(a * x * x + b * x * y + c * y * y + d * x + e * y + f, 0.0, atol=1e-13)
    np.testing.assert_allclose(pts[:, 2], 3.0)
    assert np.all(x >= -1e-12) and np.all(y >= -1e-12)
    np.testing.assert_allclose(pts[[0, -1], :2], [[4, 0], [0, 2]], atol=1e-13)


def test_copious_data_forms():
    iges = make_iges({
        1: (106, (1, 3, 7.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0), 11),
        3: (106, (2, 3, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0, 1.0, 2.0), 12),
        5: (106, (1, 3, 0.0, 0.0, 0.0, 1.0, 0.0, 1.0, 1.0), 63),
        7: (106, (1, 2, 0.0, 0.0, 0.0, 1.0, 0.0), 40),
    })
    (path,) = decode_curve(iges, 1)
    np.testing.assert_allclose(path.control_points, [[0, 0, 7], [1, 0, 7], [1, 1, 7]])
    (path3,) = decode_curve(iges, 3)
    np.testing.assert_allclose(path3.control_points[-1], [1, 1, 2])
    (closed,) = decode_curve(iges, 5)
    np.testing.assert_allclose(closed.control_points[0], closed.control_points[-1])
    with pytest.raises(CurveNotSupported) as info:
        decode_curve(iges, 7)
    assert (info.value.entity, info.value.entity_type, info.value.form) == (7, 106, 40)


def test_parametric_spline_matches_its_polynomials():
    # two cubic segments on [0, 1] and [1, 3], C0 at the breakpoint
    seg1 = [[0.0, 1.0, 0.5, -0.25], [1.0, 0.0, 2.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    x1 = np.polyval(seg1[0][::-1], 1.0)
    y1 = np.polyval(seg1[1][::-1], 1.0)
    z1 = np.polyval(seg1[2][::-1], 1.0)
    seg2 = [[x1, -1.0, 0.0, 0.1], [y1, 0.5, 0.0, 0.0], [z1, 0.0, 1.0, 0.0]]
    coef = np.array([seg1, seg2]).ravel()
    params = (3, 0, 3, 2, 0.0, 1.0, 3.0, *coef, *([0.0] * 12))
    iges = make_iges({1: (112, params)})
    curve = decode_iges_curve(iges, 1)
    t = np.linspace(0.0, 3.0, 31)
    seg = np.where(t <= 1.0, 0, 1)
    s = t - np.array([0.0, 1.0])[seg]
    expect = np.stack([sum(np.array([seg1, seg2])[seg, axis, k] * s**k for k in range(4)) for axis in range(3)], axis=1)
    np.testing.assert_allclose(curve.points(t), expect, atol=1e-12)


def _geomdl_curve(degree, knots, ctrl, weights):
    c = NURBS.Curve(normalize_kv=False)
    c.degree = degree
    c.ctrlptsw = [list(p * w) + [w] for p, w in zip(ctrl, weights)]
    c.knotvector = list(knots)
    return c


def test_bspline_range_is_extracted_exactly_and_weights_checked():
    rng = np.random.default_rng(3)
    k, m = 6, 3
    knots = np.concatenate([[0.0] * 4, [0.5, 1.2, 2.0], [3.0] * 4])
    weights = rng.uniform(0.5, 2.0, k + 1)
    ctrl = rng.normal(size=(k + 1, 3))
    v0, v1 = 0.3, 2.4
    params = (k, m, 0, 0, 0, 0, *knots, *weights, *ctrl.ravel(), v0, v1, 0.0, 0.0, 1.0)
    iges = make_iges({1: (126, params), 3: (126, params[:6] + tuple(knots) + (-1.0,) + params[6 + len(knots) + 1 :])})
    (curve,) = decode_curve(iges, 1)
    assert curve.domain == pytest.approx((v0, v1), abs=1e-15)
    ref = _geomdl_curve(m, knots, ctrl, weights)
    t = np.linspace(v0, v1, 25)
    np.testing.assert_allclose(curve_points(curve, t), np.array([ref.evaluate_single(float(x)) for x in t]), atol=1e-12)
    with pytest.raises(IgesError, match="non-positive weights"):
        decode_curve(iges, 3)


def test_bspline_data_errors_name_the_run_and_the_parameter():
    k, m = 3, 2
    knots = [0.0, 0.0, 0.0, 0.5, 1.0, 1.0, 1.0]
    head, weights, ctrl = (k, m, 0, 0, 0, 0), [1.0, 0.5, 2.0, 1.0], list(np.arange(12.0))
    tail = [0.0, 1.0, 0.0, 0.0, 1.0]

    def message(knots=knots, weights=weights, ctrl=ctrl, tail=tail):
        iges = make_iges({1: (126, (*head, *knots, *weights, *ctrl, *tail))})
        with pytest.raises(IgesError) as info:
            decode_curve(iges, 1)
        return str(info.value)

    assert "parameter 15 (weights): expected a number, got 'w'" in message(weights=[1.0, "w", 2.0, 1.0])
    assert "parameter 9 (knots): expected a number, got 'k'" in message(knots=[*knots[:2], "k", *knots[3:]])
    assert "non-finite values among knots" in message(knots=[*knots[:2], None, *knots[3:]])
    assert "non-finite values among control points" in message(ctrl=[*ctrl[:5], np.inf, *ctrl[6:]])
    assert "non-finite values among knots" in message(knots=[*knots[:3], np.nan, *knots[4:]], weights=[1.0, "w", 1, 1])
    assert "expected 12 values of control points from parameter 18" in message(ctrl=ctrl[:7], tail=[])
    assert "B-spline curve knots decrease" in message(knots=[*knots[:3], 0.7, 0.6, *knots[5:]], weights=[1, -1, 1, 1])
    assert "non-positive weights" in message(weights=[1.0, 0.0, 1.0, 1.0])
    assert "NurbsCurve: empty parameter range" in message(knots=[0.0] * 7)


def test_line_end_point_errors_name_the_point():
    for params, text in (
        ((0.0, 0.0, 0.0, 1.0, "x", 0.0), "parameter 5 (X2 Y2 Z2): expected a number, got 'x'"),
        ((0.0, np.nan, 0.0, 1.0, 0.0, 0.0), "non-finite values among X1 Y1 Z1"),
        ((0.0, 0.0, 0.0, 1.0), "expected 3 values of X2 Y2 Z2 from parameter 4"),
        ((1.0, 2.0, 3.0, 1.0, 2.0, 3.0), "line has coincident end points"),
    ):
        with pytest.raises(IgesError) as info:
            decode_curve(make_iges({1: (110, params)}), 1)
        assert text in str(info.value)


def test_unsupported_types_name_the_entity():
    iges = make_iges({1: (130, (1, 2, 3)), 3: (116, (1.0, 2.0, 3.0, 0))})
    for de, etype in ((1, 130), (3, 116)):
        with pytest.raises(CurveNotSupported) as info:
            decode_curve(iges, de)
        assert info.value.entity == de and info.value.entity_type == etype
        assert f"entity DE {de}" in str(info.value)


def test_join_curves_is_exact_for_mixed_degrees_and_weights():
    iges = make_iges({
        1: (110, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0)),
        3: (100, (0.0, 1.0, 1.0, 1.0, 0.0, 2.0, 1.0)),  # from (1, 0) to (2, 1) about (1, 1)
        5: (102, (2, 1, 3)),
    })
    comp = decode_iges_curve(iges, 5)
    joined, offsets = join_curves(comp.pieces)
    assert joined.degree == 2
    for piece, off in zip(comp.pieces, offsets):
        s = np.linspace(*piece.domain, 17)
        np.testing.assert_allclose(curve_points(joined, s + off), curve_points(piece, s), atol=1e-14)
