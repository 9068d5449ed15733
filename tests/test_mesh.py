"""Tests of the tessellation of trimmed faces and of the welded part mesh.

Truth: analytic distances to cylinders, spheres and tori, geomdl as a second
NURBS evaluator, closest points on the exact surface, edge-use counts, and
Embree rays (through trimesh, never its numpy fallback) into a closed solid.
"""

from __future__ import annotations

import os
import time

import numpy as np
import pytest
import trimesh
from geomdl import BSpline

from scanplan.errors import GeometryError
from scanplan.geometry import conversion
from scanplan.geometry.nurbs import NurbsSurface, surface_normals, surface_points
from scanplan.geometry.projection import closest_point_on_surface
from scanplan.geometry.trim import TrimmedDomain
from scanplan.mesh import FaceMesh, PartMesh, tessellate_face, tessellate_faces

S2 = np.sqrt(0.5)


def circle(center, radius, n, clockwise=False):
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    if clockwise:
        t = -t
    return np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)])


def quarter_cylinder(radius=20.0, height=50.0):
    """Exact rational quarter cylinder about z: u the quarter circle, v the height."""
    arc = np.array([[radius, 0.0], [radius, radius], [0.0, radius]])
    ctrl = np.zeros((3, 2, 3))
    ctrl[:, :, :2] = arc[:, None, :]
    ctrl[:, 1, 2] = height
    weights = np.array([[1.0, 1.0], [S2, S2], [1.0, 1.0]])
    return NurbsSurface(2, 1, [0, 0, 0, 1, 1, 1], [0, 0, 1, 1], ctrl, weights)


def freeform(seed=1, n=6):
    """A random bicubic B-spline patch over 100 x 80 mm with +-10 mm bumps."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(0, 100, n), np.linspace(0, 80, n), indexing="ij")
    ctrl = np.stack([x, y, rng.uniform(-10, 10, (n, n))], axis=-1)
    knots = np.concatenate([[0.0] * 4, np.linspace(0, 1, n - 2)[1:-1], [1.0] * 4])
    return NurbsSurface(3, 3, knots, knots, ctrl, np.ones((n, n)))


def random_points(fm: FaceMesh, per_triangle: int, seed: int = 0):
    """Random barycentric points of every triangle: (uv, linear xyz)."""
    rng = np.random.default_rng(seed)
    bary = rng.dirichlet([1.0, 1.0, 1.0], size=(fm.triangles.shape[0], per_triangle))
    uv = np.einsum("tkj,tjd->tkd", bary, fm.uv[fm.triangles]).reshape(-1, 2)
    xyz = np.einsum("tkj,tjd->tkd", bary, fm.vertices[fm.triangles]).reshape(-1, 3)
    return uv, xyz


def open_edges(triangles):
    a = triangles.ravel()
    b = np.roll(triangles, -1, axis=1).ravel()
    e = np.column_stack([np.minimum(a, b), np.maximum(a, b)])
    edges, counts = np.unique(e, axis=0, return_counts=True)
    return edges, counts


# ---------------------------------------------------------------- single faces


def analytic_distance(kind, xyz):
    if kind == "cylinder":
        return np.abs(np.hypot(xyz[:, 0], xyz[:, 1]) - 20.0)
    if kind == "sphere":
        return np.abs(np.linalg.norm(xyz, axis=1) - 30.0)
    if kind == "torus":
        rho = np.hypot(xyz[:, 0], xyz[:, 1])
        return np.abs(np.hypot(rho - 40.0, xyz[:, 2]) - 10.0)
    raise ValueError(kind)


def analytic_face(kind):
    if kind == "cylinder":
        s = quarter_cylinder()
    elif kind == "sphere":
        s = conversion.sphere_patch([0, 0, 0], 30.0, [0, 0, 1], [1, 0, 0], (0, np.pi / 2), (0, np.pi / 2))
    else:
        s = conversion.torus_patch([0, 0, 0], [0, 0, 1], [1, 0, 0], 40.0, 10.0, (0, np.pi), (-np.pi / 2, np.pi))
    return s, TrimmedDomain.rectangle(*s.domain)


@pytest.mark.parametrize("kind", ["cylinder", "sphere", "torus"])
@pytest.mark.parametrize("tol", [0.1, 0.01])
def test_chordal_deviation_analytic(kind, tol):
    """Every point of every triangle is within the tolerance of the exact shape."""
    s, dom = analytic_face(kind)
    fm = tessellate_face(s, dom, tol)
    assert analytic_distance(kind, fm.vertices).max() < 1e-9
    uv, xyz = random_points(fm, 64)
    assert analytic_distance(kind, xyz).max() <= tol
    # the same along the parameter map (a stricter measure)
    assert np.linalg.norm(surface_points(s, uv[:, 0], uv[:, 1]) - xyz, axis=1).max() <= tol


def test_freeform_against_geomdl_and_closest_points():
    s = freeform()
    tol = 0.05
    fm = tessellate_face(s, TrimmedDomain.rectangle(0, 1, 0, 1), tol)
    # vertices are S(uv) by an independent evaluator
    ref = BSpline.Surface()
    ref.degree_u, ref.degree_v = 3, 3
    ref.ctrlpts2d = s.control_points.tolist()
    ref.knotvector_u, ref.knotvector_v = s.knots_u.tolist(), s.knots_v.tolist()
    pick = np.random.default_rng(2).choice(fm.vertices.shape[0], 300, replace=False)
    expected = np.array(ref.evaluate_list(fm.uv[pick].tolist()))
    np.testing.assert_allclose(fm.vertices[pick], expected, atol=1e-9)
    # geometric distance from random triangle points to the exact surface
    uv, xyz = random_points(fm, 4, seed=3)
    sub = np.random.default_rng(4).choice(xyz.shape[0], 3000, replace=False)
    _, _, dist = closest_point_on_surface(s, xyz[sub], uv[sub])
    assert dist.max() <= tol
    assert np.linalg.norm(surface_points(s, uv[:, 0], uv[:, 1]) - xyz, axis=1).max() <= tol


@pytest.mark.parametrize("kind,agree", [("cylinder", 0.9), ("freeform", 0.9), ("sphere", 0.0)])
def test_normals_follow_surface_normal(kind, agree):
    """Triangle normals point along S_u x S_v (near the sphere's pole only in sign: slivers)."""
    s = {"cylinder": quarter_cylinder, "freeform": freeform, "sphere": lambda: analytic_face("sphere")[0]}[kind]()
    fm = tessellate_face(s, TrimmedDomain.rectangle(*s.domain), 0.05)
    centroid_uv = fm.uv[fm.triangles].mean(axis=1)
    n = surface_normals(s, centroid_uv[:, 0], centroid_uv[:, 1])
    p = fm.vertices[fm.triangles]
    area = 0.5 * np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1)
    # triangles with two corners on a pole (sphere) have no normal
    collapsed = area < 1e-12
    on_pole = np.linalg.norm(p - np.array([0, 0, 30.0]), axis=2) < 1e-9
    assert np.all(on_pole[collapsed].sum(axis=1) >= 2)
    ok = np.all(np.isfinite(n), axis=1) & ~collapsed
    assert np.einsum("ij,ij->i", fm.normals[ok], n[ok]).min() > agree


