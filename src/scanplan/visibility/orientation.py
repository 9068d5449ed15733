"""Which side of a face is outside, where the file does not say.

A B-rep solid (IGES 186/514/510) orients its faces, and the loader turns them so
that ``S_u x S_v`` points out of the material. A set of trimmed surfaces (144, 143)
carries no such information: each face's normal points wherever its surface's
parametrization happens to put it (most of the impeller's faces point into the
material). The planner puts the sensor on the normal's side, so such a face
would be planned from inside the part.

The test looks at how open each side of the face is. From points on the face's
triangles (area-weighted, seeded), just off the surface on either side, rays as
long as the part are cast over a hemisphere (the normal and eight directions 45
degrees from it) through the part's tessellation. Inside a solid every ray meets
the boundary again; outside, most rays leave. A face is turned when the rays on
its normal's side are blocked clearly more often (by ``margin``) than those on the
other side; where both sides are alike (a sheet open on both sides) it is left as
the file gives it.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import PlanningError
from scanplan.frames import tilted_directions
from scanplan.visibility.scene import Scene
from scanplan.visibility.sightlines import sightlines

__all__ = ["inward_faces", "orient_outward", "ORIENTED_ENTITY_TYPES"]

#: Face entities whose orientation the file states (B-rep faces).
ORIENTED_ENTITY_TYPES = (510,)

_TILT = np.radians(45.0)


def _blocked_share(rays, points: np.ndarray, normals: np.ndarray, step: float, length: float) -> float:
    """Share of hemisphere rays around ``normals`` from just off ``points`` that meet the part."""
    directions = tilted_directions(normals, _TILT)
    start = points + step * normals
    dirs = np.vstack(directions)
    starts = np.tile(start, (len(directions), 1))
    return float(rays.blocked(starts, starts + length * dirs).mean())


def inward_faces(part, scene: Scene, *, samples: int = 64, margin: float = 0.2, seed: int = 1) -> tuple[int, ...]:
    """Ids of the faces whose normals point into the material (module docstring).

    Parameters
    ----------
    part : scanplan.cad.part.Part
    scene : Scene
        The part's tessellation (its triangles wound as the faces' normals), with
        no declared objects: a table under the part would close the bottom side.
    samples : int
        Points per face.
    margin : float
        Least excess of the blocked share on the normal's side over the other side.
    seed : int

    Returns
    -------
    tuple of int
        Face ids, in the part's order; faces of :data:`ORIENTED_ENTITY_TYPES` are never listed.
    """
    if scene.objects:
        raise PlanningError("inward_faces: expected the part's own scene, without declared objects")
    if isinstance(samples, bool) or not isinstance(samples, int) or samples < 1:
        raise PlanningError(f"inward_faces: samples: expected an integer >= 1, got {samples!r}")
    tris = scene.vertices[scene.faces]
    cross = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    area = np.linalg.norm(cross, axis=1)
    rays = sightlines(scene, "embree")
    step = 4.0 * scene.exclude_tol_mm
    length = max(float(scene.extent_mm), 10.0 * step)
    rng = np.random.default_rng(seed)
    out = []
    for face in part.faces:
        if face.entity_type in ORIENTED_ENTITY_TYPES:
            continue
        sel = np.flatnonzero((scene.face_ids == face.id) & (area > 0))
        if sel.size == 0:
            continue
        pick = rng.choice(sel, size=min(samples, sel.size), replace=False, p=area[sel] / area[sel].sum())
        points = tris[pick].mean(axis=1)
        normals = cross[pick] / area[pick, None]
        along = _blocked_share(rays, points, normals, step, length)
        against = _blocked_share(rays, points, -normals, step, length)
        if along > against + margin:
            out.append(face.id)
    return tuple(out)


def orient_outward(part, scene: Scene, **kwargs):
    """The part with its inward faces turned round (:func:`inward_faces`).

    Returns
    -------
    part : scanplan.cad.part.Part
    turned : tuple of int
        Ids of the faces turned.
    """
    turned = inward_faces(part, scene, **kwargs)
    return (part.turned(turned) if turned else part), turned
