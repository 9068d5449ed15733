"""Distances from measured points to the exact trimmed NURBS model, coverage, point selection.

The distance of a point ``P`` to a part is the least distance to any of its
trimmed faces. For one face it is found in three steps:

1. *Seeds.* The faces are sampled densely (every triangle of the tessellation
   is split in its face's (u, v) into ``n^2`` equal sub-triangles, ``n`` from
   the sampling spacing, and the surface is evaluated at their centroids); the
   ``k`` samples nearest to ``P`` name the candidate faces and give each its
   start parameters.
2. *Projection.* Newton's method on the untrimmed surface
   (:func:`scanplan.geometry.projection.closest_point_on_surface`, The NURBS Book
   section 6.1, eq. 6.6-6.8) gives the foot point ``S(u*, v*)``.
3. *Trims.* When ``(u*, v*)`` lies inside the face's trimmed domain and no
   point of the face's boundary is nearer, the foot point is the answer.
   Otherwise the nearest point lies on the trim boundary: the boundary is the
   face's trim polylines mapped on the surface, ``C(t) = S(a + t (b - a))`` on
   each uv segment ``(a, b)``, and the distance is minimized over ``t in [0, 1]``
   by Newton's method on ``f(t) = |C(t) - P|^2 / 2`` with
   ``f' = C'.r``, ``f'' = C'.C' + C''.r``, ``C' = S_u du + S_v dv`` and
   ``C'' = S_uu du^2 + 2 S_uv du dv + S_vv dv^2``, on the segments of the
   boundary samples nearest to ``P``.

Where two faces meet, the point's distance is that to the nearer face, so a
point beyond one face's trim gets its distance to the neighbouring face when
that is nearer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from scanplan.cloud import PointCloud
from scanplan.errors import GeometryError, ScanplanError

__all__ = [
    "ModelIndex",
    "Projection",
    "FaceStatistics",
    "Evaluation",
    "EvaluationOptions",
    "model_index",
    "project_points",
    "distance_statistics",
    "coverage",
    "assign_faces",
    "beam_faces",
    "select_points",
    "best_view_points",
    "evaluate",
]


@dataclass(frozen=True, eq=False)
class ModelIndex:
    """Dense samples of a part's trimmed faces for nearest-face queries.

    Attributes
    ----------
    faces : tuple of Face-like
        Objects with ``id``, ``surface`` and ``domain``.
    points_mm : (N, 3) float, mm
        Samples on the exact surfaces, inside the trims.
    face_index : (N,) int
        Index into ``faces`` of each sample.
    uv : (N, 2) float
        Their parameters.
    weight_mm2 : (N,) float, mm^2
        Area each sample stands for (midpoint rule on ``|S_u x S_v|``).
    spacing_mm : float, mm
        Sampling spacing.
    seg_face, seg_a, seg_b, seg_prev, seg_next : arrays
        Trim boundary segments in uv: face index (S,), ends (S, 2), and the
        neighbouring segments of the same loop (S,).
    bnd_points_mm, bnd_segment, bnd_t : arrays
        Samples along the boundary on the surfaces (B, 3), their segment (B,)
        and position on it (B,).
    """

    faces: tuple
    points_mm: np.ndarray
    face_index: np.ndarray
    uv: np.ndarray
    weight_mm2: np.ndarray
    spacing_mm: float
    seg_face: np.ndarray
    seg_a: np.ndarray
    seg_b: np.ndarray
    seg_prev: np.ndarray
    seg_next: np.ndarray
    bnd_points_mm: np.ndarray
    bnd_segment: np.ndarray
    bnd_t: np.ndarray
    _trees: dict = field(default_factory=dict, repr=False)

    @property
    def face_ids(self) -> np.ndarray:
        """(F,) int: the faces' ids in index order."""
        return np.array([int(f.id) for f in self.faces], dtype=np.int64)

    def tree(self):
        """KD-tree of the samples."""
        if "all" not in self._trees:
            from scipy.spatial import cKDTree

            self._trees["all"] = cKDTree(self.points_mm)
        return self._trees["all"]

    def all_boundary_tree(self):
        """KD-tree of every face's boundary samples (None without boundaries)."""
        if "bnd" not in self._trees:
            from scipy.spatial import cKDTree

            self._trees["bnd"] = cKDTree(self.bnd_points_mm) if self.bnd_points_mm.shape[0] else None
        return self._trees["bnd"]

    def boundary_tree(self, face: int):
        """KD-tree of one face's boundary samples and their indices."""
        key = ("bnd", int(face))
        if key not in self._trees:
            from scipy.spatial import cKDTree

            rows = np.flatnonzero(self.seg_face[self.bnd_segment] == face)
            self._trees[key] = (cKDTree(self.bnd_points_mm[rows]) if rows.size else None, rows)
        return self._trees[key]

    def face_area_mm2(self) -> np.ndarray:
        """(F,) float, mm^2: area of each face from the samples' weights."""
        return np.bincount(self.face_index, weights=self.weight_mm2, minlength=len(self.faces))