def plate_with_holes():
    """A 60 x 40 mm plane with two circular holes (polylines of 48 and 200 vertices)."""
    s = conversion.plane_patch([0, 0, 5], [1, 0, 0], [0, 1, 0], (0, 60), (0, 40))
    holes = (circle((15, 20), 8, 48), circle((42, 18), 10, 200))
    return s, TrimmedDomain(np.array([[0, 0], [60, 0], [60, 40], [0, 40]]), holes, 8 * (1 - np.cos(np.pi / 48)))


def test_trims_respected_and_boundary_is_the_polylines():
    s, dom = plate_with_holes()
    fm = tessellate_face(s, dom, 0.01)
    centroids = fm.uv[fm.triangles].mean(axis=1)
    assert dom.contains(centroids).all()
    # no triangle across a hole: the triangle areas add up to the shoelace area
    p = fm.uv[fm.triangles]
    e1, e2 = p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]
    area = 0.5 * (e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
    assert np.all(area > 0)
    truth = 60 * 40 - 0.5 * 48 * 64 * np.sin(2 * np.pi / 48) - 0.5 * 200 * 100 * np.sin(2 * np.pi / 200)
    assert area.sum() == pytest.approx(truth, rel=1e-12)
    # mesh boundary = the given boundary edges = the trim polylines
    edges, counts = open_edges(fm.triangles)
    given = np.sort(fm.boundary, axis=1)
    assert {tuple(e) for e in edges[counts == 1]} == {tuple(e) for e in given}
    ends = fm.uv[fm.boundary]
    for center, radius, n in (((15, 20), 8, 48), ((42, 18), 10, 200)):
        near = np.linalg.norm(ends.mean(axis=1) - center, axis=1) < radius + 1
        # both ends of such an edge within one polygon side: on the polygon, inside the circle
        r = np.linalg.norm(ends[near] - center, axis=2)
        assert r.max() <= radius + 1e-9
        assert r.min() >= radius * np.cos(np.pi / n) - 1e-9
    total = np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1).sum()
    perimeter = 200 + 48 * 2 * 8 * np.sin(np.pi / 48) + 200 * 2 * 10 * np.sin(np.pi / 200)
    assert total == pytest.approx(perimeter, rel=1e-12)


