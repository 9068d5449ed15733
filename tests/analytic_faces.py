"""Faces with known geometry (exact NURBS planes and cylinders) for planner tests."""

from dataclasses import dataclass

import numpy as np
import trimesh

from scanplan.cad.part import Face
from scanplan.geometry.nurbs import NurbsSurface, surface_points
from scanplan.geometry.trim import TrimmedDomain


def plane_face(length, width, fid=1, tilt_deg=0.0, offset=(0.0, 0.0, 0.0)):
    ctrl = np.array([[[0, 0, 0], [0, width, 0]], [[length, 0, 0], [length, width, 0]]], float)
    a = np.radians(tilt_deg)
    rot = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    ctrl = ctrl @ rot.T + np.asarray(offset)
    s = NurbsSurface(1, 1, [0, 0, 1, 1], [0, 0, 1, 1], ctrl, np.ones((2, 2)))
    return Face(fid, s, TrimmedDomain.rectangle(0, 1, 0, 1), 144, 128, fid)


def cylinder_face(radius, length, fid=2):
    """Quarter cylinder about the x axis, outward normals."""
    w = np.sqrt(0.5)
    row = np.array([[0, radius, 0], [0, radius, radius], [0, 0, radius]], float)
    ctrl = np.stack([row, row + [length, 0, 0]])
    s = NurbsSurface(1, 2, [0, 0, 1, 1], [0, 0, 0, 1, 1, 1], ctrl, np.array([[1, w, 1], [1, w, 1]]))
    return Face(fid, s, TrimmedDomain.rectangle(0, 1, 0, 1), 144, 192, fid)


@dataclass(frozen=True, eq=False)
class FakeFace:
    """The face interface (id, surface, domain) without a CAD file."""

    id: int
    surface: NurbsSurface
    domain: TrimmedDomain


@dataclass(frozen=True, eq=False)
class FakeMesh:
    """The part-mesh interface (mesh, face_ids, triangle_uv) for hand-built meshes."""

    mesh: trimesh.Trimesh
    face_ids: np.ndarray
    triangle_uv: np.ndarray


def z_plane_face(face_id=1, size=(200.0, 100.0), z=0.0, origin=(-100.0, -50.0)):
    """The rectangle z = const as a degree-1 NURBS with u along x and v along y."""
    x0, y0 = origin
    ctrl = np.array([[[x0, y0, z], [x0, y0 + size[1], z]], [[x0 + size[0], y0, z], [x0 + size[0], y0 + size[1], z]]])
    surf = NurbsSurface(1, 1, [0, 0, 1, 1], [0, 0, 1, 1], ctrl, np.ones((2, 2)))
    return FakeFace(face_id, surf, TrimmedDomain.rectangle(0, 1, 0, 1))


def grid_mesh(faces, n=(8, 4)):
    """A coarse uv-grid tessellation with the PartMesh interface."""
    verts, tris, fids, tuv = [], [], [], []
    offset = 0
    for face in faces:
        u, v = np.meshgrid(np.linspace(0, 1, n[0] + 1), np.linspace(0, 1, n[1] + 1), indexing="ij")
        uv = np.column_stack([u.ravel(), v.ravel()])
        xyz = surface_points(face.surface, uv[:, 0], uv[:, 1])
        idx = np.arange(uv.shape[0]).reshape(u.shape)
        a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
        t = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
        verts.append(xyz)
        tris.append(t + offset)
        fids.append(np.full(t.shape[0], face.id))
        tuv.append(uv[t])
        offset += xyz.shape[0]
    mesh = trimesh.Trimesh(np.vstack(verts), np.vstack(tris), process=False)
    return FakeMesh(mesh, np.concatenate(fids), np.concatenate(tuv))
