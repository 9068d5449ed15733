"""Accuracy estimate: laser lines on exact surfaces, best variance per sample point.

Truth: analytic ray-plane and ray-cylinder intersections, the paper's variance
formulas, and a blocker whose shadow is known. The tessellations here are
built in the test from a uv grid (the PartMesh interface: mesh, face_ids,
triangle_uv), coarse on purpose so that the exact refinement is visible.
"""

from __future__ import annotations


import numpy as np
import pytest

import problems as pr
from scanplan.accuracy import best_accuracy, laser_rays, measure_line, ray_newton, refine_ray_hits
from scanplan.frames import euler_zyz
from scanplan.geometry.nurbs import NurbsSurface, surface_points
from scanplan.geometry.tangents import surface_tangents
from scanplan.geometry.trim import TrimmedDomain
from scanplan.sensor import load_sensor

from analytic_faces import FakeFace, grid_mesh, z_plane_face


def cylinder_face(face_id=2, radius=80.0, length=100.0):
    """A quarter of a cylinder of axis y (x = R sin, z = R cos over [-45, 45] degrees), exact rational."""
    h = np.radians(45.0)
    w1 = np.cos(h)
    pts = [(-radius * np.sin(h), radius * np.cos(h)), (0.0, radius / np.cos(h)), (radius * np.sin(h), radius * np.cos(h))]
    ctrl = np.array([[[x, y, z] for y in (-length / 2, length / 2)] for x, z in pts])
    weights = np.array([[1.0, 1.0], [w1, w1], [1.0, 1.0]])
    surf = NurbsSurface(2, 1, [0, 0, 0, 1, 1, 1], [0, 0, 1, 1], ctrl, weights)
    return FakeFace(face_id, surf, TrimmedDomain(np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]])))


def down_pose(x=0.0, y=0.0, h=200.0, psi=0.0):
    """Above (x, y) at height h looking down; psi turns the laser line about the beam."""
    from scanplan.frames import rotation_zyz

    return np.array([x, y, h, *euler_zyz(rotation_zyz(0.0, 180.0, psi)), 16.0])


@pytest.fixture(scope="module")
def nrcc():
    return load_sensor("nrcc")


def test_laser_rays_span_the_fan(nrcc):
    origin, dirs, omega = laser_rays(nrcc, down_pose(), 5)
    np.testing.assert_allclose(omega, [-8, -4, 0, 4, 8])
    np.testing.assert_allclose(np.linalg.norm(dirs, axis=1), 1.0)
    np.testing.assert_allclose(np.degrees(np.arccos(-dirs[:, 2])), np.abs(omega), atol=1e-12)
    assert laser_rays(nrcc, down_pose()[:6])[1].shape == (512, 3)


def test_plane_line_matches_the_analytic_geometry(nrcc):
    face = z_plane_face()
    pm = grid_mesh([face])
    h = 190.0
    line = measure_line(nrcc, down_pose(5.0, 3.0, h), pm, [face])
    assert line.points_mm.shape[0] == 512 and np.all(line.exact)
    w = np.radians(line.sweep_deg)
    np.testing.assert_allclose(line.points_mm[:, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(line.d_mm, h / np.cos(w), rtol=1e-12)
    np.testing.assert_allclose(np.abs(line.alpha_deg), np.abs(line.sweep_deg), atol=1e-9)
    np.testing.assert_allclose(line.beta_deg, 0.0, atol=1e-9)
    np.testing.assert_allclose(line.variance_mm2, pr.var_total(line.d_mm, line.alpha_deg, 0.0), rtol=1e-12)
    np.testing.assert_allclose(line.normals, np.tile([0, 0, 1.0], (512, 1)), atol=1e-12)
    assert np.all(line.in_range)


def test_cylinder_hits_are_on_the_exact_surface(nrcc):
    radius = 80.0
    face = cylinder_face(radius=radius)
    pm = grid_mesh([face], n=(4, 2))  # coarse: chords far from the arc
    pose = down_pose(0.0, 10.0, radius + 185.0, psi=90.0)  # laser line across the axis (sweep along x)
    line = measure_line(nrcc, pose, pm, [face])
    assert np.all(line.exact) and line.points_mm.shape[0] == 512
    p = line.points_mm
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 2]), radius, atol=1e-8)
    # analytic first intersection of each ray with the cylinder x^2 + z^2 = R^2
    origin, dirs, _ = laser_rays(nrcc, pose)
    o, d = origin[[0, 2]], dirs[:, [0, 2]]
    a = np.sum(d * d, axis=1)
    b = 2 * d @ o
    c = o @ o - radius**2
    t = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
    np.testing.assert_allclose(line.d_mm, t, atol=1e-8)
    # incidence: the angle between the ray and the radial normal, all of it in the laser plane
    radial = np.column_stack([p[:, 0], np.zeros(len(p)), p[:, 2]]) / radius
    inc = np.degrees(np.arccos(-np.sum(radial * dirs, axis=1)))
    np.testing.assert_allclose(np.abs(line.alpha_deg), inc, atol=1e-7)
    np.testing.assert_allclose(line.beta_deg, 0.0, atol=1e-7)
    # the mesh alone would have been visibly off
    mesh_hits = pm.mesh.ray.intersects_location(np.tile(origin, (512, 1)), dirs, multiple_hits=False)[0]
    assert np.max(np.abs(np.hypot(mesh_hits[:, 0], mesh_hits[:, 2]) - radius)) > 0.1