def test_freeform_timing_at_0_01_mm():
    s = freeform()
    start = time.perf_counter()
    fm = tessellate_face(s, TrimmedDomain.rectangle(0, 1, 0, 1), 0.01)
    elapsed = time.perf_counter() - start
    print(f"\nbicubic freeform 100 x 80 mm at 0.01 mm: {fm.triangles.shape[0]} triangles in {elapsed:.2f} s")
    uv, xyz = random_points(fm, 8)
    assert np.linalg.norm(surface_points(s, uv[:, 0], uv[:, 1]) - xyz, axis=1).max() <= 0.01


def test_invalid_inputs():
    s, dom = plate_with_holes()
    with pytest.raises(GeometryError, match="tolerance_mm"):
        tessellate_face(s, dom, 0.0)
    with pytest.raises(GeometryError, match="NurbsSurface"):
        tessellate_face("plane", dom, 0.1)
    with pytest.raises(GeometryError, match="at least one"):
        tessellate_faces([], 0.1)
    with pytest.raises(GeometryError, match="unique"):
        tessellate_faces([(1, s, dom), (1, s, dom)], 0.1)


# ---------------------------------------------------------------- a closed solid

L, R, DEPTH, C = 40.0, 8.0, 15.0, (20.0, 20.0)


def bored_cube(n_hole=48, n_disk=40):
    """A 40 mm cube with a blind bore: 5 plane faces, the top with a hole, the bore and its bottom."""
    e = np.eye(3)
    square = TrimmedDomain.rectangle(0, L, 0, L)
    sag = lambda n: R * (1 - np.cos(np.pi / n))  # noqa: E731
    top = TrimmedDomain(np.array([[0, 0], [L, 0], [L, L], [0, L]]), (circle(C, R, n_hole),), sag(n_hole))
    bore = conversion.cylinder_patch([C[0], C[1], L - DEPTH], [0, 0, 1], [1, 0, 0], R, (0, 2 * np.pi), (0, DEPTH))
    bottom = TrimmedDomain(circle(C, R, n_disk), (), sag(n_disk))
    return [
        (10, conversion.plane_patch([0, 0, 0], e[1], e[0], (0, L), (0, L)), square),
        (11, conversion.plane_patch([0, 0, 0], e[0], e[2], (0, L), (0, L)), square),
        (12, conversion.plane_patch([0, L, 0], e[2], e[0], (0, L), (0, L)), square),
        (13, conversion.plane_patch([0, 0, 0], e[2], e[1], (0, L), (0, L)), square),
        (14, conversion.plane_patch([L, 0, 0], e[1], e[2], (0, L), (0, L)), square),
        (15, conversion.plane_patch([0, 0, L], e[0], e[1], (0, L), (0, L)), top),
        (16, bore, TrimmedDomain.rectangle(*bore.domain)),
        (17, conversion.plane_patch([0, 0, L - DEPTH], e[0], e[1], (0, L), (0, L)), bottom),
    ]


