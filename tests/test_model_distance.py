"""Point-to-CAD distances against a brute-force dense reference and analytic truth.

The reference distance of a point to a trimmed face is found without Newton's
method: the face's parameter rectangle is sampled on a grid (kept where the
trim test says inside) and its trim polylines, mapped on the surface, are
sampled densely; the best sample is then refined by repeatedly re-sampling a
shrinking window around it, on the grid and along the boundary.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from analytic_faces import FakeMesh, grid_mesh, z_plane_face
from scanplan.cad.part import load_part
from scanplan.geometry.nurbs import surface_normals, surface_points
from scanplan.mesh import tessellate_faces
from scanplan.model_distance import model_index, project_points


class BruteFace:
    """Dense-sampling reference for the distance to one trimmed face."""

    def __init__(self, face, n: int = 160, per_segment: int = 24) -> None:
        self.face = face
        u0, u1, v0, v1 = face.surface.domain
        self.box = np.array([u0, u1, v0, v1])
        self.cell = np.array([(u1 - u0) / n, (v1 - v0) / n])
        u, v = np.meshgrid(np.linspace(u0, u1, n + 1), np.linspace(v0, v1, n + 1), indexing="ij")
        uv = np.column_stack([u.ravel(), v.ravel()])
        uv = uv[face.domain.contains(uv)]
        self.uv, self.xyz = uv, surface_points(face.surface, uv[:, 0], uv[:, 1])
        self.a = np.vstack([loop for loop in face.domain.loops])
        self.b = np.vstack([np.roll(loop, -1, axis=0) for loop in face.domain.loops])
        t = np.linspace(0, 1, per_segment + 1)
        q = self.a[:, None] + t[None, :, None] * (self.b - self.a)[:, None]
        self.bt = t
        self.bxyz = surface_points(face.surface, q[..., 0].ravel(), q[..., 1].ravel()).reshape(len(self.a), -1, 3)

    def coarse(self, p: np.ndarray) -> float:
        return min(np.linalg.norm(self.xyz - p, axis=1).min(), np.linalg.norm(self.bxyz - p, axis=2).min())

    def distance(self, p: np.ndarray, levels: int = 9) -> float:
        s = self.face.surface
        best = np.inf
        if self.uv.shape[0]:
            k = int(np.argmin(np.linalg.norm(self.xyz - p, axis=1)))
            centre, half = self.uv[k], 2.0 * self.cell
            for _ in range(levels):
                g = np.linspace(-1, 1, 21)
                uu, vv = np.meshgrid(centre[0] + g * half[0], centre[1] + g * half[1], indexing="ij")
                uv = np.column_stack([uu.ravel(), vv.ravel()])
                uv = uv[(uv[:, 0] >= self.box[0]) & (uv[:, 0] <= self.box[1]) & (uv[:, 1] >= self.box[2]) & (uv[:, 1] <= self.box[3])]
                uv = uv[self.face.domain.contains(uv)]
                if uv.shape[0] == 0:
                    break
                d = np.linalg.norm(surface_points(s, uv[:, 0], uv[:, 1]) - p, axis=1)
                centre = uv[np.argmin(d)]
                best = min(best, d.min())
                half = half / 5.0
        # along the boundary: the best segment and its neighbours, shrinking windows in t
        d = np.linalg.norm(self.bxyz - p, axis=2)
        seg, j = np.unravel_index(np.argmin(d), d.shape)
        n_seg = len(self.a)
        for cand in {int(seg), (int(seg) - 1) % n_seg, (int(seg) + 1) % n_seg}:
            centre, half = (self.bt[j] if cand == seg else (1.0 if cand == (seg - 1) % n_seg else 0.0)), 1.0 / 12
            a, b = self.a[cand], self.b[cand]
            for _ in range(levels + 2):
                t = np.clip(centre + np.linspace(-1, 1, 41) * half, 0, 1)
                q = a + t[:, None] * (b - a)
                dd = np.linalg.norm(surface_points(s, q[:, 0], q[:, 1]) - p, axis=1)
                centre = t[np.argmin(dd)]
                best = min(best, dd.min())
                half /= 8.0
        return float(best)


def brute_part_distance(brutes, p: np.ndarray) -> float:
    coarse = np.array([b.coarse(p) for b in brutes])
    near = np.flatnonzero(coarse <= coarse.min() + 3.0)
    return min(brutes[k].distance(p) for k in near)


@pytest.fixture(scope="module")
def hood():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part("data/parts/freeform_hood.igs")
    return part


def near_boundary_points(face, rng, n, spread):
    """Points near a face's trim loops: boundary points moved by up to ``spread`` mm in any direction."""
    a = np.vstack(face.domain.loops)
    b = np.vstack([np.roll(loop, -1, axis=0) for loop in face.domain.loops])
    k = rng.integers(0, len(a), n)
    uv = a[k] + rng.uniform(0, 1, (n, 1)) * (b[k] - a[k])
    base = surface_points(face.surface, uv[:, 0], uv[:, 1])
    return base + rng.normal(size=(n, 3)) * spread / np.sqrt(3)


