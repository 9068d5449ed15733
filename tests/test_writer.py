"""Tests of the IGES 5.3 writer and of the designed parts it writes.

Truth comes from outside the writer: Open CASCADE reads the files (face count,
area, bounding box, sewing into a closed shell, volume), the fixed-format reader
``scanplan.cad.sections`` re-reads every number, and the designed parts' areas
and volumes are computed here from their design (hand formulas for the block,
Gauss quadrature over the design's (u, v) regions for the hood).
"""

from __future__ import annotations

import functools
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scanplan.cad.sections import parse_iges, read_iges
from scanplan.cad.writer import DEFAULT_TIMESTAMP, TrimmedFace, format_iges, write_iges
from scanplan.errors import GeometryError, IgesError
from scanplan.geometry.nurbs import NurbsCurve, NurbsSurface
from scanplan.geometry.refine import reverse_curve
from scanplan.geometry.trim import TrimmedDomain

from designed_parts import PARTS, make_parts


# ---------------------------------------------------------------------------
# Open CASCADE helpers
# ---------------------------------------------------------------------------


def _quiet_occt():
    from OCP.Message import Message, Message_Gravity

    for printer in Message.DefaultMessenger_s().Printers():
        printer.SetTraceLevel(Message_Gravity.Message_Fail)


def occt_faces(path, surface_curve_mode: int = 0):
    """Faces of an IGES file as Open CASCADE reads it (mm), in file order."""
    from OCP.IFSelect import IFSelect_RetDone
    from OCP.IGESControl import IGESControl_Reader
    from OCP.Interface import Interface_Static
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    _quiet_occt()
    Interface_Static.SetCVal_s("xstep.cascade.unit", "MM")
    Interface_Static.SetIVal_s("read.surfacecurve.mode", surface_curve_mode)
    try:
        reader = IGESControl_Reader()
        assert reader.ReadFile(str(path)) == IFSelect_RetDone
        reader.TransferRoots()
        shape = reader.OneShape()
    finally:
        Interface_Static.SetIVal_s("read.surfacecurve.mode", 0)
    explorer = TopExp_Explorer(shape, TopAbs_FACE)
    faces = []
    while explorer.More():
        faces.append(TopoDS.Face(explorer.Current()))
        explorer.Next()
    return shape, faces


def occt_area(shape) -> float:
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps

    props = GProp_GProps()
    BRepGProp.SurfaceProperties_s(shape, props, 1e-10)
    return props.Mass()


def occt_bbox(shape) -> np.ndarray:
    from OCP.BRepBndLib import BRepBndLib
    from OCP.Bnd import Bnd_Box

    box = Bnd_Box()
    BRepBndLib.AddOptimal_s(shape, box, False, False)
    return np.array([*box.CornerMin().Coord(), *box.CornerMax().Coord()])


def occt_sew(faces, tolerance: float):
    """Sewing of the faces: (number of free edges, multiple edges, the closed shells' volume)."""
    from OCP.BRepBuilderAPI import BRepBuilderAPI_MakeSolid, BRepBuilderAPI_Sewing
    from OCP.BRepGProp import BRepGProp
    from OCP.GProp import GProp_GProps
    from OCP.ShapeFix import ShapeFix_Solid
    from OCP.TopAbs import TopAbs_SHELL
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    sewing = BRepBuilderAPI_Sewing(tolerance)
    for face in faces:
        sewing.Add(face)
    sewing.Perform()
    explorer = TopExp_Explorer(sewing.SewedShape(), TopAbs_SHELL)
    shells = []
    while explorer.More():
        shells.append(TopoDS.Shell(explorer.Current()))
        explorer.Next()
    volume = None
    if len(shells) == 1 and shells[0].Closed():
        fix = ShapeFix_Solid(BRepBuilderAPI_MakeSolid(shells[0]).Solid())
        fix.Perform()
        props = GProp_GProps()
        BRepGProp.VolumeProperties_s(fix.Solid(), props, 1e-10)
        volume = props.Mass()
    return sewing.NbFreeEdges(), sewing.NbMultipleEdges(), len(shells), volume