def _subtriangle_centroids(n: int) -> np.ndarray:
    """Barycentric centroids of the ``n^2`` sub-triangles of a triangle split ``n`` times per edge."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    up = (i + j) <= n - 1
    a = np.concatenate([(i[up] + 1 / 3) / n, (i[(i + j) <= n - 2] + 2 / 3) / n])
    b = np.concatenate([(j[up] + 1 / 3) / n, (j[(i + j) <= n - 2] + 2 / 3) / n])
    return np.column_stack([1 - a - b, a, b])


def model_index(faces: Sequence[Any], part_mesh: Any, spacing_mm: float | None = None) -> ModelIndex:
    """Sample the trimmed faces densely for :func:`project_points`.

    Parameters
    ----------
    faces : sequence of Face-like
        Objects with ``id``, ``surface`` (NurbsSurface) and ``domain`` (TrimmedDomain).
    part_mesh : PartMesh-like
        Their tessellation (``mesh``, ``face_ids``, ``triangle_uv``); its
        triangles tile the trimmed domains in (u, v).
    spacing_mm : float, optional
        Largest distance between samples; by default ``sqrt(2 A / 4e5)`` for a
        total mesh area ``A`` (about 4e5 samples), at least 1e-3 of the mesh's
        diagonal.

    Returns
    -------
    ModelIndex
    """
    from scanplan.geometry.nurbs import surface_derivatives

    faces = tuple(faces)
    by_id = {int(f.id): k for k, f in enumerate(faces)}
    tri_face = np.asarray(part_mesh.face_ids, dtype=np.int64)
    missing = sorted(set(np.unique(tri_face).tolist()) - set(by_id))
    if missing:
        raise GeometryError(f"model_index: the mesh has faces {missing[:5]} that are not among the faces given")
    xyz = np.asarray(part_mesh.mesh.triangles, dtype=float)
    tri_uv = np.asarray(part_mesh.triangle_uv, dtype=float)
    edges = np.linalg.norm(xyz - np.roll(xyz, 1, axis=1), axis=2)
    area = 0.5 * np.linalg.norm(np.cross(xyz[:, 1] - xyz[:, 0], xyz[:, 2] - xyz[:, 0]), axis=1)
    diag = float(np.linalg.norm(xyz.reshape(-1, 3).max(axis=0) - xyz.reshape(-1, 3).min(axis=0)))
    if spacing_mm is None:
        h = max(math.sqrt(2.0 * float(area.sum()) / 4e5), 1e-3 * diag)
    else:
        h = float(spacing_mm)
        if not math.isfinite(h) or h <= 0:
            raise GeometryError(f"model_index: spacing_mm: expected a number > 0, got {spacing_mm!r}")
    longest = edges.max(axis=1)
    if spacing_mm is None:
        # skinny triangles take n^2 samples for n = longest edge / h: widen h to about 4e5 samples in all
        for _ in range(4):
            total = float(np.sum(np.clip(np.ceil(longest / h), 1, 64) ** 2))
            if total <= 5e5:
                break
            h *= math.sqrt(total / 4e5)
    level = np.clip(np.ceil(longest / h), 1, 64).astype(np.int64)
    pts, fidx, uvs, wts = [], [], [], []
    face_of_tri = np.array([by_id[int(f)] for f in tri_face], dtype=np.int64) if tri_face.size else tri_face
    for n in np.unique(level):
        rows = np.flatnonzero(level == n)
        bary = _subtriangle_centroids(int(n))
        uv = np.einsum("sk,tkd->tsd", bary, tri_uv[rows]).reshape(-1, 2)
        fi = np.repeat(face_of_tri[rows], bary.shape[0])
        # uv area of each sub-triangle, for the midpoint rule
        c = tri_uv[rows]
        uv_area = 0.5 * np.abs((c[:, 1, 0] - c[:, 0, 0]) * (c[:, 2, 1] - c[:, 0, 1])
                               - (c[:, 1, 1] - c[:, 0, 1]) * (c[:, 2, 0] - c[:, 0, 0])) / (n * n)
        uvs.append(uv)
        fidx.append(fi)
        wts.append(np.repeat(uv_area, bary.shape[0]))
    uv = np.concatenate(uvs) if uvs else np.zeros((0, 2))
    fidx = np.concatenate(fidx) if fidx else np.zeros(0, dtype=np.int64)
    wuv = np.concatenate(wts) if wts else np.zeros(0)
    points = np.empty((uv.shape[0], 3))
    weight = np.empty(uv.shape[0])
    for k in np.unique(fidx):
        sel = np.flatnonzero(fidx == k)
        d = surface_derivatives(faces[k].surface, uv[sel, 0], uv[sel, 1], 1)
        points[sel] = d[:, 0, 0]
        weight[sel] = wuv[sel] * np.linalg.norm(np.cross(d[:, 1, 0], d[:, 0, 1]), axis=1)
    seg = _boundary_segments(faces, h)
    return ModelIndex(faces, points, fidx, uv, weight, h, *seg)


def _boundary_segments(faces, h: float):
    """Trim segments of every face and samples along them on the surfaces, about ``h`` apart."""
    from scanplan.geometry.nurbs import surface_points

    seg_face, seg_a, seg_b, seg_prev, seg_next = [], [], [], [], []
    count = 0
    for k, face in enumerate(faces):
        for loop in face.domain.loops:
            n = loop.shape[0]
            idx = count + np.arange(n)
            seg_face.append(np.full(n, k))
            seg_a.append(loop)
            seg_b.append(np.roll(loop, -1, axis=0))
            seg_prev.append(np.roll(idx, 1))
            seg_next.append(np.roll(idx, -1))
            count += n
    if not count:
        z = np.zeros(0, dtype=np.int64)
        return z, np.zeros((0, 2)), np.zeros((0, 2)), z, z, np.zeros((0, 3)), z, np.zeros(0)
    seg_face = np.concatenate(seg_face)
    seg_a, seg_b = np.concatenate(seg_a), np.concatenate(seg_b)
    seg_prev, seg_next = np.concatenate(seg_prev), np.concatenate(seg_next)
    ends = np.empty((count, 2, 3))
    for k in np.unique(seg_face):
        sel = np.flatnonzero(seg_face == k)
        s = faces[k].surface
        ends[sel, 0] = surface_points(s, seg_a[sel, 0], seg_a[sel, 1])
        ends[sel, 1] = surface_points(s, seg_b[sel, 0], seg_b[sel, 1])
    pieces = np.clip(np.ceil(np.linalg.norm(ends[:, 1] - ends[:, 0], axis=1) / h), 1, 256).astype(np.int64)
    bseg = np.repeat(np.arange(count), pieces + 1)
    bt = (np.arange(bseg.size) - np.repeat(np.cumsum(pieces + 1) - (pieces + 1), pieces + 1)) / np.repeat(pieces, pieces + 1)
    buv = seg_a[bseg] + bt[:, None] * (seg_b[bseg] - seg_a[bseg])
    bxyz = np.empty((bseg.size, 3))
    for k in np.unique(seg_face):
        sel = np.flatnonzero(seg_face[bseg] == k)
        bxyz[sel] = surface_points(faces[k].surface, buv[sel, 0], buv[sel, 1])
    return seg_face, seg_a, seg_b, seg_prev, seg_next, bxyz, bseg, bt


@dataclass(frozen=True, eq=False)
class Projection:
    """Nearest points of query points on the trimmed faces.

    Attributes
    ----------
    distance_mm : (m,) float, mm
    face_id : (m,) int
        Face of the nearest point.
    closest_mm : (m, 3) float, mm
    uv : (m, 2) float
        Its parameters on that face's surface.
    normal : (m, 3) float
        Unit surface normal there (``S_u x S_v`` direction).
    on_boundary : (m,) bool
        The nearest point lies on the face's trim boundary.
    """

    distance_mm: np.ndarray
    face_id: np.ndarray
    closest_mm: np.ndarray
    uv: np.ndarray
    normal: np.ndarray
    on_boundary: np.ndarray


def _segment_newton(surface, a, b, pts, t, iterations: int = 12):
    """Closest points on ``S(a + t (b - a))``, ``t in [0, 1]``, by Newton's method (module docstring)."""
    from scanplan.geometry.nurbs import surface_derivatives

    duv = b - a
    t = t.copy()
    active = np.arange(t.size)
    for _ in range(iterations):
        if active.size == 0:
            break
        du, dv = duv[active, 0:1], duv[active, 1:2]
        q = a[active] + t[active, None] * duv[active]
        d = surface_derivatives(surface, q[:, 0], q[:, 1], 2)
        r = d[:, 0, 0] - pts[active]
        c1 = d[:, 1, 0] * du + d[:, 0, 1] * dv
        c2 = d[:, 2, 0] * du * du + 2 * d[:, 1, 1] * du * dv + d[:, 0, 2] * dv * dv
        g = np.einsum("ij,ij->i", r, c1)
        gauss = np.einsum("ij,ij->i", c1, c1)
        hess = gauss + np.einsum("ij,ij->i", r, c2)
        hess = np.where(hess > 1e-12 * (gauss + 1e-300), hess, gauss + 1e-300)
        new = np.clip(t[active] - g / hess, 0.0, 1.0)
        # stop where the step moves the curve point by less than 1e-12 of the segment's chord
        moving = np.abs(new - t[active]) > 1e-12
        t[active] = new
        active = active[moving]
    q = a + t[:, None] * duv
    from scanplan.geometry.nurbs import surface_points

    xyz = surface_points(surface, q[:, 0], q[:, 1])
    return t, q, xyz, np.linalg.norm(xyz - pts, axis=1)