def test_refinement_converges_from_poor_seeds():
    face = cylinder_face()
    rng = np.random.default_rng(0)
    origins = np.column_stack([rng.uniform(-30, 30, 50), rng.uniform(-40, 40, 50), np.full(50, 300.0)])
    dirs = np.tile([0, 0, -1.0], (50, 1))
    uv0 = np.full((50, 2), 0.5)
    uv, t, ok = refine_ray_hits(face.surface, origins, dirs, np.full(50, 200.0), uv0)
    assert np.all(ok)
    hit = origins + t[:, None] * dirs
    np.testing.assert_allclose(hit[:, 2], np.sqrt(80.0**2 - origins[:, 0] ** 2), atol=1e-8)
    np.testing.assert_allclose(surface_points(face.surface, uv[:, 0], uv[:, 1]), hit, atol=1e-8)


def test_ray_newton_returns_the_tangents_at_its_solution_and_stops_on_singular_rays():
    face = cylinder_face()
    rng = np.random.default_rng(4)
    origins = np.column_stack([rng.uniform(-30, 30, 40), rng.uniform(-40, 40, 40), np.full(40, 300.0)])
    dirs = np.tile([0, 0, -1.0], (40, 1))
    origins[-1], dirs[-1] = [0.0, 0.0, 300.0], [0.0, 1.0, 0.0]  # along the generators: a singular system
    u, v, t, ok, tan = ray_newton(face.surface, origins.T.copy(), dirs.T.copy(), np.full(40, 200.0),
                                  np.full(40, 0.5), np.full(40, 0.5))
    assert np.all(ok[:-1]) and not ok[-1]
    hit = origins[:-1] + t[:-1, None] * dirs[:-1]
    np.testing.assert_allclose(hit[:, 2], np.sqrt(80.0**2 - origins[:-1, 0] ** 2), atol=1e-8)
    ref = surface_tangents(face.surface, u[:-1], v[:-1])
    np.testing.assert_allclose(tan[:, :, :-1], ref[1:], rtol=0, atol=1e-12 * np.abs(ref[1:]).max())
    assert np.all(np.isnan(tan[:, :, -1]))
    uv, t2, ok2 = refine_ray_hits(face.surface, origins, dirs, np.full(40, 200.0), np.full((40, 2), 0.5))
    np.testing.assert_array_equal(ok2, ok)
    np.testing.assert_allclose(uv[:-1], np.column_stack([u, v])[:-1], rtol=0, atol=1e-14)


def _affine_patch_surface(rng, bump_mm=0.0):
    """A plane patch of degree (2, 3), non-uniform knots, control points o + a xi_i + b eta_j (Greville)."""
    ku = np.array([0, 0, 0, 0.3, 0.45, 1, 1, 1.0]) * 2.0 - 1.0
    kv = np.array([0, 0, 0, 0, 0.6, 1, 1, 1, 1.0]) * 3.0
    xi = np.convolve(ku, np.ones(2) / 2, mode="valid")[1:-1]
    eta = np.convolve(kv, np.ones(3) / 3, mode="valid")[1:-1]
    o, a, b = rng.uniform(-20, 20, 3), rng.uniform(20, 40, 3), rng.uniform(-30, 30, 3)
    ctrl = o + xi[:, None, None] * a + eta[None, :, None] * b
    ctrl[2, 2] += bump_mm * np.cross(a, b) / np.linalg.norm(np.cross(a, b))
    return NurbsSurface(2, 3, ku, kv, ctrl, np.full(ctrl.shape[:2], 2.5)), (o, a, b)


