"""Ray casting on a tessellation: first hits and parameters of the hit points.

Truth: analytic ray-plane intersections on a tilted plane and the plane's own
affine parameterisation (the triangles' corner parameters are exact there, so
interpolated parameters are exact too); a second sheet in front of the first
checks that the nearest triangle is the one reported.
"""

from __future__ import annotations

import numpy as np
import trimesh

from scanplan.visibility.rays import (
    barycentric_uv,
    embree_directions,
    embree_origins,
    first_hits,
    first_triangles,
    intersector,
)

from analytic_faces import FakeMesh

# the plane z = 0.3 x + 10 over (x, y) in [0, 100] x [0, 50], u = x / 100, v = y / 50
SLOPE, HEIGHT = 0.3, 10.0


def plane_point(u, v):
    x, y = 100.0 * np.asarray(u), 50.0 * np.asarray(v)
    return np.stack([x, y, SLOPE * x + HEIGHT], axis=-1)


def plane_mesh(n=(5, 3), z_shift=0.0, face_id=1):
    u, v = np.meshgrid(np.linspace(0, 1, n[0] + 1), np.linspace(0, 1, n[1] + 1), indexing="ij")
    uv = np.column_stack([u.ravel(), v.ravel()])
    xyz = plane_point(uv[:, 0], uv[:, 1]) + [0.0, 0.0, z_shift]
    idx = np.arange(uv.shape[0]).reshape(u.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    tris = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    mesh = trimesh.Trimesh(xyz, tris, process=False)
    return FakeMesh(mesh, np.full(tris.shape[0], face_id), uv[tris])


def unit(v):
    v = np.asarray(v, dtype=float)
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def test_first_hits_are_the_analytic_ray_plane_intersections():
    pm = plane_mesh()
    rng = np.random.default_rng(3)
    uv = rng.uniform(0.05, 0.95, (40, 2))
    target = plane_point(uv[:, 0], uv[:, 1])
    origins = target + rng.uniform(-30, 30, (40, 3)) + [0.0, 0.0, 200.0]
    dirs = unit(target - origins)
    # two rays that miss: pointing up and passing beside the sheet
    origins = np.vstack([origins, [[50.0, 25.0, 100.0], [300.0, 25.0, 200.0]]])
    dirs = np.vstack([dirs, [[0.0, 0.0, 1.0], [0.0, 0.0, -1.0]]])

    ray, tri, loc, t = first_hits(intersector(pm), pm, origins, dirs)

    np.testing.assert_array_equal(ray, np.arange(40))
    np.testing.assert_allclose(loc, target, atol=1e-9)
    np.testing.assert_allclose(t, np.linalg.norm(target - origins[:40], axis=1), rtol=1e-12)
    # each reported triangle contains its hit point
    corners = np.asarray(pm.mesh.triangles)[tri]
    area = np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    parts = sum(
        np.linalg.norm(np.cross(corners[:, (i + 1) % 3] - loc, corners[:, (i + 2) % 3] - loc), axis=1) for i in range(3)
    )
    np.testing.assert_allclose(parts, area, rtol=1e-9)


def test_first_hits_report_the_nearer_of_two_sheets():
    back, front = plane_mesh(face_id=1), plane_mesh(n=(2, 2), z_shift=20.0, face_id=2)
    mesh = trimesh.util.concatenate([back.mesh, front.mesh])
    pm = FakeMesh(mesh, np.concatenate([back.face_ids, front.face_ids]), np.concatenate([back.triangle_uv, front.triangle_uv]))
    origins = np.array([[30.0, 20.0, 300.0], [70.0, 40.0, 300.0]])
    dirs = np.array([[0.0, 0.0, -1.0]] * 2)

    ray, tri, loc, t = first_hits(intersector(pm), pm, origins, dirs)

    np.testing.assert_array_equal(ray, [0, 1])
    np.testing.assert_array_equal(pm.face_ids[tri], [2, 2])
    np.testing.assert_allclose(loc[:, 2], SLOPE * origins[:, 0] + HEIGHT + 20.0, atol=1e-9)
    np.testing.assert_allclose(t, 300.0 - loc[:, 2], rtol=1e-12)


def test_barycentric_uv_recovers_the_affine_parameters():
    pm = plane_mesh()
    rng = np.random.default_rng(5)
    uv = rng.uniform(0.0, 1.0, (60, 2))
    pts = plane_point(uv[:, 0], uv[:, 1])
    ray, tri, loc, _ = first_hits(intersector(pm), pm, pts + [0.0, 0.0, 50.0], np.tile([0.0, 0.0, -1.0], (60, 1)))

    np.testing.assert_array_equal(ray, np.arange(60))
    np.testing.assert_allclose(barycentric_uv(pm, tri, loc), uv, atol=1e-9)
    # at a triangle's corners, the corner's own parameters
    corners = np.asarray(pm.mesh.triangles)[[0, 7, 12]]
    for k in range(3):
        got = barycentric_uv(pm, np.array([0, 7, 12]), corners[:, k])
        np.testing.assert_allclose(got, pm.triangle_uv[[0, 7, 12], k], atol=1e-12)


def test_barycentric_uv_of_a_point_off_the_triangle_stays_in_its_parameter_image():
    pm = plane_mesh()
    corners = np.asarray(pm.mesh.triangles)[3]
    outside = corners[0] + 1.5 * (corners[1] - corners[0])  # beyond corner 1 along the edge
    got = barycentric_uv(pm, np.array([3]), outside[None])
    np.testing.assert_allclose(got[0], pm.triangle_uv[3, 1], atol=1e-12)


def test_first_triangles_on_converted_rays_equal_intersects_first():
    # two sheets, rays from many origins at many angles, some missing: the same triangles as trimesh's call
    near, far = plane_mesh((9, 7), z_shift=5.0), plane_mesh((9, 7))
    both = trimesh.util.concatenate([near.mesh, far.mesh])
    pm = FakeMesh(both, np.r_[near.face_ids, far.face_ids], np.concatenate([near.triangle_uv, far.triangle_uv]))
    rng = np.random.default_rng(11)
    origins = rng.uniform([-40, -20, 150], [140, 70, 250], (3000, 3))
    dirs = unit(rng.normal([0, 0, -1], 0.4, (3000, 3)))
    caster = intersector(pm)
    expected = caster.intersects_first(origins, dirs)
    assert 0 < np.count_nonzero(expected >= 0) < expected.size
    got = first_triangles(caster, embree_origins(caster, origins), embree_directions(dirs))
    np.testing.assert_array_equal(got, expected)