def _boundary_nearest(index: ModelIndex, face: int, pts: np.ndarray, k: int = 4):
    """Nearest points of ``pts`` on one face's trim boundary: uv (m, 2), xyz (m, 3), distance (m,)."""
    tree, rows = index.boundary_tree(face)
    m = pts.shape[0]
    if tree is None or m == 0:
        return np.full((m, 2), np.nan), np.full((m, 3), np.nan), np.full(m, np.inf)
    kk = min(k, rows.size)
    _, near = tree.query(pts, k=kk)
    near = rows[np.asarray(near).reshape(m, kk)]
    seg = index.bnd_segment[near]
    t0 = index.bnd_t[near]
    # the samples' segments and their neighbours in the loop
    cand_seg = np.concatenate([seg, index.seg_prev[seg], index.seg_next[seg]], axis=1)
    cand_t = np.concatenate([t0, np.ones_like(t0), np.zeros_like(t0)], axis=1)
    owner = np.repeat(np.arange(m), cand_seg.shape[1])
    cand_seg, cand_t = cand_seg.ravel(), cand_t.ravel()
    _, first = np.unique(owner * (index.seg_face.size + 1) + cand_seg, return_index=True)
    owner, cand_seg, cand_t = owner[first], cand_seg[first], cand_t[first]
    surface = index.faces[face].surface
    _, q, xyz, dist = _segment_newton(surface, index.seg_a[cand_seg], index.seg_b[cand_seg], pts[owner], cand_t)
    best = np.full(m, np.inf)
    np.minimum.at(best, owner, dist)
    win = np.flatnonzero(dist == best[owner])
    pick = np.full(m, -1)
    pick[owner[win]] = win
    return q[pick], xyz[pick], best


