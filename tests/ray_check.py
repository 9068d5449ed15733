"""Independent sight-line checks for tests: Embree through trimesh, on geometry built here.

The part is tessellated anew (at a tolerance of the test's choosing) and the
scene's boxes and cylinders are rebuilt with trimesh's own primitives, so the
checks share no code with :mod:`scanplan.visibility`.
"""

from __future__ import annotations

import numpy as np
import trimesh


def object_meshes(objects) -> list[trimesh.Trimesh]:
    """Declared scene objects as trimesh meshes (cylinders as 128-sided prisms)."""
    out = []
    for obj in objects:
        rot, center = obj.fcl_pose()
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = rot, center
        if obj.kind == "box":
            out.append(trimesh.creation.box(extents=obj.size_mm, transform=m))
        elif obj.kind == "cylinder":
            out.append(trimesh.creation.cylinder(radius=obj.radius_mm, height=obj.length_mm, sections=128, transform=m))
        else:
            out.append(trimesh.Trimesh(obj.vertices, obj.faces, process=False))
    return out


class RayCheck:
    """First hits of segments from sensors to surface points.

    Parameters
    ----------
    part : scanplan.cad.part.Part
    objects : sequence of scene objects
    tolerance_mm : float
        Chordal tolerance of this check's own tessellation.
    """

    def __init__(self, part, objects=(), tolerance_mm: float = 0.02) -> None:
        self.mesh = part.tessellate(tolerance_mm).mesh
        self.tolerance_mm = tolerance_mm
        world = trimesh.util.concatenate(
            [trimesh.Trimesh(self.mesh.vertices, self.mesh.faces, process=False)] + object_meshes(objects))
        self.rays = trimesh.ray.ray_pyembree.RayMeshIntersector(world)

    def blocked(self, sources: np.ndarray, targets: np.ndarray, beam_mm: float = 0.0) -> np.ndarray:
        """``(m,) bool``: a first hit more than ``max(0.5, 5 tol)`` mm before the target along the ray.

        With ``beam_mm``, also along the rays from four points that far from the
        source, on two lines normal to the ray (a beam of that half-width converging
        on the target)."""
        if len(sources) == 0:
            return np.zeros(0, dtype=bool)
        out = self._blocked(sources, targets)
        if beam_mm > 0:
            d = targets - sources
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            helper = np.where(np.abs(d[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
            e1 = np.cross(d, helper)
            e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
            e2 = np.cross(d, e1)
            for e in (e1, -e1, e2, -e2):
                out |= self._blocked(sources + beam_mm * e, targets)
        return out

    def _blocked(self, sources: np.ndarray, targets: np.ndarray) -> np.ndarray:
        d = targets - sources
        length = np.linalg.norm(d, axis=1)
        unit = d / length[:, None]
        loc, ray, _ = self.rays.intersects_location(sources, unit, multiple_hits=False)
        first = np.full(len(sources), np.inf)
        np.minimum.at(first, ray, np.einsum("ij,ij->i", loc - sources[ray], unit[ray]))
        return first < length - max(0.5, 5 * self.tolerance_mm)