# ---------------------------------------------------------------------------
# Independent truth for the hood: Gauss quadrature over its design regions
# ---------------------------------------------------------------------------


def _gauss(a: float, b: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (b - a) * x + 0.5 * (a + b), 0.5 * (b - a) * w


def _hood_integrand(surface: NurbsSurface, u: np.ndarray, v: np.ndarray) -> dict[str, np.ndarray]:
    d = surface.derivatives(u, v, 1)
    su, sv = d[:, 1, 0], d[:, 0, 1]
    jac_xy = su[:, 0] * sv[:, 1] - su[:, 1] * sv[:, 0]
    return {"area": np.linalg.norm(np.cross(su, sv), axis=1), "shadow": jac_xy, "volume": d[:, 0, 0, 2] * jac_xy}


def _integrate_rectangle(surface, us, vs, n=24):
    total = {"area": 0.0, "shadow": 0.0, "volume": 0.0}
    for a, b in zip(us[:-1], us[1:]):
        for c, d in zip(vs[:-1], vs[1:]):
            xu, wu = _gauss(a, b, n)
            xv, wv = _gauss(c, d, n)
            uu, vv = np.meshgrid(xu, xv, indexing="ij")
            w = np.outer(wu, wv).ravel()
            for k, f in _hood_integrand(surface, uu.ravel(), vv.ravel()).items():
                total[k] += float(f @ w)
    return total


def _integrate_sector(surface, centre, radius, th0, th1, r_split=None, n=24):
    """Integrals over the disc sector ``th0..th1`` (polar, around ``centre``); ``r_split(theta)``
    gives a radius where the integrand has a knot-line kink (split there)."""
    total = {"area": 0.0, "shadow": 0.0, "volume": 0.0}
    th, wth = _gauss(th0, th1, n)
    lower = np.zeros_like(th)
    splits = [np.clip(r_split(th), 0.0, radius)] if r_split is not None else []
    for lo, hi in zip([lower, *splits], [*splits, np.full_like(th, radius)]):
        x, w = np.polynomial.legendre.leggauss(n)
        r = 0.5 * (hi - lo)[:, None] * x[None, :] + 0.5 * (hi + lo)[:, None]
        wr = 0.5 * (hi - lo)[:, None] * w[None, :]
        u = centre[0] + r * np.cos(th)[:, None]
        v = centre[1] + r * np.sin(th)[:, None]
        weight = (wr * r * wth[:, None]).ravel()
        for k, f in _hood_integrand(surface, u.ravel(), v.ravel()).items():
            total[k] += float(f @ weight)
    return total


@functools.cache
def hood_truth() -> dict[str, float]:
    """Area of every face kind, total area and volume of the hood, from its design."""
    surface = make_parts.hood_surface()
    lu, lv = make_parts.HOOD_SIZE
    ku, kv = np.unique(surface.knots_u), np.unique(surface.knots_v)
    rect = _integrate_rectangle(surface, ku, kv)
    (cu, cv), rc = make_parts.CUTOUT
    (hu, hv), rh = make_parts.HOLE
    # the cut-out lies in the last u span and is split by the v knot at its centre line
    assert ku[-2] < cu - rc and cv in kv
    cut = [_integrate_sector(surface, (cu, cv), rc, a, b) for a, b in ((0.5 * np.pi, np.pi), (np.pi, 1.5 * np.pi))]
    # the hole is crossed by the u knot ku[1] left of its centre and by the v knot through it
    k = ku[1]
    assert hu - rh < k < hu and hv in kv
    th1 = math.acos((k - hu) / rh)

    def r_split(th):
        return (k - hu) / np.cos(th)

    sectors = ((0.0, th1, None), (th1, np.pi, r_split), (np.pi, 2 * np.pi - th1, r_split),
               (2 * np.pi - th1, 2 * np.pi, None))
    hole = [_integrate_sector(surface, (hu, hv), rh, a, b, split) for a, b, split in sectors]
    region = {key: rect[key] - sum(c[key] for c in cut) - sum(h[key] for h in hole) for key in rect}

    # walls: area = integral of height |d(x, y)/dt| along the boundary, split where it crosses knots
    def wall(points_uv, dpoints_uv, s0, s1, breaks):
        total = 0.0
        edges = np.unique(np.concatenate([[s0, s1], [b for b in breaks if s0 < b < s1]]))
        for a, b in zip(edges[:-1], edges[1:]):
            s, w = _gauss(a, b, 40)
            uv, duv = points_uv(s), dpoints_uv(s)
            d = surface.derivatives(uv[:, 0], uv[:, 1], 1)
            tangent = d[:, 1, 0] * duv[:, :1] + d[:, 0, 1] * duv[:, 1:]
            total += float((d[:, 0, 0, 2] - make_parts.HOOD_FLOOR_Z) * np.linalg.norm(tangent[:, :2], axis=1) @ w)
        return total

    def line(a, b):
        a, b = np.asarray(a, float), np.asarray(b, float)
        crossings = [(k - a[0]) / (b[0] - a[0]) for k in ku if b[0] != a[0]]
        crossings += [(k - a[1]) / (b[1] - a[1]) for k in kv if b[1] != a[1]]
        return wall(lambda s: a + s[:, None] * (b - a), lambda s: np.broadcast_to(b - a, (s.size, 2)), 0.0, 1.0,
                    crossings)

    def circle(centre, r, th0, th1):
        c = np.asarray(centre, float)
        lo, hi = min(th0, th1), max(th0, th1)
        crossings = []
        for j in range(-2, 3):
            for kk in ku:
                if abs((kk - c[0]) / r) < 1:
                    angle = math.acos((kk - c[0]) / r)
                    crossings += [angle + 2 * np.pi * j, -angle + 2 * np.pi * j]
            for kk in kv:
                if abs((kk - c[1]) / r) < 1:
                    angle = math.asin((kk - c[1]) / r)
                    crossings += [angle + 2 * np.pi * j, np.pi - angle + 2 * np.pi * j]
        return wall(lambda s: c + r * np.column_stack([np.cos(s), np.sin(s)]),
                    lambda s: r * np.column_stack([-np.sin(s), np.cos(s)]), lo, hi, crossings)

    walls = [
        line((0, 0), (lu, 0)), line((lu, 0), (lu, cv - rc)), circle((cu, cv), rc, 0.5 * np.pi, 1.5 * np.pi),
        line((lu, cv + rc), (lu, lv)), line((lu, lv), (0, lv)), line((0, lv), (0, 0)),
        circle((hu, hv), rh, 0.0, 2 * np.pi),
    ]
    area = region["area"] + region["shadow"] + sum(walls)
    return {"top": region["area"], "bottom": region["shadow"], "walls": sum(walls), "area": area,
            "volume": region["volume"]}


POCKET_RIB_AREA = (
    2 * (160 * 120 + 160 * 40 + 120 * 40)  # block
    + 2 * (60 + 40) * 35  # pocket walls (opening and floor cancel)
    + 2 * (6 + 80) * 50  # rib walls (foot and top cancel)
)
POCKET_RIB_VOLUME = 160 * 120 * 40 - 60 * 40 * 35 + 6 * 80 * 50


# ---------------------------------------------------------------------------
# The bundled designed parts
# ---------------------------------------------------------------------------


def test_generated_files_are_reproducible(tmp_path):
    subprocess.run([sys.executable, str(PARTS / "make_parts.py"), str(tmp_path)], check=True, capture_output=True)
    for name in ("freeform_hood.igs", "pocket_rib.igs"):
        assert (tmp_path / name).read_bytes() == (PARTS / name).read_bytes(), f"{name} differs from its generator"


def test_pocket_rib_read_by_open_cascade():
    shape, faces = occt_faces(PARTS / "pocket_rib.igs")
    assert len(faces) == 16
    assert occt_area(shape) == pytest.approx(POCKET_RIB_AREA, rel=1e-12)
    assert POCKET_RIB_AREA == 76_400
    np.testing.assert_allclose(occt_bbox(shape), [0, 0, 0, 160, 120, 90], atol=2e-7)  # vertex tolerance 1e-7
    free, multiple, shells, volume = occt_sew(faces, 1e-6)
    assert (free, multiple, shells) == (0, 0, 1)
    assert volume == pytest.approx(POCKET_RIB_VOLUME, rel=1e-12)


def test_hood_read_by_open_cascade():
    truth = hood_truth()
    shape, faces = occt_faces(PARTS / "freeform_hood.igs")
    assert len(faces) == 13
    assert occt_area(shape) == pytest.approx(truth["area"], rel=1e-8)
    # convex hull: x, y, z of the top surface within its control net, whose extremes are corners
    np.testing.assert_allclose(occt_bbox(shape), [0, 0, 0, 200, 150, 105], atol=1e-6)


@pytest.mark.parametrize("name", ["freeform_hood.igs", "pocket_rib.igs"])
def test_designed_parts_are_closed(name):
    truth = POCKET_RIB_VOLUME if name == "pocket_rib.igs" else hood_truth()["volume"]
    # model-space trim curves: the faces meet exactly
    _, faces = occt_faces(PARTS / name, surface_curve_mode=-3)
    free, multiple, shells, volume = occt_sew(faces, 1e-6)
    assert (free, multiple, shells) == (0, 0, 1)
    assert volume == pytest.approx(truth, rel=1e-8)
    # parameter-space trim curves (Open CASCADE builds the 3D edges within its 1e-5 mm)
    _, faces = occt_faces(PARTS / name)
    free, multiple, shells, volume = occt_sew(faces, 2e-5)
    assert (free, multiple, shells) == (0, 0, 1)
    assert volume == pytest.approx(truth, rel=1e-8)


@pytest.mark.parametrize("name", ["freeform_hood.igs", "pocket_rib.igs"])
def test_designed_parts_tessellate_to_closed_outward_solids(name):
    import scanplan

    truth = POCKET_RIB_VOLUME if name == "pocket_rib.igs" else hood_truth()["volume"]
    part = scanplan.load_part(PARTS / name)
    mesh = part.tessellate(0.05).mesh
    assert mesh.is_watertight and mesh.is_winding_consistent
    # S_u x S_v points out of the material on every face: the enclosed volume is positive
    assert mesh.volume == pytest.approx(truth, rel=1e-3)


def test_hood_is_seen_at_varied_incidence_from_above():
    faces = make_parts.freeform_hood_faces()
    top = faces[0].surface
    u0, u1, v0, v1 = top.domain
    uu, vv = np.meshgrid(np.linspace(u0, u1, 41), np.linspace(v0, v1, 31), indexing="ij")
    normals = top.normals(uu.ravel(), vv.ravel())
    incidence = np.degrees(np.arccos(normals[:, 2]))
    assert incidence.min() < 10 and incidence.max() > 30
    assert np.all(normals[:, 2] > 0)


@pytest.mark.parametrize("name", ["freeform_hood.igs", "pocket_rib.igs"])
def test_round_trip_through_load_part(name, tmp_path):
    import scanplan

    faces = make_parts.freeform_hood_faces() if name == "freeform_hood.igs" else make_parts.pocket_rib_faces()
    ids = write_iges(tmp_path / name, faces)
    part = scanplan.load_part(tmp_path / name)
    assert part.face_ids == ids
    rng = np.random.default_rng(7)
    for written, read in zip(faces, part.faces):
        u0, u1, v0, v1 = written.surface.domain
        uv = rng.uniform([u0, v0], [u1, v1], size=(200, 2))
        np.testing.assert_allclose(read.surface.points(*uv.T), written.surface.points(*uv.T), rtol=0, atol=1e-9)
        # every vertex of the read trim polylines lies on a written loop
        for loop in read.domain.loops:
            dist = np.min([_distance_to_curve(loop, c) for c in written.loops], axis=0)
            assert dist.max() < 1e-6 * (u1 - u0 + v1 - v0)


@pytest.mark.parametrize("name", ["freeform_hood.igs", "pocket_rib.igs"])
def test_round_trip_areas_through_load_part(name):
    import scanplan

    part = scanplan.load_part(PARTS / name)
    ids = part.face_ids
    if name == "pocket_rib.igs":
        assert part.area_mm2 == pytest.approx(POCKET_RIB_AREA, rel=1e-6)
        box = np.array([0, 0, 0, 160, 120, 90])
    else:
        truth = hood_truth()
        assert part.area_mm2 == pytest.approx(truth["area"], rel=1e-4)
        assert part.face(ids[0]).area_mm2 == pytest.approx(truth["top"], rel=1e-4)
        assert part.face(ids[-1]).area_mm2 == pytest.approx(truth["bottom"], rel=1e-4)
        box = np.array([0, 0, 0, 200, 150, 105])
    # the part's box may be padded by its tessellation tolerance, never shrunk
    assert np.all(part.bbox_mm[:3] <= box[:3]) and np.all(part.bbox_mm[3:] >= box[3:])
    np.testing.assert_allclose(part.bbox_mm, box, atol=1e-2)


@pytest.mark.parametrize("name", ["BoredCube.igs", "example_45_faces.iges"])
def test_real_parts_written_back_read_alike_by_open_cascade(name, tmp_path):
    import scanplan

    part = scanplan.load_part(PARTS / name, tolerance_mm=1e-3)
    write_iges(tmp_path / name, part.faces)
    original, faces = occt_faces(PARTS / name)
    copy, copied = occt_faces(tmp_path / name)
    assert len(copied) == len(faces) == len(part.faces)
    # the copy's trims are the reader's polylines (within 1e-3 mm of the exact trims)
    assert occt_area(copy) == pytest.approx(occt_area(original), rel=1e-5)
    np.testing.assert_allclose(occt_bbox(copy), occt_bbox(original), atol=1e-4 * np.ptp(occt_bbox(original)))


def _distance_to_curve(points: np.ndarray, curve: NurbsCurve) -> np.ndarray:
    t0, t1 = curve.domain
    dense = curve.points(np.linspace(t0, t1, 20001))
    from scipy.spatial import cKDTree

    return cKDTree(dense).query(points)[0] - 0.5 * np.linalg.norm(np.diff(dense, axis=0), axis=1).max()


# ---------------------------------------------------------------------------
# File format
# ---------------------------------------------------------------------------


def _bilinear(z01: float = 0.0) -> NurbsSurface:
    ctrl = np.array([[[0.0, 0.0, 0.0], [0.0, 50.0, z01]], [[80.0, 0.0, 0.0], [80.0, 50.0, 0.0]]])
    return NurbsSurface(1, 1, [0, 0, 80, 80], [0, 0, 50, 50], ctrl, np.ones((2, 2)))


def _records(text: str) -> dict[str, list[str]]:
    lines = text.split("\n")
    assert lines[-1] == "" and all(len(line) == 80 for line in lines[:-1])
    sections: dict[str, list[str]] = {}
    for line in lines[:-1]:
        sections.setdefault(line[72], []).append(line)
    assert list(sections) == ["S", "G", "D", "P", "T"]
    for letter, records in sections.items():
        assert [int(r[73:]) for r in records] == list(range(1, len(records) + 1)), letter
    return sections


def test_records_directory_and_terminate_are_consistent():
    hole = np.array([[10.0, 10.0], [30.0, 10.0], [30.0, 20.0], [10.0, 20.0]])
    domain = TrimmedDomain(TrimmedDomain.rectangle(0, 80, 0, 50).outer, (hole,))
    text = format_iges([(_bilinear(3.0), domain), TrimmedFace(_bilinear())])
    sec = _records(text)
    d, p = sec["D"], sec["P"]
    assert len(d) % 2 == 0
    for k in range(0, len(d), 2):
        de = k + 1
        first, second = d[k], d[k + 1]
        etype, pointer = int(first[0:8]), int(first[8:16])
        assert int(second[0:8]) == etype
        count = int(second[24:32])
        block = p[pointer - 1 : pointer - 1 + count]
        assert all(int(line[64:72]) == de for line in block)
        assert block[0].startswith(f"{etype},") and block[-1][:64].rstrip().endswith(";")
        assert all(";" not in line[:64] for line in block[:-1])
        expected = {144: ("00000000",), 126: ("00010500", "00010000")}.get(etype, ("00010000",))
        assert first[64:72] in expected
        if etype == 142:
            bptr, cptr = (int(x) for x in block[0][:64].split(",")[3:5])
            assert d[bptr - 1][64:72] == "00010500" and d[cptr - 1][64:72] == "00010000"
    # parameter records belong to the entities in order, none left over
    assert sum(int(d[k + 1][24:32]) for k in range(0, len(d), 2)) == len(p)
    counts = sec["T"][0]
    assert counts[:32] == f"S{len(sec['S']):7d}G{len(sec['G']):7d}D{len(d):7d}P{len(p):7d}"
    types = [int(d[k][0:8]) for k in range(0, len(d), 2)]
    assert types == [128, 126, 126, 142, 126, 126, 142, 144, 128, 126, 126, 142, 144]


def test_global_section_and_entities_read_back():
    face = (_bilinear(3.0), TrimmedDomain.rectangle(0, 80, 0, 50))
    iges = parse_iges(format_iges([face], file_name="plate.igs", author="A. Person", organization="Lab",
                                  timestamp="20240229.235959"))
    g = iges.global_section
    assert (g.parameter_delimiter, g.record_delimiter) == (",", ";")
    assert (g.file_name, g.native_system_id, g.author, g.organization) == ("plate.igs", "scanplan", "A. Person", "Lab")
    assert (g.unit_flag, g.unit_name, g.model_scale, g.iges_version) == (2, "MM", 1.0, 11)
    assert g.created == g.modified == "20240229.235959"
    assert g.max_coordinate == 80.0 and 0 < g.min_resolution < 1e-3
    entries = iges.entries
    uses = {de: (e.entity_type, e.subordinate, e.entity_use) for de, e in entries.items()}
    assert sorted(uses.values()) == sorted([(128, 1, 0), (126, 1, 5), (126, 1, 0), (142, 1, 0), (144, 0, 0)])
    (face_de,) = [de for de, e in entries.items() if e.entity_type == 144]
    surf, n1, n2, outer = iges.parameters[face_de][:4]
    assert (entries[surf].entity_type, n1, n2, entries[outer].entity_type) == (128, 1, 0, 142)
    crtn, sptr, bptr, cptr, pref = iges.parameters[outer]
    assert sptr == surf and entries[bptr].entity_use == 5 and entries[cptr].entity_use == 0


def test_inch_files_hold_the_same_part():
    faces = make_parts.pocket_rib_faces()
    mm = parse_iges(format_iges(faces, units="MM"))
    inch = parse_iges(format_iges(faces, units="IN"))
    assert (inch.global_section.unit_flag, inch.global_section.unit_name) == (1, "IN")
    for de, entry in mm.entries.items():
        a, b = mm.parameters[de], inch.parameters[de]
        if entry.entity_type == 128:
            k1, k2 = a[0] + 1, a[1] + 1
            start = 9 + (k1 + a[2] + 1) + (k2 + a[3] + 1) + k1 * k2
            np.testing.assert_allclose(np.array(b[start : start + 3 * k1 * k2]) * 25.4, a[start : start + 3 * k1 * k2],
                                       rtol=1e-15, atol=1e-12)
            assert a[:start] == b[:start]


def test_inch_file_read_by_open_cascade(tmp_path):
    write_iges(tmp_path / "part_in.igs", make_parts.pocket_rib_faces(), units="INCH")
    shape, faces = occt_faces(tmp_path / "part_in.igs")
    assert len(faces) == 16
    assert occt_area(shape) == pytest.approx(POCKET_RIB_AREA, rel=1e-9)


finite = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, allow_infinity=False)


