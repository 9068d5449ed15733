"""Tests of scanplan.cad.surfaces.

The strongest check is the one the exporters wrote into the files: a 142 curve on a
surface carries the same boundary twice, in model space (CPTR) and in the
surface's own parameter space (BPTR), and a 508 loop of a B-rep face both a model
edge and a parameter curve.  Mapping the parameter-space curve through
``from_iges_parameters``, ``to_nurbs`` and NURBS evaluation must land on the
model-space curve; that tests each entity's parametrization convention against
what SolidWorks, Spatial, CATIA, EUCLID and Open CASCADE wrote.  Surfaces are also
compared with Open CASCADE's reading of the same entities, with geomdl (128), and
hand-built entities with the analytic formulas of their definitions.
"""

from __future__ import annotations

import functools
import glob
import importlib.util
import os
import warnings
from collections import Counter, defaultdict

import numpy as np
import pytest
from geomdl import NURBS

from scanplan.cad.curves import decode_curve
from scanplan.cad.sections import DirectoryEntry, GlobalSection, IgesFile, IgesWarning, read_iges
from scanplan.cad.surfaces import SURFACE_TYPES, SurfaceNotSupported, decode_surface
from scanplan.errors import GeometryError, IgesError
from scanplan.geometry.nurbs import curve_points, surface_derivatives, surface_points
from scanplan.geometry.projection import closest_point_on_curve, closest_point_on_surface

DATA = "/work/shared/data/iges"
FILES = sorted(glob.glob(os.path.join(DATA, "**", "*.ig*s"), recursive=True))
HAVE_OCCT = importlib.util.find_spec("OCP") is not None
TWO_PI = 2 * np.pi


@functools.lru_cache(maxsize=None)
def _read(path: str) -> IgesFile:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IgesWarning)
        return read_iges(path)


def make_iges(entities: dict[int, tuple]) -> IgesFile:
    """An in-memory IgesFile: ``{de: (type, params, form, transform)}`` (last two optional)."""
    entries, parameters, lines = {}, {}, {}
    for de, spec in entities.items():
        etype, params, form, transform = (*spec, 0, 0)[:4]
        entries[de] = DirectoryEntry(
            number=de, entity_type=etype, parameter_pointer=de, structure=0, line_font=0, level=0, view=0,
            transform=transform, label_display=0, blank_status=0, subordinate=0, entity_use=0, hierarchy=0,
            line_weight=0, color=0, parameter_line_count=1, form=form, label="", subscript=0, line=de,
        )
        parameters[de] = tuple(params)
        lines[de] = 100 + de
    return IgesFile("<test>", "", GlobalSection(), entries, parameters, lines)


@functools.lru_cache(maxsize=None)
def _size(path: str) -> float:
    iges = _read(path)
    pts = []
    for de, e in iges.entries.items():
        if e.entity_type in (100, 110, 126) and e.entity_use != 5:
            pts.extend(c.control_points for c in decode_curve(iges, de))
        if e.entity_type == 128:
            pts.append(decode_surface(iges, de).surface.control_points.reshape(-1, 3))
    pts = np.vstack(pts)
    return float(np.linalg.norm(pts.max(axis=0) - pts.min(axis=0)))


def _grid(bounds, n=7, box=1.0):
    """An n x n grid of cell centres inside bounds, infinite sides replaced by +-box."""
    b = [max(min(x, box), -box) for x in bounds]
    f = (np.arange(n) + 0.5) / n
    u, v = np.meshgrid(b[0] + f * (b[1] - b[0]), b[2] + f * (b[3] - b[2]), indexing="ij")
    return np.column_stack([u.ravel(), v.ravel()]), tuple(b)


def _rodrigues(points, axis_point, axis, angles):
    k = axis / np.linalg.norm(axis)
    rel = points - axis_point
    c, s = np.cos(angles)[:, None], np.sin(angles)[:, None]
    return axis_point + rel * c + np.cross(k, rel) * s + np.outer(rel @ k, k) * (1 - c)