def test_ray_newton_solves_affine_patches_in_closed_form_and_others_by_iterating():
    from geomdl_reference import gd_surface_points

    rng = np.random.default_rng(11)
    surf, (o, a, b) = _affine_patch_surface(rng)
    np.testing.assert_allclose(surf.affine_map, np.stack([o, a, b]), rtol=0, atol=1e-12 * 100)
    # rays towards random points of the plane, some outside the parameter rectangle
    m = 300
    uv = np.column_stack([rng.uniform(-1.4, 1.4, m), rng.uniform(-0.5, 3.5, m)])
    target = o + uv[:, :1] * a + uv[:, 1:] * b
    origin = target + rng.uniform(150, 250, (m, 1)) * np.cross(a, b) / np.linalg.norm(np.cross(a, b))
    origin += rng.normal(scale=40.0, size=origin.shape)
    d = (target - origin) / np.linalg.norm(target - origin, axis=1, keepdims=True)
    exact = np.array([np.linalg.solve(np.column_stack([a, b, -d[i]]), origin[i] - o) for i in range(m)])
    inside = (np.abs(uv[:, 0]) <= 1.0) & (uv[:, 1] >= 0.0) & (uv[:, 1] <= 3.0)
    assert inside.sum() > 100 and (~inside).sum() > 50
    u, v, t, ok, tan = ray_newton(surf, origin.T.copy(), d.T.copy(), np.full(m, 200.0), np.zeros(m), np.ones(m))
    np.testing.assert_array_equal(ok, inside)
    np.testing.assert_allclose(np.column_stack([u, v, t])[ok], exact[ok], rtol=0, atol=1e-10)
    np.testing.assert_allclose(gd_surface_points(surf, u[ok], v[ok]), origin[ok] + t[ok, None] * d[ok], atol=1e-9)
    np.testing.assert_allclose(tan[0][:, ok], np.repeat(a[:, None], ok.sum(), 1), rtol=0, atol=1e-12 * 40)
    np.testing.assert_allclose(tan[1][:, ok], np.repeat(b[:, None], ok.sum(), 1), rtol=0, atol=1e-12 * 40)
    # a control point 1e-6 mm off the plane: not affine, solved by Newton's method, within the tolerance
    bumped, _ = _affine_patch_surface(np.random.default_rng(11), bump_mm=1e-6)
    assert bumped.affine_map is None
    u2, v2, t2, ok2, _ = ray_newton(bumped, origin.T.copy(), d.T.copy(), np.full(m, 200.0), np.zeros(m), np.ones(m))
    assert ok2[inside & (np.abs(uv[:, 0]) < 0.95) & (uv[:, 1] > 0.05) & (uv[:, 1] < 2.95)].all()
    hit = origin[ok2] + t2[ok2, None] * d[ok2]
    assert np.linalg.norm(gd_surface_points(bumped, u2[ok2], v2[ok2]) - hit, axis=1).max() < 1e-9
    assert np.abs(t2[ok2] - exact[ok2, 2]).max() < 1e-5  # the bump moves the surface by under 1e-6 mm


def test_other_faces_occlude_and_are_reported(nrcc):
    base = z_plane_face(1)
    lid = z_plane_face(7, size=(20.0, 100.0), z=60.0, origin=(-10.0, -50.0))  # a strip above x in [-10, 10]
    pm = grid_mesh([base, lid])
    line = measure_line(nrcc, down_pose(0.0, 0.0, 200.0, psi=90.0), pm, [base, lid])
    on_lid = line.face_ids == 7
    assert np.any(on_lid) and np.any(~on_lid)
    np.testing.assert_allclose(np.abs(line.points_mm[on_lid, 0]).max(), 10.0, atol=0.5)
    assert np.all(np.abs(line.points_mm[~on_lid, 0]) > 10.0 * 200.0 / 140.0 - 1e-6)  # the lid's shadow
    base_only = line.on_face(1)
    assert np.all(base_only.face_ids == 1) and base_only.points_mm.shape[0] == np.count_nonzero(~on_lid)
    assert measure_line(nrcc, down_pose(0.0, 0.0, 200.0, psi=90.0), pm, [base, lid], face_id=1).points_mm.shape == base_only.points_mm.shape