def project_points(index: ModelIndex, points: np.ndarray, k: int = 8) -> Projection:
    """Nearest points of query points on the exact trimmed faces (module docstring).

    Parameters
    ----------
    index : ModelIndex
    points : (m, 3) float, mm
    k : int
        Samples whose faces are candidates.

    Returns
    -------
    Projection
    """
    from scanplan.geometry.nurbs import surface_normals
    from scanplan.geometry.projection import closest_point_on_surface

    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise GeometryError(f"project_points: expected finite points of shape (m, 3), got {np.shape(points)}")
    m = pts.shape[0]
    kk = max(1, min(int(k), index.points_mm.shape[0]))
    d_s, near = index.tree().query(pts, k=kk)
    near = np.asarray(near).reshape(m, kk)
    owner = np.repeat(np.arange(m), kk)
    cand_face = index.face_index[near].ravel()
    seed_uv = index.uv[near.ravel()]
    seed_d = np.asarray(d_s).ravel()
    # the faces meeting along nearby edges, seeded on their boundaries: a point
    # close to an edge may lie on a face whose interior samples are all farther
    btree = index.all_boundary_tree()
    if btree is not None:
        kb = min(4, index.bnd_points_mm.shape[0])
        d_b, near_b = btree.query(pts, k=kb)
        near_b = np.asarray(near_b).reshape(-1)
        seg = index.bnd_segment[near_b]
        t = index.bnd_t[near_b][:, None]
        owner = np.concatenate([owner, np.repeat(np.arange(m), kb)])
        cand_face = np.concatenate([cand_face, index.seg_face[seg]])
        seed_uv = np.concatenate([seed_uv, index.seg_a[seg] + t * (index.seg_b[seg] - index.seg_a[seg])])
        seed_d = np.concatenate([seed_d, np.asarray(d_b).ravel()])
    # one candidate per (point, face), seeded by that face's nearest sample
    order = np.lexsort((seed_d, cand_face, owner))
    owner, cand_face, seed_uv = owner[order], cand_face[order], seed_uv[order]
    first = np.ones(owner.size, dtype=bool)
    first[1:] = (owner[1:] != owner[:-1]) | (cand_face[1:] != cand_face[:-1])
    owner, cand_face, seed_uv = owner[first], cand_face[first], seed_uv[first]
    n_c = owner.size
    dist = np.full(n_c, np.inf)
    lower = np.zeros(n_c)
    need = np.zeros(n_c, dtype=bool)
    uv = np.zeros((n_c, 2))
    xyz = np.zeros((n_c, 3))
    boundary = np.zeros(n_c, dtype=bool)
    # pass 1: foot points on the untrimmed surfaces, kept where inside the trims
    for f in np.unique(cand_face):
        sel = np.flatnonzero(cand_face == f)
        face = index.faces[f]
        p = pts[owner[sel]]
        uv_f, xyz_f, d_f = closest_point_on_surface(face.surface, p, seed_uv[sel])
        inside = _inside(face.domain, uv_f)
        tree, _ = index.boundary_tree(f)
        if tree is not None:
            # the boundary can be nearer where the foot point is outside, or a boundary sample is nearer
            d_b, _ = tree.query(p, k=1)
            need[sel] = ~inside | (d_b < d_f)
            # no boundary point is nearer than the foot point, nor than the nearest sample less the spacing
            lower[sel] = np.maximum(d_f, d_b - index.spacing_mm)
        dist[sel], uv[sel], xyz[sel] = np.where(inside, d_f, np.inf), uv_f, xyz_f
    # pass 2: trim boundaries, only where they can beat the best foot point of the point
    upper = np.full(m, np.inf)
    np.minimum.at(upper, owner, dist)
    need &= lower < upper[owner]
    for f in np.unique(cand_face[need]):
        sel = np.flatnonzero(need & (cand_face == f))
        q_b, x_b, dist_b = _boundary_nearest(index, f, pts[owner[sel]])
        better = dist_b < dist[sel]
        rows_b = sel[better]
        uv[rows_b], xyz[rows_b], dist[rows_b] = q_b[better], x_b[better], dist_b[better]
        boundary[rows_b] = True
    best = np.full(m, np.inf)
    np.minimum.at(best, owner, dist)
    win = np.flatnonzero(dist == best[owner])
    pick = np.zeros(m, dtype=np.int64)
    pick[owner[win]] = win
    face_i = cand_face[pick]
    normal = np.full((m, 3), np.nan)
    for f in np.unique(face_i):
        sel = np.flatnonzero(face_i == f)
        normal[sel] = surface_normals(index.faces[f].surface, uv[pick[sel], 0], uv[pick[sel], 1])
    return Projection(best, index.face_ids[face_i], xyz[pick], uv[pick], normal, boundary[pick])