# ---------------------------------------------------------------------------
# Real files
# ---------------------------------------------------------------------------


@pytest.mark.parametrize("path", FILES, ids=os.path.basename)
def test_every_surface_in_the_real_files_decodes_exactly(path):
    """Decode every surface; its NURBS reproduces its exact points, and the maps invert."""
    iges = _read(path)
    size = _size(path)
    failures: Counter = Counter()
    surfaces = [de for de, e in iges.entries.items() if e.entity_type in SURFACE_TYPES]
    projected = set(surfaces[:: max(1, len(surfaces) // 40)])
    for de in surfaces:
        entry = iges.entries[de]
        try:
            sdef = decode_surface(iges, de)
        except IgesError:
            failures[entry.entity_type] += 1
            continue
        assert sdef.de == de and sdef.entity_type == entry.entity_type
        uv, box = _grid(sdef.bounds, box=size)
        surface, uv_map = sdef.to_nurbs(box)
        st = uv_map(uv)
        np.testing.assert_allclose(uv_map.inverse(st), uv, atol=1e-12 * max(1.0, np.abs(uv).max()))
        xyz = sdef.points(uv)
        np.testing.assert_allclose(surface_points(surface, st[:, 0], st[:, 1]), xyz, atol=1e-11 * size)
        if de in projected:
            back = sdef.points(sdef.analytic_parameters(xyz))
            np.testing.assert_allclose(back, xyz, atol=1e-8 * size)
    assert failures == Counter()


def _curve_on_surface_pairs(iges: IgesFile):
    """(surface DE, parameter-space curve DE, model-space curve DE) of 142s and 508 loops."""
    for de, entry in iges.entries.items():
        p = iges.parameters[de]
        if entry.entity_type == 142 and p[2] and p[3]:
            yield p[1], p[2], p[3]
        if entry.entity_type == 510:
            for loop in p[3 : 3 + p[1]]:
                q = iges.parameters[loop]
                k = 1
                for _ in range(q[0]):
                    edge_list, index, count = q[k + 1], q[k + 2], q[k + 4]
                    curves = [q[k + 6 + 2 * j] for j in range(count)]
                    k += 5 + 2 * count
                    if curves and curves[0]:
                        yield p[0], curves[0], iges.parameters[edge_list][1 + 5 * (index - 1)]


def _box_around(uv: np.ndarray, bounds) -> list[float]:
    """The parameter box of points, widened where it is flat, kept inside finite bounds."""
    box = []
    for axis in range(2):
        lo, hi = float(uv[:, axis].min()), float(uv[:, axis].max())
        b_hi = bounds[2 * axis + 1]
        step = 1e-6 * max(1.0, abs(lo), abs(hi))
        if hi - lo < step:
            hi, lo = (hi + step, lo) if hi + step <= b_hi else (hi, lo - step)
        box += [lo, hi]
    return box


WITH_PARAMETER_CURVES = [
    f for f in FILES
    if any(key in f for key in ("bracket", "aube", "hammer", "impeller", "example_45", "rectangle_in_channel"))
]


@pytest.mark.parametrize("path", WITH_PARAMETER_CURVES, ids=os.path.basename)
def test_parameter_space_curves_land_on_model_space_curves(path):
    """The exporters' parametrization conventions, entity by entity (142 BPTR vs CPTR, 508 vs 504)."""
    iges = _read(path)
    size = _size(path)
    worst: dict[int, float] = defaultdict(float)
    pairs = list(_curve_on_surface_pairs(iges))
    by_surface_type = defaultdict(list)
    for pair in pairs:
        by_surface_type[iges.entries[pair[0]].entity_type].append(pair)
    # at most 60 pairs per surface type, spread over the file
    chosen = [q for group in by_surface_type.values() for q in group[:: max(1, len(group) // 60)]]
    for surf_de, bptr, cptr in chosen:
        sdef = decode_surface(iges, surf_de)
        uv = np.vstack([curve_points(c, np.linspace(*c.domain, 5)) for c in decode_curve(iges, bptr, parametric=True)])
        analytic = sdef.from_iges_parameters(uv)
        surface, uv_map = sdef.to_nurbs(_box_around(analytic, sdef.bounds))
        st = uv_map(analytic)
        xyz = surface_points(surface, st[:, 0], st[:, 1])
        model = decode_curve(iges, cptr)
        dist = np.min([closest_point_on_curve(c, xyz)[2] for c in model], axis=0)
        worst[sdef.entity_type] = max(worst[sdef.entity_type], float(dist.max()) / size)
    assert worst, "no curve pairs found"
    # the files write parameter curves to 7-10 significant digits
    assert max(worst.values()) <= 1e-5, dict(worst)
    if "rectangle_in_channel" in path:
        assert set(worst) == {190, 192} and max(worst.values()) <= 1e-12, dict(worst)
    if "impeller" in path:
        assert set(worst) == {120, 128}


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


def _occt_distance(path: str, de: int, points_mm: np.ndarray) -> np.ndarray:
    from OCP.BRep import BRep_Tool
    from OCP.GeomAPI import GeomAPI_ProjectPointOnSurf
    from OCP.gp import gp_Pnt
    from OCP.TopAbs import TopAbs_FACE
    from OCP.TopExp import TopExp_Explorer
    from OCP.TopoDS import TopoDS

    reader = _occt_reader(path)
    assert reader.TransferOne((de + 1) // 2), f"Open CASCADE did not transfer DE {de}"
    explorer = TopExp_Explorer(reader.Shape(reader.NbShapes()), TopAbs_FACE)
    surface = BRep_Tool.Surface_s(TopoDS.Face(explorer.Current()))
    out = []
    for p in points_mm:
        proj = GeomAPI_ProjectPointOnSurf(gp_Pnt(*map(float, p)), surface)
        out.append(proj.LowerDistance() if proj.NbPoints() else np.inf)
    return np.array(out)


@pytest.mark.skipif(not HAVE_OCCT, reason="Open CASCADE (cadquery-ocp) is not installed")
@pytest.mark.parametrize("path", FILES, ids=os.path.basename)
def test_surfaces_lie_on_open_cascade_surfaces(path):
    """Up to 6 surfaces of each type per file: grid points on Open CASCADE's surface."""
    iges = _read(path)
    factor = iges.units[1]
    size = _size(path)
    by_type: dict[int, list[int]] = defaultdict(list)
    for de, e in iges.entries.items():
        if e.entity_type in SURFACE_TYPES:
            by_type[e.entity_type].append(de)
    worst = {}
    for etype, des in by_type.items():
        for de in des[:: max(1, len(des) // 6)][:6]:
            sdef = decode_surface(iges, de)
            uv, _ = _grid(sdef.bounds, n=5, box=0.5 * size)
            dist = _occt_distance(path, de, sdef.points(uv) * factor) / factor
            worst[etype] = max(worst.get(etype, 0.0), float(dist.max()) / size)
    assert max(worst.values()) <= 1e-7, worst


# ---------------------------------------------------------------------------
# Hand-built entities
# ---------------------------------------------------------------------------


def _frame_entities(loc, axis, ref):
    return {
        1: (116, (*loc, 0)),
        3: (123, tuple(axis)),
        5: (123, tuple(ref)),
    }


def test_plane_surface_190_form1_and_form0():
    loc, normal, ref = np.array([1.0, 2.0, 3.0]), np.array([0.0, 0.0, 2.0]), np.array([1.0, 1.0, 0.5])
    iges = make_iges({**_frame_entities(loc, normal, ref), 7: (190, (1, 3, 5), 1), 9: (190, (1, 3), 0)})
    plane = decode_surface(iges, 7)
    uv = np.array([[0.5, -2.0], [3.0, 1.0]])
    r = np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    n_x_r = np.cross([0.0, 0.0, 1.0], r)
    np.testing.assert_allclose(plane.from_iges_parameters(uv), uv)
    np.testing.assert_allclose(plane.points(uv), loc + uv[:, :1] * r + uv[:, 1:] * n_x_r, atol=1e-14)
    assert plane.bounds == (-np.inf, np.inf, -np.inf, np.inf)
    with pytest.raises(GeometryError, match="unbounded"):
        plane.to_nurbs()
    unparametrized = decode_surface(iges, 9)
    with pytest.raises(GeometryError, match="not parametrized"):
        unparametrized.from_iges_parameters(uv)
    np.testing.assert_allclose((unparametrized.points(uv) - loc) @ [0, 0, 1], 0.0, atol=1e-14)


def test_plane_108_bounded_exposes_its_boundary():
    iges = make_iges({
        1: (100, (5.0, 0.0, 0.0, 2.0, 0.0, 2.0, 0.0)),  # full circle of radius 2 in z = 5
        3: (108, (0.0, 0.0, 1.0, 5.0, 1, 0.0, 0.0, 0.0, 1.0), 1),
        5: (108, (1.0, 1.0, 0.0, 3.0, 0, 0.0, 0.0, 0.0, 1.0), 0),
    })
    bounded = decode_surface(iges, 3)
    assert bounded.boundary == 1
    b = bounded.bounds
    # the box of the circle's control points covers the circle in the plane's axes
    assert b[1] - b[0] >= 4 - 1e-12 and b[3] - b[2] >= 4 - 1e-12
    surface, uv_map = bounded.to_nurbs()
    st = uv_map(np.array([[b[0], b[2]], [b[1], b[3]]]))
    np.testing.assert_allclose(surface_points(surface, st[:, 0], st[:, 1])[:, 2], 5.0)
    unbounded = decode_surface(iges, 5)
    assert unbounded.boundary == 0
    pts = unbounded.points(np.array([[0.0, 0.0], [7.0, -3.0]]))
    np.testing.assert_allclose(pts @ [1.0, 1.0, 0.0], 3.0)
    with pytest.raises(GeometryError, match="not parametrized"):
        unbounded.from_iges_parameters(np.zeros((1, 2)))


def test_cylinder_192_uses_degrees_and_the_axis_height():
    loc, axis, ref = np.array([1.0, 0.0, 0.0]), np.array([0.0, 0.0, 3.0]), np.array([0.0, 1.0, 0.0])
    iges = make_iges({**_frame_entities(loc, axis, ref), 7: (192, (1, 3, 2.5, 5), 1)})
    cyl = decode_surface(iges, 7)
    iges_uv = np.array([[0.0, 0.0], [90.0, 1.0], [270.0, -2.0]])
    analytic = cyl.from_iges_parameters(iges_uv)
    np.testing.assert_allclose(analytic, [[0, 0], [0.5 * np.pi, 1.0], [1.5 * np.pi, -2.0]])
    # X = ref = +y, Y = Z x X = -x
    np.testing.assert_allclose(cyl.points(analytic), [[1, 2.5, 0], [-1.5, 0, 1], [3.5, 0, -2]], atol=1e-14)
    assert cyl.period_u == pytest.approx(TWO_PI) and cyl.period_v is None


def test_cone_sphere_torus_parametrizations():
    loc, axis, ref = np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0])
    iges = make_iges({
        **_frame_entities(loc, axis, ref),
        7: (194, (1, 3, 2.0, 30.0, 5), 1),
        9: (196, (1, 3.0, 3, 5), 1),
        11: (198, (1, 3, 5.0, 1.0, 5), 1),
    })
    cone = decode_surface(iges, 7)
    # IGES v runs along the ruling: height v cos(30 deg), radius 2 + v sin(30 deg)
    p = cone.points(cone.from_iges_parameters(np.array([[90.0, 2.0]])))[0]
    np.testing.assert_allclose(p, [0.0, 2.0 + 2.0 * 0.5, 2.0 * np.cos(np.pi / 6)], atol=1e-14)
    assert cone.bounds[2] == pytest.approx(-2.0 / np.tan(np.pi / 6))
    sphere = decode_surface(iges, 9)
    p = sphere.points(sphere.from_iges_parameters(np.array([[90.0, 30.0]])))[0]
    np.testing.assert_allclose(p, 3.0 * np.array([0.0, np.cos(np.pi / 6), 0.5]), atol=1e-14)
    torus = decode_surface(iges, 11)
    # Open CASCADE's reading: IGES u the minor angle, v = 360 - the major angle (degrees)
    p = torus.points(torus.from_iges_parameters(np.array([[90.0, 270.0]])))[0]
    np.testing.assert_allclose(p, [0.0, 5.0, 1.0], atol=1e-14)
    assert torus.period_u == pytest.approx(TWO_PI) and torus.period_v == pytest.approx(TWO_PI)
    for sdef in (cone, sphere, torus):
        uv, box = _grid((0.1, 5.0, -0.5, 1.2))
        surface, uv_map = sdef.to_nurbs(box)
        st = uv_map(uv)
        np.testing.assert_allclose(surface_points(surface, st[:, 0], st[:, 1]), sdef.points(uv), atol=1e-13)
        back = sdef.analytic_parameters(sdef.points(uv))
        np.testing.assert_allclose(back[:, 0], uv[:, 0], atol=1e-12)
        turns = (back[:, 1] - uv[:, 1]) / TWO_PI if sdef.period_v else back[:, 1] - uv[:, 1]
        np.testing.assert_allclose(turns, np.round(turns), atol=1e-12)


def test_surface_transform_and_form0_reference():
    shift = np.array([10.0, 0.0, 0.0])
    m = (0.0, -1.0, 0.0, shift[0], 1.0, 0.0, 0.0, shift[1], 0.0, 0.0, 1.0, shift[2])  # 90 degrees about z
    iges = make_iges({
        **_frame_entities(np.zeros(3), [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]),
        7: (124, m),
        9: (192, (1, 3, 1.0, 5), 1, 7),
        11: (192, (1, 3, 1.0), 0),
    })
    cyl = decode_surface(iges, 9)
    np.testing.assert_allclose(cyl.points(np.array([[0.0, 2.0]])), [[10.0, 1.0, 2.0]], atol=1e-14)
    np.testing.assert_allclose(cyl.analytic_parameters(np.array([[9.0, 0.0, -1.0]])), [[0.5 * np.pi, -1.0]], atol=1e-14)
    with pytest.raises(GeometryError, match="form 0"):
        decode_surface(iges, 11).from_iges_parameters(np.zeros((1, 2)))


def _geomdl_surface(pu, pv, ku, kv, ctrl, weights):
    s = NURBS.Surface(normalize_kv=False)
    s.degree_u, s.degree_v = pu, pv
    w = weights[..., None]
    s.set_ctrlpts(np.concatenate([ctrl * w, w], axis=-1).reshape(-1, 4).tolist(), *weights.shape)
    s.knotvector_u, s.knotvector_v = list(ku), list(kv)
    return s


def test_bspline_surface_128_layout_range_and_geomdl():
    rng = np.random.default_rng(7)
    k1, k2, m1, m2 = 3, 4, 2, 3
    ku = np.array([0, 0, 0, 0.4, 1, 1, 1], float)
    kv = np.array([0, 0, 0, 0, 0.5, 2, 2, 2, 2], float)
    weights = rng.uniform(0.5, 1.5, (k1 + 1, k2 + 1))
    ctrl = rng.normal(size=(k1 + 1, k2 + 1, 3))
    # IGES order: the first (u) index runs fastest
    flat_w = weights.T.ravel()
    flat_p = ctrl.transpose(1, 0, 2).reshape(-1)
    params = (k1, k2, m1, m2, 0, 0, 0, 0, 0, *ku, *kv, *flat_w, *flat_p, 0.1, 0.9, 0.2, 1.8)
    iges = make_iges({1: (128, params)})
    sdef = decode_surface(iges, 1)
    assert sdef.bounds == (0.1, 0.9, 0.2, 1.8)
    ref = _geomdl_surface(m1, m2, ku, kv, ctrl, weights)
    uv, _ = _grid(sdef.bounds, n=5)
    expect = np.array([ref.evaluate_single((float(u), float(v))) for u, v in uv])
    np.testing.assert_allclose(sdef.points(uv), expect, atol=1e-12)
    np.testing.assert_allclose(sdef.from_iges_parameters(uv), uv)
    np.testing.assert_allclose(sdef.analytic_parameters(expect), uv, atol=1e-8)
    with pytest.raises(GeometryError, match="exceed"):
        sdef.to_nurbs((0.0, 1.5, 0.0, 1.0))


def test_surface_of_revolution_120_line_and_arc_generatrices():
    iges = make_iges({
        1: (110, (0.0, 0.0, 0.0, 0.0, 0.0, 2.0)),  # axis: +z through the origin
        3: (110, (1.0, 0.0, 0.0, 2.0, 0.0, 1.0)),  # generatrix line: a cone frustum
        5: (120, (1, 3, 0.25, 1.5 * np.pi)),
        7: (124, (1.0, 0, 0, 0, 0, 0, -1.0, 0, 0, 1.0, 0, 0)),  # x-y plane to x-z plane
        9: (100, (0.0, 0.0, 0.0, 0.0, -3.0, 0.0, 3.0), 0, 7),  # half circle of radius 3 in x-z
        11: (120, (1, 9, 0.0, TWO_PI)),
    })
    cone = decode_surface(iges, 5)
    tt = np.array([[0.0, 0.25], [0.5, 1.0], [1.0, 1.5 * np.pi]])
    analytic = cone.from_iges_parameters(tt)
    base = np.array([1.0, 0.0, 0.0]) + tt[:, :1] * [1.0, 0.0, 1.0]
    expect = _rodrigues(base, np.zeros(3), np.array([0.0, 0.0, 1.0]), tt[:, 1])
    np.testing.assert_allclose(cone.points(analytic), expect, atol=1e-14)
    assert cone.period_v == pytest.approx(TWO_PI)
    surface, uv_map = cone.to_nurbs()
    st = uv_map(analytic)
    np.testing.assert_allclose(surface_points(surface, st[:, 0], st[:, 1]), expect, atol=1e-14)

    sphere = decode_surface(iges, 11)
    # the IGES parameter of the arc is its angle: -90 to 90 degrees from the definition x axis
    t = np.array([[-0.5 * np.pi, 0.0], [0.0, 1.0], [0.25 * np.pi, 4.0], [0.5 * np.pi, 6.0]])
    pts = sphere.points(sphere.from_iges_parameters(t))
    gen = np.column_stack([3 * np.cos(t[:, 0]), np.zeros(4), 3 * np.sin(t[:, 0])])
    np.testing.assert_allclose(pts, _rodrigues(gen, np.zeros(3), np.array([0.0, 0.0, 1.0]), t[:, 1]), atol=1e-14)
    uv, box = _grid(sphere.bounds)
    np.testing.assert_allclose(np.linalg.norm(sphere.points(uv), axis=1), 3.0, rtol=1e-14)


def test_surface_of_revolution_inverse_in_closed_form_matches_the_closest_point_search():
    """The closed-form inverse of a 120 (angle about the axis, then the closest generatrix point
    in the meridian half-plane) against the Newton search on the natural NURBS and, on the
    sphere, the radial projection."""
    iges = make_iges({
        1: (110, (0.0, 0.0, 0.0, 0.0, 0.0, 2.0)),  # axis: +z through the origin
        3: (110, (1.0, 0.0, 0.0, 2.0, 0.0, 1.0)),  # a cone frustum ...
        5: (120, (1, 3, 0.25, 1.5 * np.pi)),  # ... over part of a turn
        7: (124, (1.0, 0, 0, 0, 0, 0, -1.0, 0, 0, 1.0, 0, 0)),  # x-y plane to x-z plane
        9: (100, (0.0, 0.0, 0.0, 0.0, -3.0, 0.0, 3.0), 0, 7),  # half circle of radius 3 in x-z
        11: (120, (1, 9, 0.0, TWO_PI)),  # a sphere
        13: (126, (3, 2, 1, 0, 1, 0, 0, 0, 0, 0.5, 1, 1, 1, 1, 1, 1, 1,
                   1.0, 0, 0, 2.0, 0, 0.5, 1.5, 0, 1.5, 2.5, 0, 2.0, 0, 1, 0, 1, 0)),  # quadratic in x-z
        15: (120, (1, 13, 0.0, TWO_PI)),
        17: (110, (1.0, 0.0, 0.0, 1.0, 1.0, 1.0)),  # a skew line: a hyperboloid of one sheet
        19: (120, (1, 17, 0.0, np.pi)),
    })
    rng = np.random.default_rng(7)
    for de in (5, 11, 15, 19):
        sdef = decode_surface(iges, de)
        assert (sdef._meridian is None) == (de == 19)
        s0, s1, a0, a1 = sdef.bounds
        analytic = np.column_stack([rng.uniform(s0, s1, 200), rng.uniform(a0, a1, 200)])
        surface, uv_map = sdef.to_nurbs()
        on = sdef.points(analytic)
        st = uv_map(analytic)
        ders = surface_derivatives(surface, st[:, 0], st[:, 1], 1)
        normal = np.cross(ders[:, 1, 0], ders[:, 0, 1])
        normal /= np.linalg.norm(normal, axis=1, keepdims=True)
        pts = on + rng.uniform(-0.05, 0.05, (200, 1)) * normal
        found = sdef.analytic_parameters(pts)
        search = uv_map.inverse(closest_point_on_surface(surface, pts)[0])
        np.testing.assert_allclose(found, search, atol=1e-8)
        np.testing.assert_allclose(found, analytic, atol=1e-8)
        if de == 11:
            np.testing.assert_allclose(sdef.points(found), 3.0 * pts / np.linalg.norm(pts, axis=1, keepdims=True), atol=1e-12)


def test_tabulated_cylinder_122_normalized_parameters():
    iges = make_iges({
        1: (100, (1.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0)),  # quarter circle radius 2 at z = 1
        3: (122, (1, 2.0, 0.0, 4.0)),  # generatrix from (2, 0, 1) to (2, 0, 4)
    })
    tab = decode_surface(iges, 3)
    uv = np.array([[0.0, 0.0], [0.5, 0.5], [1.0, 1.0], [0.25, 0.1]])
    angle = 0.5 * np.pi * uv[:, 0]
    expect = np.column_stack([2 * np.cos(angle), 2 * np.sin(angle), 1 + 3 * uv[:, 1]])
    analytic = tab.from_iges_parameters(uv)
    np.testing.assert_allclose(tab.points(analytic), expect, atol=1e-14)
    surface, uv_map = tab.to_nurbs()
    st = uv_map(analytic)
    np.testing.assert_allclose(surface_points(surface, st[:, 0], st[:, 1]), expect, atol=1e-14)
    np.testing.assert_allclose(tab.analytic_parameters(expect), analytic, atol=1e-9)


def test_ruled_surface_118_forms_and_direction_flag():
    iges = make_iges({
        1: (110, (0.0, 0.0, 0.0, 2.0, 0.0, 0.0)),
        3: (110, (0.0, 1.0, 1.0, 4.0, 1.0, 1.0)),
        5: (118, (1, 3, 0, 0), 1),
        7: (118, (1, 3, 1, 0), 1),
        9: (100, (0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0)),  # quarter circles of radii 1 and 2
        11: (100, (3.0, 0.0, 0.0, 2.0, 0.0, 0.0, 2.0)),
        13: (118, (9, 11, 0, 1), 0),
        15: (126, (2, 2, 0, 0, 1, 0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 0, 0, 0, 0.1, 0, 0, 1, 0, 0, 0, 1)),
        17: (118, (1, 15, 0, 0), 0),
    })
    uv = np.array([[0.0, 0.0], [0.25, 0.5], [1.0, 1.0]])
    straight = decode_surface(iges, 5)
    a = np.array([0.0, 0.0, 0.0]) + uv[:, :1] * [2.0, 0.0, 0.0]
    b = np.array([0.0, 1.0, 1.0]) + uv[:, :1] * [4.0, 0.0, 0.0]
    np.testing.assert_allclose(straight.points(straight.from_iges_parameters(uv)), (1 - uv[:, 1:]) * a + uv[:, 1:] * b, atol=1e-14)
    flipped = decode_surface(iges, 7)
    b_rev = np.array([4.0, 1.0, 1.0]) - uv[:, :1] * [4.0, 0.0, 0.0]
    np.testing.assert_allclose(flipped.points(flipped.from_iges_parameters(uv)), (1 - uv[:, 1:]) * a + uv[:, 1:] * b_rev, atol=1e-14)
    # form 0, equal relative arc length: on two concentric quarter circles, equal angles
    arcs = decode_surface(iges, 13)
    ang = 0.5 * np.pi * uv[:, :1]
    ring = np.column_stack([np.cos(ang), np.sin(ang), np.zeros(3)])
    expect = (1 - uv[:, 1:]) * ring + uv[:, 1:] * (2 * ring + [0.0, 0.0, 3.0])
    np.testing.assert_allclose(arcs.points(arcs.from_iges_parameters(uv)), expect, atol=1e-9)
    # a line against an unevenly parametrized spline: no exact NURBS correspondence
    with pytest.raises(SurfaceNotSupported):
        decode_surface(iges, 17)


def test_unsupported_surface_type_names_the_entity():
    iges = make_iges({1: (114, (1, 2, 3)), 3: (192, (5, 7, -1.0), 0), 5: (116, (0.0, 0.0, 0.0, 0)), 7: (123, (0.0, 0.0, 1.0))})
    with pytest.raises(SurfaceNotSupported) as info:
        decode_surface(iges, 1)
    assert info.value.entity == 1
    with pytest.raises(IgesError, match="radius"):
        decode_surface(iges, 3)


def test_closed_b_splines_compared_together_as_each_alone():
    """Edges of several B-spline definitions evaluated in one call close the same directions."""
    from scanplan.cad.surface_defs import BSplineSurfaceDef
    from scanplan.cad.trim_domains import _closed_periods, _closed_periods_many
    from scanplan.geometry.conversion import cylinder_patch

    def definition(de, sweep):
        s = cylinder_patch(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0]), 2.0, (0.0, sweep), (0.0, 3.0))
        return BSplineSurfaceDef(de, 128, np.eye(4), surface=s, natural_bounds=s.domain)

    sdefs = [definition(1, TWO_PI), definition(2, 1.5), definition(3, TWO_PI)]
    together = _closed_periods_many(sdefs)
    alone = [_closed_periods(s) for s in sdefs]
    assert [getattr(s, "closed_axes", ()) for s in together] == [getattr(s, "closed_axes", ()) for s in alone] == [(0,), (), (0,)]
    assert [(s.period_u, s.period_v) for s in together] == [(s.period_u, s.period_v) for s in alone]