def test_best_accuracy_over_viewpoints(nrcc):
    x = np.linspace(-30, 30, 61)
    pts = np.column_stack([np.zeros_like(x), x, np.zeros_like(x)])
    pts = np.vstack([pts, [[40.0, 0.0, 0.0]]])  # a point in no laser plane
    nrm = np.tile([0, 0, 1.0], (pts.shape[0], 1))
    poses = np.array([down_pose(0.0, 0.0, 185.0), down_pose(0.0, 0.0, 230.0), down_pose(0.0, 12.0, 200.0)])
    rel = pts[None, :-1, 1] - poses[:, 1][:, None]
    d = np.hypot(poses[:, 2][:, None], rel)
    ang = np.degrees(np.arctan2(np.abs(rel), poses[:, 2][:, None]))
    in_fan = ang <= 8.0
    truth = np.where(in_fan, pr.var_total(d, ang, 0.0), np.inf)
    best = best_accuracy(nrcc, poses, pts, nrm, plane_tol_mm=0.5)
    np.testing.assert_allclose(best.variance_mm2[:-1], truth.min(axis=0), rtol=1e-10)
    np.testing.assert_array_equal(best.viewpoint[:-1], np.where(np.isfinite(truth.min(axis=0)), truth.argmin(axis=0), -1))
    assert best.viewpoint[-1] == -1 and np.isinf(best.variance_mm2[-1]) and best.n_views[-1] == 0
    assert np.all(best.n_views[:-1] == in_fan.sum(axis=0))


def test_best_accuracy_respects_occlusion(nrcc):
    base = z_plane_face(1)
    lid = z_plane_face(7, size=(100.0, 20.0), z=60.0, origin=(-50.0, -10.0))  # over y in [-10, 10]
    pm = grid_mesh([base, lid])
    y = np.linspace(-25, 25, 51)
    pts = np.column_stack([np.zeros_like(y), y, np.zeros_like(y)])
    nrm = np.tile([0, 0, 1.0], (51, 1))
    pose = down_pose(0.0, 0.0, 200.0)  # laser line along y
    free = best_accuracy(nrcc, pose[None], pts, nrm)
    blocked = best_accuracy(nrcc, pose[None], pts, nrm, part_mesh=pm)
    shadow = np.abs(y) < 10.0 * 200.0 / 140.0
    assert np.all(free.covered)
    np.testing.assert_array_equal(blocked.covered, ~shadow)


@pytest.fixture(scope="module")
def hood():
    import scanplan
    from pathlib import Path

    part = scanplan.load_part(Path(__file__).resolve().parents[1] / "data" / "parts" / "freeform_hood.igs")
    return part, part.tessellate(0.1)


def test_a_line_on_a_real_freeform_face_lies_on_its_nurbs(nrcc, hood):
    from scanplan.frames import frame_from_axes
    from scanplan.geometry.nurbs import surface_derivatives, surface_normals
    from scanplan.geometry.projection import closest_point_on_surface

    part, pm = hood
    face = max(part.faces, key=lambda f: f.area_mm2)
    u0, u1, v0, v1 = face.domain.bounds
    uv = np.array([0.5 * (u0 + u1)]), np.array([0.5 * (v0 + v1)])
    ders = surface_derivatives(face.surface, *uv, 1)[0]
    p0, su = ders[0, 0], ders[1, 0]
    n0 = surface_normals(face.surface, *uv)[0]
    best = None
    for side in (1.0, -1.0):  # the side the face is seen from
        frame = frame_from_axes(-side * n0, su)
        pose = np.array([*(p0 + 200.0 * side * n0), *euler_zyz(frame), 16.0])
        line = measure_line(nrcc, pose, pm, part.faces, face_id=face.id)
        if best is None or line.points_mm.shape[0] > best[1].points_mm.shape[0]:
            best = (pose, line)
    pose, line = best
    assert line.points_mm.shape[0] > 200 and np.all(line.exact)
    # on the exact surface: an independent projection finds them at zero distance
    _, foot, dist = closest_point_on_surface(face.surface, line.points_mm, line.uv)
    assert np.max(dist) < 1e-6
    # on their rays, at the reported range
    origin, dirs, _ = laser_rays(nrcc, pose)
    rel = line.points_mm - origin
    np.testing.assert_allclose(np.linalg.norm(rel, axis=1), line.d_mm, rtol=1e-12)
    np.testing.assert_allclose(rel / line.d_mm[:, None], dirs[line.ray_index], atol=1e-9)
    # normals are the surface's, facing the sensor, and the mesh alone is off by up to its tolerance
    nrm = surface_normals(face.surface, line.uv[:, 0], line.uv[:, 1])
    np.testing.assert_allclose(np.abs(np.sum(nrm * line.normals, axis=1)), 1.0, atol=1e-12)
    assert np.all(np.sum(line.normals * dirs[line.ray_index], axis=1) < 0)
    mesh_hits = pm.mesh.ray.intersects_location(origin[None].repeat(len(dirs), 0), dirs, multiple_hits=False)
    raw = dict(zip(mesh_hits[1].tolist(), mesh_hits[0]))
    gap = np.array([np.linalg.norm(raw[r] - p) for r, p in zip(line.ray_index, line.points_mm) if r in raw])
    assert gap.size > 200 and gap.max() < 0.3 and gap.max() > 1e-4