def interior_points(n, seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform(0.2, L - 0.2, (3 * n, 3))
    in_bore = (np.hypot(p[:, 0] - C[0], p[:, 1] - C[1]) < R + 0.2) & (p[:, 2] > L - DEPTH - 0.2)
    return p[~in_bore][:n]


def rays_through(mesh: trimesh.Trimesh, targets: np.ndarray, seed: int) -> int:
    """Rays from a sphere around the solid aimed at interior targets that hit nothing before them."""
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    assert trimesh.ray.has_embree, "embreex is required: the numpy ray fallback is unusable"
    caster = RayMeshIntersector(mesh)
    rng = np.random.default_rng(seed)
    out = rng.normal(size=targets.shape)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    origins = np.array([L / 2] * 3) + 1.5 * L * out
    direction = targets - origins
    reach = np.linalg.norm(direction, axis=1)
    direction /= reach[:, None]
    loc, ray, _ = caster.intersects_location(origins, direction, multiple_hits=False)
    first = np.full(targets.shape[0], np.inf)
    first[ray] = np.einsum("ij,ij->i", loc - origins[ray], direction[ray])
    return int(np.count_nonzero(first >= reach))


@pytest.mark.parametrize("tol", [0.05, 0.005])
def test_closed_solid_is_watertight(tol):
    items = bored_cube()
    pm = tessellate_faces(items, tol)
    assert isinstance(pm, PartMesh)
    faces = np.asarray(pm.mesh.faces)
    edges, counts = open_edges(faces)
    assert np.all(counts == 2), f"edge use counts {np.bincount(counts)}"
    assert pm.mesh.is_watertight
    # Euler characteristic of a genus-0 closed surface
    assert pm.mesh.vertices.shape[0] - edges.shape[0] + faces.shape[0] == 2
    targets = interior_points(4000, seed=5)
    assert rays_through(pm.mesh, targets, seed=6) == 0


def test_rays_find_a_missing_face():
    """The ray check has teeth: without the bore's bottom, rays get through."""
    pm = tessellate_faces(bored_cube()[:-1], 0.05)
    assert rays_through(pm.mesh, interior_points(4000, seed=5), seed=6) > 0


def test_part_mesh_face_ids_and_uv():
    items = bored_cube()
    tol = 0.02
    pm = tessellate_faces(items, tol)
    assert pm.face_ids.shape == (pm.mesh.faces.shape[0],)
    assert set(np.unique(pm.face_ids)) == {fid for fid, _, _ in items}
    corners = np.asarray(pm.mesh.vertices)[np.asarray(pm.mesh.faces)]
    for fid, s, dom in items:
        sel = pm.face_ids == fid
        uv = pm.triangle_uv[sel].reshape(-1, 2)
        on_surface = surface_points(s, uv[:, 0], uv[:, 1])
        # welded vertices may come from the neighbouring face's trim polyline
        gap = np.linalg.norm(on_surface - corners[sel].reshape(-1, 3), axis=1)
        assert gap.max() <= 0.01 * tol + 2 * R * (1 - np.cos(np.pi / 40)) + 1e-9
        fm = pm.face_mesh(fid)
        assert fm.triangles.shape[0] == np.count_nonzero(sel)
        assert dom.contains(fm.uv[fm.triangles].mean(axis=1)).all()
    # the bore face has its seam welded: in face_mesh it opens again (two uv per seam vertex)
    bore = pm.face_mesh(16)
    assert bore.uv[:, 0].min() == pytest.approx(0.0) and bore.uv[:, 0].max() == pytest.approx(items[6][1].domain[1])
    # analytic face areas within the chordal tolerance's effect
    top = pm.face_mesh(15)
    # (welding adds the bore's vertices, on the exact circle, to the hole polygon)
    assert L * L - np.pi * R * R <= top.area_mm2 <= L * L - 0.5 * 48 * R * R * np.sin(2 * np.pi / 48) + 1e-9
    assert bore.area_mm2 == pytest.approx(2 * np.pi * R * DEPTH, rel=tol / R)
    with pytest.raises(GeometryError, match="face id"):
        pm.face_mesh(999)


def test_ply_round_trip(tmp_path):
    pm = tessellate_faces(bored_cube(), 0.05)
    path = tmp_path / "part.ply"
    pm.export_ply(path)
    assert sorted(os.listdir(tmp_path)) == ["part.ply"]
    loaded = trimesh.load(path, process=False)
    np.testing.assert_array_equal(np.asarray(loaded.vertices), np.asarray(pm.mesh.vertices))
    np.testing.assert_array_equal(np.asarray(loaded.faces), np.asarray(pm.mesh.faces))
    face_id = loaded.metadata["_ply_raw"]["face"]["data"]["face_id"]
    np.testing.assert_array_equal(np.asarray(face_id).ravel(), pm.face_ids)
    # overwriting goes through os.replace as well
    pm.export_ply(str(path))
    assert sorted(os.listdir(tmp_path)) == ["part.ply"]


def test_coarse_trim_neighbour_keeps_every_face_on_its_surface():
    """A 12-gon bore bottom (trim tolerance 0.27 mm) beside a bore tessellated to 0.005 mm.

    Several bore vertices lie within the trim tolerance of one disk vertex;
    welding them all to it would fold the bore's triangles off the cylinder.
    Truth: closest points on the exact surfaces, seeded from the triangles' uv.
    """
    tol = 0.005
    items = bored_cube()
    fid, disk, _ = items[-1]
    items[-1] = (fid, disk, TrimmedDomain(circle(C, R, 12), (), R * (1 - np.cos(np.pi / 12))))
    pm = tessellate_faces(items, tol)
    assert pm.mesh.is_watertight
    corners = np.asarray(pm.mesh.vertices)[np.asarray(pm.mesh.faces)]
    rng = np.random.default_rng(3)
    for fid, s, _ in items:
        sel = pm.face_ids == fid
        bary = rng.dirichlet([1.0, 1.0, 1.0], size=(np.count_nonzero(sel), 4))
        xyz = np.einsum("tkj,tjd->tkd", bary, corners[sel]).reshape(-1, 3)
        uv0 = np.einsum("tkj,tjd->tkd", bary, pm.triangle_uv[sel]).reshape(-1, 2)
        _, _, dist = closest_point_on_surface(s, xyz, uv0)
        assert dist.max() <= tol, f"face {fid}: {dist.max():.4f} mm off its surface"