def _inside(domain, uv: np.ndarray) -> np.ndarray:
    """Trim test: rectangles by comparison, other domains by the polygon test."""
    outer = domain.outer
    if not domain.holes and outer.shape[0] == 4:
        lo, hi = outer.min(axis=0), outer.max(axis=0)
        box = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]])
        if all(np.any(np.all(np.isclose(outer, c, rtol=0, atol=1e-14), axis=1)) for c in box):
            return np.all((uv >= lo) & (uv <= hi), axis=1)
    return domain.contains(uv)


@dataclass(frozen=True)
class EvaluationOptions:
    """How a cloud is evaluated.

    Parameters
    ----------
    max_points : int, optional
        Distances are computed on a uniform random subset of at most this many
        points (all points when ``None``); coverage always uses every point.
    seed : int
        Seed of the subset.
    coverage_radius_mm : float, mm
        A model sample counts as covered when a measured point lies within this distance.
    sample_spacing_mm : float, optional
        Spacing of the model samples (:func:`model_index`).
    mesh_tolerance_mm : float, optional
        Chordal tolerance of the tessellation made when none is given;
        ``1e-3`` of the part's diagonal by default.
    """

    max_points: int | None = 200_000
    seed: int = 0
    coverage_radius_mm: float = 0.5
    sample_spacing_mm: float | None = None
    mesh_tolerance_mm: float | None = None

    def __post_init__(self) -> None:
        if self.max_points is not None and (isinstance(self.max_points, bool) or not isinstance(self.max_points, int)
                                            or self.max_points < 1):
            raise ScanplanError(f"EvaluationOptions.max_points: expected an integer >= 1 or None, got {self.max_points!r}")
        for name in ("coverage_radius_mm", "sample_spacing_mm", "mesh_tolerance_mm"):
            value = getattr(self, name)
            if value is None and name != "coverage_radius_mm":
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise ScanplanError(f"EvaluationOptions.{name}: expected a number > 0, got {value!r}")