@settings(max_examples=40, deadline=None)
@given(
    corners=st.lists(finite, min_size=12, max_size=12),
    weights=st.lists(st.floats(min_value=0.1, max_value=10.0), min_size=4, max_size=4),
    start=st.floats(min_value=-1e3, max_value=1e3),
    length=st.floats(min_value=1e-3, max_value=1e3),
)
def test_every_number_reads_back_bit_for_bit(corners, weights, start, length):
    ctrl = np.array(corners).reshape(2, 2, 3)
    ctrl[1, 0, 0] += 2e4  # keep the patch from collapsing
    ctrl[0, 1, 1] += 2e4
    w = np.array(weights).reshape(2, 2)
    surface = NurbsSurface(1, 1, [start, start, start + length, start + length], [0.0, 0.0, 1.0, 1.0], ctrl, w)
    iges = parse_iges(format_iges([TrimmedFace(surface)]))
    (de,) = [k for k, e in iges.entries.items() if e.entity_type == 128]
    prm = iges.parameters[de]
    assert prm[:9] == (1, 1, 1, 1, 0, 0, int(np.all(w == w[0, 0])), 0, 0)
    assert prm[9:13] == tuple(surface.knots_u) and prm[13:17] == tuple(surface.knots_v)
    assert prm[17:21] == tuple(w.T.ravel())
    assert prm[21:33] == tuple(ctrl.transpose(1, 0, 2).ravel())
    assert prm[33:] == (start, start + length, 0.0, 1.0)