def interior_points(face, rng, n, spread):
    u0, u1, v0, v1 = face.domain.bounds
    uv = np.column_stack([rng.uniform(u0, u1, 4 * n), rng.uniform(v0, v1, 4 * n)])
    uv = uv[face.domain.contains(uv)][:n]
    base = surface_points(face.surface, uv[:, 0], uv[:, 1])
    normal = surface_normals(face.surface, uv[:, 0], uv[:, 1])
    return base + normal * rng.uniform(-spread, spread, (len(uv), 1))


def test_single_trimmed_face_matches_brute_force(hood):
    """The hood's doubly curved top with a hole and a cut-out, alone: trims decide."""
    face = max(hood.faces, key=lambda f: len(np.vstack(f.domain.loops)))
    mesh = tessellate_faces([(face.id, face.surface, face.domain)], 1.0)
    index = model_index([face], mesh)
    rng = np.random.default_rng(5)
    pts = np.vstack([near_boundary_points(face, rng, 45, 3.0), interior_points(face, rng, 15, 2.0)])
    proj = project_points(index, pts)
    brute = BruteFace(face)
    ref = np.array([brute.distance(p) for p in pts])
    np.testing.assert_allclose(proj.distance_mm, ref, atol=1e-4)
    assert np.count_nonzero(proj.on_boundary) >= 15  # many of them are beyond the trims
    # the reported nearest points are on the face and at the reported distance
    np.testing.assert_allclose(np.linalg.norm(proj.closest_mm - pts, axis=1), proj.distance_mm, atol=1e-9)
    np.testing.assert_allclose(surface_points(face.surface, proj.uv[:, 0], proj.uv[:, 1]), proj.closest_mm, atol=1e-9)


def test_part_distances_near_edges_match_brute_force(hood):
    """Points near the edges where the hood's faces meet: the nearer face wins."""
    mesh = hood.tessellate(2.0)
    index = model_index(hood.faces, mesh)
    rng = np.random.default_rng(8)
    chosen = [hood.faces[k] for k in rng.choice(len(hood.faces), 6, replace=False)]
    pts = np.vstack([near_boundary_points(f, rng, 7, 2.0) for f in chosen])
    proj = project_points(index, pts)
    brutes = [BruteFace(f, n=120, per_segment=12) for f in hood.faces]
    ref = np.array([brute_part_distance(brutes, p) for p in pts])
    np.testing.assert_allclose(proj.distance_mm, ref, atol=1e-4)
    assert len(set(proj.face_id.tolist())) >= 4


def merged_mesh(*meshes):
    """One PartMesh-like mesh of several hand-built ones."""
    import trimesh

    verts, tris, offset = [], [], 0
    for m in meshes:
        verts.append(np.asarray(m.mesh.vertices))
        tris.append(np.asarray(m.mesh.faces) + offset)
        offset += len(m.mesh.vertices)
    mesh = trimesh.Trimesh(np.vstack(verts), np.vstack(tris), process=False)
    return FakeMesh(mesh, np.concatenate([m.face_ids for m in meshes]), np.concatenate([m.triangle_uv for m in meshes]))