@dataclass(frozen=True)
class FaceStatistics:
    """Distances of a set of points to the model, and the area they cover.

    ``face_id`` is -1 for the whole part. Distances in mm; ``coverage`` is the
    share of the area (mm^2) that received points.
    """

    face_id: int
    points: int
    mean_mm: float | None
    rms_mm: float | None
    p95_mm: float | None
    max_mm: float | None
    area_mm2: float
    coverage: float

    def to_json(self) -> dict:
        return dict(self.__dict__)


def distance_statistics(distance_mm: np.ndarray) -> tuple[float | None, float | None, float | None, float | None]:
    """Mean, RMS, 95th percentile and maximum of distances (None for none)."""
    d = np.asarray(distance_mm, dtype=float)
    if d.size == 0:
        return None, None, None, None
    return float(d.mean()), float(np.sqrt(np.mean(d * d))), float(np.percentile(d, 95)), float(d.max())


def assign_faces(index: ModelIndex, points_mm: np.ndarray, k: int = 4) -> np.ndarray:
    """The face of each point's nearest model point, cheaply for many points.

    A point whose ``k`` nearest samples all lie on one face belongs to that
    face; the others (near edges, or between the two sides of a thin wall) are
    projected on the exact faces (:func:`project_points`).

    Returns
    -------
    (n,) int
        Index into ``index.faces``.
    """
    pts = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    if pts.shape[0] == 0:
        return np.zeros(0, dtype=np.int64)
    kk = max(1, min(int(k), index.points_mm.shape[0]))
    _, near = index.tree().query(pts, k=kk)
    faces = index.face_index[np.asarray(near).reshape(-1, kk)]
    out = faces[:, 0].copy()
    mixed = np.flatnonzero(np.any(faces != faces[:, :1], axis=1))
    if mixed.size:
        by_id = {int(f): i for i, f in enumerate(index.face_ids)}
        exact = project_points(index, pts[mixed]).face_id
        out[mixed] = np.array([by_id[int(f)] for f in exact], dtype=np.int64)
    return out


def coverage(index: ModelIndex, points_mm: np.ndarray, radius_mm: float) -> np.ndarray:
    """Which model samples have a measured point of their own face within ``radius_mm``.

    Points are assigned to faces by :func:`assign_faces`, so that a point on
    one side of a thin wall does not cover the other side.

    Returns
    -------
    (N,) bool
        One flag per sample of ``index``.
    """
    from scipy.spatial import cKDTree

    pts = np.asarray(points_mm, dtype=float).reshape(-1, 3)
    covered = np.zeros(index.points_mm.shape[0], dtype=bool)
    owner = assign_faces(index, pts)
    for f in np.unique(owner):
        samples = np.flatnonzero(index.face_index == f)
        dist, _ = cKDTree(pts[owner == f]).query(index.points_mm[samples], k=1, distance_upper_bound=float(radius_mm))
        covered[samples] = np.isfinite(dist)
    return covered