def test_awkward_reals_read_back_exactly():
    values = [1e-7, 1.0 / 3.0, -2.0 ** -1074, 1e16, 2.0 ** 53 + 2, -0.0, 123456.78901234567, 6.02214076e23]
    for value in values:
        surface = _bilinear()
        ctrl = surface.control_points.copy()
        ctrl[1, 1, 2] = value
        iges = parse_iges(format_iges([TrimmedFace(NurbsSurface(1, 1, surface.knots_u, surface.knots_v, ctrl,
                                                                 surface.weights))]))
        (de,) = [k for k, e in iges.entries.items() if e.entity_type == 128]
        assert iges.parameters[de][32] == value


def test_property_flags_of_a_closed_surface(tmp_path):
    # a full cylinder of radius 10, height 30: rational quadratic circle x line
    circle = make_parts.arc((0.0, 0.0), 10.0, 0.0, 360.0)
    ring = np.column_stack([circle.control_points, np.zeros(circle.weights.size)])
    ctrl = np.stack([ring, ring + [0.0, 0.0, 30.0]], axis=1)
    cylinder = NurbsSurface(2, 1, circle.knots, [0.0, 0.0, 30.0, 30.0], ctrl,
                            np.stack([circle.weights, circle.weights], axis=1))
    write_iges(tmp_path / "cyl.igs", [TrimmedFace(cylinder)])
    iges = read_iges(tmp_path / "cyl.igs")
    (de,) = [k for k, e in iges.entries.items() if e.entity_type == 128]
    # closed in u, open in v, rational, C1 across the seam (degree 2): periodic in u
    assert iges.parameters[de][4:9] == (1, 0, 0, 1, 0)
    shape, faces = occt_faces(tmp_path / "cyl.igs")
    assert len(faces) == 1
    assert occt_area(shape) == pytest.approx(2 * np.pi * 10.0 * 30.0, rel=1e-9)