def test_a_densely_sampled_face_close_by_does_not_hide_the_nearest_face():
    """A 4 mm tab 1 mm above a 200 mm plate: the tab's fine mesh gives it samples 0.1 mm apart, the
    plate's coarse one several mm apart, so under the tab a point's nearest samples all lie on the tab.
    The distance to the part is still the distance to the plate, ``z`` (analytic)."""
    plate = z_plane_face(1, size=(200.0, 100.0), z=0.0, origin=(-100.0, -50.0))
    tab = z_plane_face(2, size=(4.0, 4.0), z=1.0, origin=(-2.0, -2.0))
    index = model_index([plate, tab], merged_mesh(grid_mesh([plate], (4, 2)), grid_mesh([tab], (40, 40))),
                        spacing_mm=10.0)
    rng = np.random.default_rng(3)
    n = 200
    below = np.column_stack([rng.uniform(-1.5, 1.5, (n, 2)), rng.uniform(0.01, 0.45, n)])
    above = np.column_stack([rng.uniform(-1.5, 1.5, (n, 2)), rng.uniform(1.01, 1.5, n)])
    # the premise: every point's 8 nearest samples are on the tab
    _, near = index.tree().query(below, k=8)
    assert np.all(index.face_index[near] == 1)
    proj = project_points(index, np.vstack([below, above]))
    np.testing.assert_allclose(proj.distance_mm, np.concatenate([below[:, 2], above[:, 2] - 1.0]), atol=1e-9)
    np.testing.assert_array_equal(proj.face_id, np.repeat([1, 2], n))
    np.testing.assert_allclose(proj.closest_mm[:n], below * [1, 1, 0], atol=1e-9)
    # every point of a face lies within its covering radius of one of its samples (both faces are flat)
    for f, face in enumerate((plate, tab)):
        u, v = rng.uniform(0, 1, (2, 4000))
        dist, _ = index.tree().query(surface_points(face.surface, u, v), k=1)
        own = np.array([np.min(np.linalg.norm(index.points_mm[index.face_index == f] - p, axis=1))
                        for p in surface_points(face.surface, u[:300], v[:300])])
        assert own.max() <= index.cover_mm[f] + 1e-12
        assert dist.max() <= index.cover_mm.max() + 1e-12


def test_points_on_the_bracket_are_no_farther_than_their_offset():
    """Points of the bracket's trimmed faces moved off them by at most 0.01 mm along the normal lie at
    most that far from the part (the face point is on the part). Kept are the hard ones, whose nearest
    model sample is on another face: small fillets sampled far more densely than the walls beside them."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part("data/parts/bracket.iges")
    index = model_index(part.faces, part.tessellate(1e-3 * part.diagonal_mm))
    rng = np.random.default_rng(2)
    pts, offset, own = [], [], []
    for face in part.faces:
        uv, q = face.sample(8000, seed=1)
        t = rng.uniform(-0.01, 0.01, len(q))
        pts.append(q + surface_normals(face.surface, uv[:, 0], uv[:, 1]) * t[:, None])
        offset.append(np.abs(t))
        own.append(np.full(len(q), face.id))
    pts, offset, own = np.vstack(pts), np.concatenate(offset), np.concatenate(own)
    _, near = index.tree().query(pts, k=1)
    hard = index.face_ids[index.face_index[near]] != own
    assert np.count_nonzero(hard) > 5000
    proj = project_points(index, pts[hard])
    assert np.all(proj.distance_mm <= offset[hard] + 1e-9)
    # most are nearest to their own face, at their offset (the others are at edges, nearer a neighbour)
    mine = proj.face_id == own[hard]
    assert np.mean(mine) > 0.95
    np.testing.assert_allclose(proj.distance_mm[mine], offset[hard][mine], atol=1e-9)


@pytest.mark.parametrize("k", [1, 8, 64])
def test_distances_to_a_plane_for_any_number_of_seeds(k):
    """Over a plane the distance is |z| (analytic), with one seed or with so many that no face can
    have been missed (the completeness search then has nothing to do)."""
    plate = z_plane_face(1, size=(100.0, 100.0), z=0.0, origin=(0.0, 0.0))
    index = model_index([plate], grid_mesh([plate], (10, 10)), spacing_mm=1.0)
    rng = np.random.default_rng(k)
    pts = np.column_stack([rng.uniform(5, 95, (300, 2)), rng.uniform(-0.5, 0.5, 300)])
    proj = project_points(index, pts, k=k)
    np.testing.assert_allclose(proj.distance_mm, np.abs(pts[:, 2]), atol=1e-9)
    np.testing.assert_allclose(proj.closest_mm, pts * [1, 1, 0], atol=1e-9)