@dataclass(frozen=True, eq=False)
class Evaluation:
    """Point-to-CAD distances and coverage of a cloud.

    Attributes
    ----------
    overall : FaceStatistics
        The whole part (``face_id`` -1).
    faces : tuple of FaceStatistics
        One per face, in the part's order.
    projection : Projection
        Nearest model points of the evaluated points.
    evaluated : (m,) int
        Indices into the cloud of the evaluated points.
    n_points : int
        Points in the cloud.
    """

    overall: FaceStatistics
    faces: tuple[FaceStatistics, ...]
    projection: Projection
    evaluated: np.ndarray
    n_points: int

    def to_json(self) -> dict:
        overall = {k: v for k, v in self.overall.to_json().items() if k not in ("face_id", "points")}
        return {**overall, "points": self.n_points, "evaluated": int(self.evaluated.size),
                "faces": [f.to_json() for f in self.faces]}


def _default_mesh(part, tolerance_mm: float | None):
    return part.tessellate(tolerance_mm or 1e-3 * part.diagonal_mm)


def evaluate(
    cloud: PointCloud,
    part,
    *,
    pose: np.ndarray | None = None,
    part_mesh: Any = None,
    index: ModelIndex | None = None,
    options: EvaluationOptions | None = None,
) -> Evaluation:
    """Distances of a cloud's points to the exact trimmed model, per face and overall, and coverage.

    Parameters
    ----------
    cloud : PointCloud
        In the frame of the part placed by ``pose``.
    part : scanplan.cad.part.Part
    pose : (4, 4) float, optional
        Part-to-cloud transform (the plan's ``part_to_frame``, or a registration).
    part_mesh : PartMesh, optional
        Tessellation of the placed part; made here when neither it nor ``index`` is given.
    index : ModelIndex, optional
        Samples of the placed part (reused across evaluations).
    options : EvaluationOptions, optional

    Returns
    -------
    Evaluation
        A point's face is that of its nearest model point; a face's coverage is
        the share of its area within ``coverage_radius_mm`` of a point of that face.
    """
    opts = options or EvaluationOptions()
    if not isinstance(cloud, PointCloud):
        raise ScanplanError(f"evaluate: expected a PointCloud, got {type(cloud).__name__}")
    placed = part.transformed(np.asarray(pose, dtype=float)) if pose is not None else part
    if index is None:
        mesh = part_mesh if part_mesh is not None else _default_mesh(placed, opts.mesh_tolerance_mm)
        index = model_index(placed.faces, mesh, opts.sample_spacing_mm)
    n = len(cloud)
    if opts.max_points is not None and n > opts.max_points:
        chosen = np.sort(np.random.default_rng(opts.seed).choice(n, opts.max_points, replace=False))
    else:
        chosen = np.arange(n)
    proj = project_points(index, cloud.points_mm[chosen])
    covered = coverage(index, cloud.points_mm, opts.coverage_radius_mm)
    area = index.face_area_mm2()
    covered_area = np.bincount(index.face_index, weights=index.weight_mm2 * covered, minlength=len(index.faces))
    faces = []
    for k, fid in enumerate(index.face_ids.tolist()):
        d = proj.distance_mm[proj.face_id == fid]
        share = float(covered_area[k] / area[k]) if area[k] > 0 else 0.0
        faces.append(FaceStatistics(int(fid), int(d.size), *distance_statistics(d), float(area[k]), share))
    total = float(area.sum())
    overall = FaceStatistics(-1, int(chosen.size), *distance_statistics(proj.distance_mm), total,
                             float(covered_area.sum() / total) if total > 0 else 0.0)
    return Evaluation(overall, tuple(faces), proj, chosen, n)


def beam_faces(cloud: PointCloud, part_mesh: Any, tolerance_mm: float) -> np.ndarray:
    """The face each point's beam meets first, from the known sensor position.

    A ray is cast with Embree from the point's sensor position ``cloud.sensor_mm``
    through the point; the point belongs to the face of the first triangle hit
    when that hit lies within ``tolerance_mm`` of the point along the beam.

    Returns
    -------
    (n,) int
        Face ids; -1 where the sensor position is unknown, nothing is hit, or
        the first hit is farther than ``tolerance_mm`` from the point.
    """
    from scanplan.visibility.rays import first_hits, intersector

    n = len(cloud)
    out = np.full(n, -1, dtype=np.int64)
    known = np.flatnonzero(np.all(np.isfinite(cloud.sensor_mm), axis=1))
    if known.size == 0:
        return out
    origin = cloud.sensor_mm[known]
    rel = cloud.points_mm[known] - origin
    length = np.linalg.norm(rel, axis=1)
    ok = length > 0
    known, origin, rel, length = known[ok], origin[ok], rel[ok], length[ok]
    ray, tri, _, t = first_hits(intersector(part_mesh), part_mesh, origin, rel / length[:, None])
    near = np.abs(t - length[ray]) <= tolerance_mm
    out[known[ray[near]]] = np.asarray(part_mesh.face_ids, dtype=np.int64)[tri[near]]
    return out