def test_output_is_deterministic_and_dated_by_the_caller():
    faces = make_parts.pocket_rib_faces()
    a = format_iges(faces)
    assert a == format_iges(faces)
    b = format_iges(faces, timestamp="20310101.000000")
    changed = [i for i, (x, y) in enumerate(zip(a.split("\n"), b.split("\n"))) if x != y]
    assert changed and all(a.split("\n")[i][72] == "G" for i in changed)
    assert DEFAULT_TIMESTAMP in a


def test_write_is_atomic_and_replaces(tmp_path):
    target = tmp_path / "plate.igs"
    target.write_text("old content")
    face = TrimmedFace(_bilinear())
    assert write_iges(target, [face]) == (9,)
    assert target.read_text().startswith("scanplan")
    assert os.listdir(tmp_path) == ["plate.igs"]
    with pytest.raises(IgesError, match="cannot write"):
        write_iges(tmp_path / "missing" / "plate.igs", [face])
    assert os.listdir(tmp_path) == ["plate.igs"]


def test_faces_from_load_part_objects_and_pairs_are_accepted(tmp_path):
    class FaceLike:
        surface = _bilinear(2.0)
        domain = TrimmedDomain.rectangle(10, 70, 5, 45)

    write_iges(tmp_path / "two.igs", [FaceLike(), (FaceLike.surface, FaceLike.domain)])
    shape, faces = occt_faces(tmp_path / "two.igs")
    assert len(faces) == 2
    # the bilinear patch with one corner raised by 2: area of the trimmed region
    u, w = _gauss(10, 70, 30)
    v, wv = _gauss(5, 45, 30)
    uu, vv = np.meshgrid(u, v, indexing="ij")
    d = FaceLike.surface.derivatives(uu.ravel(), vv.ravel(), 1)
    area = np.linalg.norm(np.cross(d[:, 1, 0], d[:, 0, 1]), axis=1) @ np.outer(w, wv).ravel()
    assert occt_area(shape) == pytest.approx(2 * area, rel=1e-9)


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        ({"units": "FURLONG"}, IgesError, "unit"),
        ({"author": "Zoë"}, IgesError, "ASCII"),
        ({"timestamp": "2024-01-01"}, IgesError, "YYYYMMDD"),
    ],
)
def test_bad_arguments_are_rejected(kwargs, error, match):
    with pytest.raises(error, match=match):
        format_iges([TrimmedFace(_bilinear())], **kwargs)


def test_bad_faces_are_rejected():
    surface = _bilinear()
    with pytest.raises(GeometryError, match="at least one face"):
        format_iges([])
    with pytest.raises(GeometryError, match="closed"):
        TrimmedFace(surface, make_parts.line((1.0, 1.0), (20.0, 20.0)))
    with pytest.raises(GeometryError, match="inside the surface domain"):
        TrimmedFace(surface, make_parts.rectangle(-5.0, 20.0, 1.0, 20.0))
    with pytest.raises(GeometryError, match="expected a TrimmedFace"):
        format_iges([surface])
    # a clockwise outer loop is stored counter-clockwise
    face = TrimmedFace(surface, reverse_curve(make_parts.rectangle(1.0, 20.0, 1.0, 20.0)))
    pts = face.outer.points(np.linspace(*face.outer.domain, 9))
    assert 0.5 * np.sum(pts[:-1, 0] * pts[1:, 1] - pts[1:, 0] * pts[:-1, 1]) > 0
