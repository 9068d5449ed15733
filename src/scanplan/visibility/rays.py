"""First hits of rays on a part's tessellation (Embree), located in float64.

Embree (embreex, through trimesh) finds the first triangle each ray meets in
float32; :func:`first_hits` recomputes the location on that triangle's plane in
float64, and :func:`barycentric_uv` carries a hit's barycentric coordinates to
the surface parameters stored at the triangle's corners, which seed the exact
refinement on the face's NURBS surface (``scanplan.accuracy.refine_ray_hits``).

For many rays from few origins (the fans of laser profiles),
:func:`embree_origins` and :func:`embree_directions` make once the float32
conversion that ``intersects_first`` makes on every call, and
:func:`first_triangles` queries Embree with the converted rays: the same
triangles, without converting each ray's float64 origin.

The tessellation is any object with the interface of ``scanplan.mesh.PartMesh``:
``mesh`` (a ``trimesh.Trimesh``) and ``triangle_uv`` (t, 3, 2).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from scanplan.errors import MissingDependency

__all__ = ["intersector", "first_hits", "barycentric_uv", "embree_origins", "embree_directions", "first_triangles"]


def intersector(part_mesh: Any):
    """Embree's ray intersector for the tessellation; never trimesh's pure-numpy fallback.

    Parameters
    ----------
    part_mesh : PartMesh-like
        Its ``mesh`` (a ``trimesh.Trimesh``) is the geometry the rays meet.

    Returns
    -------
    trimesh.ray.ray_pyembree.RayMeshIntersector

    Raises
    ------
    MissingDependency
        When embreex (the ``all`` extra) is not installed.
    """
    try:
        from trimesh.ray.ray_pyembree import RayMeshIntersector
    except ImportError:
        raise MissingDependency("embreex", "all", "Casting laser rays against the part") from None
    return RayMeshIntersector(part_mesh.mesh)


def embree_origins(caster: Any, origins: np.ndarray) -> np.ndarray:
    """Ray origins as :func:`first_triangles` takes them: float32, in the Embree scene's frame.

    The conversion ``intersects_first`` makes on every call (rounding to
    float32, then trimesh's shift and scale of the scene), done once, so that
    origins shared by many rays are converted once and repeated as float32.

    Parameters
    ----------
    caster : RayMeshIntersector
        From :func:`intersector`.
    origins : (n, 3) float, mm

    Returns
    -------
    (n, 3) float32
    """
    o32 = np.asarray(origins, dtype=np.float32)
    wrap = _scene_of(caster)
    if wrap is None:
        return o32
    return ((o32.astype(np.float64) - wrap.origin) * wrap.scale).astype(np.float32)


def embree_directions(directions: np.ndarray) -> np.ndarray:
    """Ray directions as :func:`first_triangles` takes them: unit float32, as ``intersects_first`` makes them.

    Parameters
    ----------
    directions : (n, 3) float

    Returns
    -------
    (n, 3) float32
    """
    from trimesh import util

    return np.asarray(util.unitize(np.asarray(directions, dtype=np.float32)), dtype=np.float32)


def first_triangles(caster: Any, origins32: np.ndarray, directions32: np.ndarray) -> np.ndarray:
    """The first triangle each ray hits, or -1: ``caster.intersects_first`` on converted rays.

    Parameters
    ----------
    caster : RayMeshIntersector
    origins32 : (n, 3) float32
        From :func:`embree_origins`.
    directions32 : (n, 3) float32
        From :func:`embree_directions`.

    Returns
    -------
    (n,) int
        The same triangles as ``caster.intersects_first`` on the rays before conversion.
    """
    wrap = _scene_of(caster)
    if wrap is None:  # not trimesh's Embree wrapper: its own call, on the float32 rays
        return np.asarray(caster.intersects_first(origins32, directions32))
    return wrap.scene.run(np.ascontiguousarray(origins32), np.ascontiguousarray(directions32))


def _scene_of(caster: Any):
    """trimesh's Embree scene wrapper (``origin``, ``scale``, ``scene.run``) behind an intersector, or None."""
    wrap = getattr(caster, "_scene", None)
    if wrap is None or not all(hasattr(wrap, name) for name in ("origin", "scale", "scene")):
        return None
    return wrap


def first_hits(caster: Any, part_mesh: Any, origins: np.ndarray, directions: np.ndarray):
    """First hits of rays on the tessellation, for the rays that hit.

    Embree finds the triangle (float32); the location and range are the exact
    (float64) intersection of the ray with that triangle's plane.

    Parameters
    ----------
    caster : RayMeshIntersector
        From :func:`intersector` on the same ``part_mesh``.
    part_mesh : PartMesh-like
    origins : (n, 3) float, mm
    directions : (n, 3) float
        Unit directions, so that the range is in mm.

    Returns
    -------
    ray : (k,) int
        Indices of the rays that hit, ascending.
    tri : (k,) int
        The first triangle each of them hits.
    loc : (k, 3) float, mm
        ``origins[ray] + t * directions[ray]``, on the triangle's plane.
    t : (k,) float, mm
        Range along the ray.
    """
    tri = caster.intersects_first(origins, directions)
    hit = np.flatnonzero(tri >= 0)
    tri = tri[hit]
    triangles = np.asarray(part_mesh.mesh.triangles)[tri]
    o, d = origins[hit], directions[hit]
    e1 = triangles[:, 1] - triangles[:, 0]
    e2 = triangles[:, 2] - triangles[:, 0]
    normal = np.cross(e1, e2)
    denom = np.einsum("ij,ij->i", normal, d)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.einsum("ij,ij->i", normal, triangles[:, 0] - o) / denom
    loc = o + t[:, None] * d
    return hit, tri, loc, t


def barycentric_uv(part_mesh: Any, tri: np.ndarray, loc: np.ndarray) -> np.ndarray:
    """Surface parameters of points on triangles, interpolated from the corners' parameters.

    The barycentric coordinates of each point in its triangle are clipped to
    [0, 1] and renormalised, so a point just outside its triangle gets
    parameters inside the triangle's parameter image.

    Parameters
    ----------
    part_mesh : PartMesh-like
        ``mesh.triangles`` (t, 3, 3) mm and ``triangle_uv`` (t, 3, 2).
    tri : (k,) int
        Triangle of each point.
    loc : (k, 3) float, mm
        Points on (or next to) those triangles.

    Returns
    -------
    (k, 2) float
        ``(u, v)`` on the face's surface.
    """
    triangles = np.asarray(part_mesh.mesh.triangles)[tri]
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    v0, v1, v2 = b - a, c - a, loc - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    with np.errstate(divide="ignore", invalid="ignore"):
        w1 = (d11 * d20 - d01 * d21) / den
        w2 = (d00 * d21 - d01 * d20) / den
    bary = np.clip(np.column_stack([1 - w1 - w2, w1, w2]), 0.0, 1.0)
    bary /= bary.sum(axis=1, keepdims=True)
    return np.einsum("ij,ijk->ik", bary, np.asarray(part_mesh.triangle_uv, dtype=float)[tri])