def select_points(cloud: PointCloud, plan, part_mesh: Any, tolerance_mm: float | None = None) -> np.ndarray:
    """Keep the points of each trajectory that belong to the surface it was planned for.

    The paper's per-surface selection (Prieto et al. 1999, section 5, Figure 13):
    since every viewpoint's pose is known, each point is assigned to the face
    its beam meets (:func:`beam_faces`), and a point of trajectory ``j`` is kept
    when that face is trajectory ``j``'s face. Points of trajectories planned
    for the whole part (face id -1, such as the naive baseline's) are all kept.

    Parameters
    ----------
    cloud : PointCloud
        With ``trajectory_id`` and ``sensor_mm``.
    plan : scanplan.plan.Plan
    part_mesh : PartMesh-like
        Tessellation of the part in the plan's frame.
    tolerance_mm : float, optional
        Largest distance along the beam between a point and its mesh hit;
        ``2e-3`` of the mesh's diagonal plus 0.05 mm by default.

    Returns
    -------
    (n,) bool
    """
    if tolerance_mm is None:
        v = np.asarray(part_mesh.mesh.vertices)
        tolerance_mm = 2e-3 * float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) + 0.05
    target = np.full(max([t.id for t in plan.trajectories], default=-1) + 2, -2, dtype=np.int64)
    for t in plan.trajectories:
        target[t.id] = t.face_id
    tid = cloud.trajectory_id
    valid = (tid >= 0) & (tid < target.size - 1)
    want = np.where(valid, target[np.clip(tid, 0, target.size - 1)], -2)
    keep = want == -1
    check = np.flatnonzero(want >= 0)
    if check.size:
        faces = beam_faces(cloud.subset(check), part_mesh, tolerance_mm)
        keep[check] = faces == want[check]
    return keep


def best_view_points(cloud: PointCloud, keep: np.ndarray, cell_mm: float = 0.5) -> np.ndarray:
    """Of the kept points, in each small cell of each face, those of the trajectory predicted to measure it best.

    Where trajectories overlap, a patch of surface is measured more than once,
    from different poses. The sensor model's sigma of each point (``sigma_mm``:
    from its pose and the CAD geometry, not from the noise drawn) says which
    measurement is the better; the points of the trajectory with the least mean
    sigma in the cell are kept, the others dropped. Cells are cubes of
    ``cell_mm`` on a grid, taken apart per face hit.

    Parameters
    ----------
    cloud : PointCloud
        With ``face_id``, ``trajectory_id`` and ``sigma_mm``.
    keep : (n,) bool
        Points to choose among (the per-surface selection, :func:`select_points`).
    cell_mm : float, mm

    Returns
    -------
    (n,) bool
        A subset of ``keep``.
    """
    keep = np.asarray(keep, dtype=bool)
    if keep.shape != (len(cloud),):
        raise ScanplanError(f"best_view_points: keep: expected ({len(cloud)},), got {keep.shape}")
    if cloud.face_id is None or cloud.trajectory_id is None or cloud.sigma_mm is None \
            or not np.all(np.isfinite(cloud.sigma_mm[keep])):
        raise ScanplanError("best_view_points: the cloud needs face_id, trajectory_id and a finite sigma_mm per kept point")
    if not (np.isfinite(cell_mm) and cell_mm > 0):
        raise ScanplanError(f"best_view_points: cell_mm: expected > 0, got {cell_mm}")
    idx = np.flatnonzero(keep)
    out = np.zeros_like(keep)
    if idx.size == 0:
        return out
    cell = np.floor(cloud.points_mm[idx] / cell_mm).astype(np.int64)
    _, group = np.unique(np.column_stack([cloud.face_id[idx], cell]), axis=0, return_inverse=True)
    pairs, inv = np.unique(np.column_stack([group.reshape(-1), cloud.trajectory_id[idx]]), axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    mean = np.bincount(inv, cloud.sigma_mm[idx]) / np.bincount(inv)
    order = np.lexsort((pairs[:, 1], mean, pairs[:, 0]))
    first = np.r_[True, pairs[order[1:], 0] != pairs[order[:-1], 0]]
    best = np.zeros(pairs.shape[0], dtype=bool)
    best[order[first]] = True
    out[idx[best[inv]]] = True
    return out

