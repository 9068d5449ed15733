"""Distances from points to the exact trimmed NURBS model.

The distance of a point ``P`` to a part is the least distance to any of its
trimmed faces. It is found in four steps:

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
4. *Completeness.* The ``k`` nearest samples can all lie on one face that
   passes close by while the nearest point is on another, more sparsely
   sampled face (a small fillet beside a large wall). Every point of face
   ``F`` lies within ``r_F`` of one of ``F``'s samples, ``r_F`` the face's
   covering radius (the largest distance from a sample to the corners of its
   sub-triangle). With ``D`` the distance found in steps 1-3, a face can hold
   a nearer point only if one of its samples lies within ``D + r_F`` of
   ``P``; every such face not yet tried goes through steps 2 and 3 seeded by
   that sample. The search runs on a thinned copy of the samples (one per
   face and cube of half the spacing, so that a densely sampled face does
   not fill the nearest ones), with ``r_F`` grown by the farthest any sample
   of ``F`` lies from a kept one. Where the ``k``-th nearest sample is
   farther than ``D + max r_F`` no face was missed, and nothing more is
   searched.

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

from scanplan.errors import GeometryError

__all__ = [
    "ModelIndex",
    "Projection",
    "model_index",
    "project_points",
    "assign_faces",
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
    cover_mm : (F,) float, mm
        Covering radius of each face's samples: the largest distance from a
        sample to a corner of its sub-triangle (step 4 of the module docstring).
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
    cover_mm: np.ndarray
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

    def sparse_tree(self):
        """KD-tree of a thinned copy of the samples for step 4 of the module docstring.

        Each face keeps one sample per cube of side ``spacing_mm / 2`` that
        its samples fall in, so that no face is sampled much more densely than
        the spacing. Returns the tree, the kept samples' rows (s,) and each
        face's covering radius by them (F,): ``cover_mm`` plus the largest
        distance from a sample of the face to the nearest kept one.
        """
        if "sparse" not in self._trees:
            from scipy.spatial import cKDTree

            cell = np.floor(self.points_mm / (0.5 * self.spacing_mm)).astype(np.int64)
            cell -= cell.min(axis=0) if cell.size else 0
            size = cell.max(axis=0) + 1 if cell.size else np.ones(3, dtype=np.int64)
            key = ((self.face_index * size[0] + cell[:, 0]) * size[1] + cell[:, 1]) * size[2] + cell[:, 2]
            _, rows = np.unique(key, return_index=True)
            rows = np.sort(rows)
            cover = np.array(self.cover_mm, dtype=float)
            counts = np.bincount(self.face_index, minlength=len(self.faces))
            kept = np.bincount(self.face_index[rows], minlength=len(self.faces))
            for f in np.flatnonzero(kept < counts):
                own = np.flatnonzero(self.face_index == f)
                mine = rows[self.face_index[rows] == f]
                gap, _ = cKDTree(self.points_mm[mine]).query(self.points_mm[own], k=1)
                cover[f] += float(gap.max())
            self._trees["sparse"] = (cKDTree(self.points_mm[rows]) if rows.size else None, rows, cover)
        return self._trees["sparse"]

    def face_area_mm2(self) -> np.ndarray:
        """(F,) float, mm^2: area of each face from the samples' weights."""
        return np.bincount(self.face_index, weights=self.weight_mm2, minlength=len(self.faces))


def _subtriangle_centroids(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The ``n^2`` sub-triangles of a triangle split ``n`` times per edge.

    Returns the barycentric coordinates of their centroids (s, 3) and the
    offsets of their corners from the centroid in the last two barycentric
    coordinates (s, 3, 2).
    """
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    up = (i + j) <= n - 1
    down = (i + j) <= n - 2
    a = np.concatenate([(i[up] + 1 / 3) / n, (i[down] + 2 / 3) / n])
    b = np.concatenate([(j[up] + 1 / 3) / n, (j[down] + 2 / 3) / n])
    # corners of an upright sub-triangle from its centroid; an inverted one's are their opposites
    upright = np.array([[-1.0, -1.0], [2.0, -1.0], [-1.0, 2.0]]) / (3.0 * n)
    sign = np.concatenate([np.ones(np.count_nonzero(up)), -np.ones(np.count_nonzero(down))])
    return np.column_stack([1 - a - b, a, b]), sign[:, None, None] * upright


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
    from scanplan.geometry.nurbs import surface_derivatives, surface_points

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
    fidx, uvs, corners, wts = [], [], [], []
    face_of_tri = np.array([by_id[int(f)] for f in tri_face], dtype=np.int64) if tri_face.size else tri_face
    for n in np.unique(level):
        rows = np.flatnonzero(level == n)
        bary, corner = _subtriangle_centroids(int(n))
        c = tri_uv[rows]
        uvs.append(np.einsum("sk,tkd->tsd", bary, c).reshape(-1, 2))
        # the sub-triangles' corners in uv: centroid + da (c1 - c0) + db (c2 - c0)
        edge_uv = np.stack([c[:, 1] - c[:, 0], c[:, 2] - c[:, 0]], axis=1)
        corners.append(np.einsum("sjk,tkd->tsjd", corner, edge_uv).reshape(-1, 3, 2))
        fidx.append(np.repeat(face_of_tri[rows], bary.shape[0]))
        # uv area of each sub-triangle, for the midpoint rule
        uv_area = 0.5 * np.abs(edge_uv[:, 0, 0] * edge_uv[:, 1, 1] - edge_uv[:, 0, 1] * edge_uv[:, 1, 0]) / (n * n)
        wts.append(np.repeat(uv_area, bary.shape[0]))
    uv = np.concatenate(uvs) if uvs else np.zeros((0, 2))
    corner_uv = uv[:, None, :] + (np.concatenate(corners) if corners else np.zeros((0, 3, 2)))
    fidx = np.concatenate(fidx) if fidx else np.zeros(0, dtype=np.int64)
    wuv = np.concatenate(wts) if wts else np.zeros(0)
    points = np.empty((uv.shape[0], 3))
    weight = np.empty(uv.shape[0])
    cover = np.zeros(len(faces))
    for k in np.unique(fidx):
        sel = np.flatnonzero(fidx == k)
        d = surface_derivatives(faces[k].surface, uv[sel, 0], uv[sel, 1], 1)
        points[sel] = d[:, 0, 0]
        weight[sel] = wuv[sel] * np.linalg.norm(np.cross(d[:, 1, 0], d[:, 0, 1]), axis=1)
        q = corner_uv[sel].reshape(-1, 2)
        at = surface_points(faces[k].surface, q[:, 0], q[:, 1]).reshape(-1, 3, 3)
        cover[k] = np.linalg.norm(at - points[sel, None, :], axis=2).max()
    seg = _boundary_segments(faces, h)
    return ModelIndex(faces, points, fidx, uv, weight, h, cover, *seg)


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


def _least_per_owner(owner: np.ndarray, dist: np.ndarray, m: int) -> tuple[np.ndarray, np.ndarray]:
    """The least ``dist`` of each of ``m`` owners (m,) and the row holding it (m,), the last on ties, -1 for none."""
    best = np.full(m, np.inf)
    np.minimum.at(best, owner, dist)
    win = np.flatnonzero(dist == best[owner])
    pick = np.full(m, -1, dtype=np.int64)
    pick[owner[win]] = win
    return best, pick


def _pair_key(index: ModelIndex, point: np.ndarray, face: np.ndarray) -> np.ndarray:
    """One integer per (point, face) pair, ascending with the point, then the face."""
    return np.asarray(point, dtype=np.int64) * len(index.faces) + face


def _least_per_key(key: np.ndarray, value: np.ndarray) -> np.ndarray:
    """The rows holding the least ``value`` of each distinct ``key``, in ascending order of key."""
    order = np.lexsort((value, key))
    first = np.ones(order.size, dtype=bool)
    first[1:] = key[order][1:] != key[order][:-1]
    return order[first]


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
    best, pick = _least_per_owner(owner, dist, m)
    return q[pick], xyz[pick], best


def _candidate_distances(index: ModelIndex, pts: np.ndarray, owner: np.ndarray, cand_face: np.ndarray,
                         seed_uv: np.ndarray, upper: np.ndarray):
    """Distances of points to candidate faces (steps 2 and 3 of the module docstring).

    ``owner`` (c,) indexes ``pts``, ``cand_face`` (c,) the index's faces and
    ``seed_uv`` (c, 2) holds the start parameters; ``upper`` (m,) is a distance
    already found per point (a boundary is searched only where it can beat it).
    Returns ``dist`` (c,) (``inf`` where the foot point lies outside the trims
    and the boundary cannot be nearer than ``upper``), ``uv`` (c, 2),
    ``xyz`` (c, 3) and ``boundary`` (c,) bool.
    """
    from scanplan.geometry.projection import closest_point_on_surface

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
    # pass 2: trim boundaries, only where they can beat the best distance of the point
    upper = np.array(upper, dtype=float)
    np.minimum.at(upper, owner, dist)
    need &= lower < upper[owner]
    for f in np.unique(cand_face[need]):
        sel = np.flatnonzero(need & (cand_face == f))
        q_b, x_b, dist_b = _boundary_nearest(index, f, pts[owner[sel]])
        better = dist_b < dist[sel]
        rows_b = sel[better]
        uv[rows_b], xyz[rows_b], dist[rows_b] = q_b[better], x_b[better], dist_b[better]
        boundary[rows_b] = True
    return dist, uv, xyz, boundary


def _uncovered_candidates(index: ModelIndex, pts: np.ndarray, upper: np.ndarray, kth_mm: np.ndarray,
                          owner: np.ndarray, cand_face: np.ndarray):
    """(point, face) pairs not yet tried whose face may hold a point nearer than ``upper`` (step 4).

    A face qualifies when one of its thinned samples
    (:meth:`ModelIndex.sparse_tree`) lies within ``upper + r`` of the point,
    ``r`` the face's covering radius by them. Only points whose ``k``-th
    nearest sample, at ``kth_mm``, lies within ``upper + max r`` can have one
    that was not among their ``k``; for them the nearest 32, 128, ... thinned
    samples are queried until the last one found lies beyond that reach.
    Returns the new pairs' points, faces and seeds (the face's nearest
    thinned sample).
    """
    none = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros((0, 2))
    tree, kept, cover = index.sparse_tree()
    if tree is None:
        return none
    reach = upper + cover.max()
    todo = np.flatnonzero(np.isfinite(reach) & (kth_mm <= reach))
    tried = _pair_key(index, owner, cand_face)  # ascending: the pairs are sorted by point, then face
    who, sample, dist = [], [], []
    kept_cover = cover[index.face_index[kept]]
    k = 32
    while todo.size:
        kk = min(k, kept.size)
        more = np.zeros(todo.size, dtype=bool)
        step = max(1, 2_000_000 // kk)  # points per query: at most about 2 million (point, sample) rows
        for at in range(0, todo.size, step):
            rows = todo[at:at + step]
            d, near = tree.query(pts[rows], k=kk, distance_upper_bound=float(reach[rows].max()))
            d, near = np.asarray(d).reshape(rows.size, kk), np.asarray(near).reshape(rows.size, kk)
            near = np.minimum(near, kept.size - 1)
            r, c = np.nonzero(d <= upper[rows, None] + kept_cover[near])
            # per point and face the nearest thinned sample only
            pick = _least_per_key(_pair_key(index, rows[r], index.face_index[kept[near[r, c]]]), d[r, c])
            who.append(rows[r[pick]])
            sample.append(kept[near[r[pick], c[pick]]])
            dist.append(d[r[pick], c[pick]])
            if kk < kept.size:
                more[at:at + step] = d[:, -1] <= reach[rows]
        todo, k = todo[more], 4 * kk
    if not who:
        return none
    who, sample, dist = np.concatenate(who), np.concatenate(sample), np.concatenate(dist)
    key = _pair_key(index, who, index.face_index[sample])
    at = np.minimum(np.searchsorted(tried, key), max(tried.size - 1, 0))
    new = tried[at] != key if tried.size else np.ones(key.size, dtype=bool)
    if not np.any(new):
        return none
    who, sample, dist, key = who[new], sample[new], dist[new], key[new]
    pick = _least_per_key(key, dist)
    return who[pick], index.face_index[sample[pick]], index.uv[sample[pick]]


def project_points(index: ModelIndex, points: np.ndarray, k: int = 8) -> Projection:
    """Nearest points of query points on the exact trimmed faces (module docstring).

    Parameters
    ----------
    index : ModelIndex
    points : (m, 3) float, mm
    k : int
        Samples whose faces are candidates (step 1); step 4 adds any face these miss.

    Returns
    -------
    Projection
    """
    from scanplan.geometry.nurbs import surface_normals

    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise GeometryError(f"project_points: expected finite points of shape (m, 3), got {np.shape(points)}")
    m = pts.shape[0]
    kk = max(1, min(int(k), index.points_mm.shape[0]))
    d_s, near = index.tree().query(pts, k=kk)
    d_s, near = np.asarray(d_s).reshape(m, kk), np.asarray(near).reshape(m, kk)
    owner = np.repeat(np.arange(m), kk)
    cand_face = index.face_index[near].ravel()
    seed_uv = index.uv[near.ravel()]
    seed_d = d_s.ravel()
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
    rows = _least_per_key(_pair_key(index, owner, cand_face), seed_d)
    owner, cand_face, seed_uv = owner[rows], cand_face[rows], seed_uv[rows]
    dist, uv, xyz, boundary = _candidate_distances(index, pts, owner, cand_face, seed_uv, np.full(m, np.inf))
    upper, _ = _least_per_owner(owner, dist, m)
    extra = _uncovered_candidates(index, pts, upper, d_s[:, -1], owner, cand_face)
    if extra[0].size:
        more = _candidate_distances(index, pts, *extra, upper)
        owner, cand_face = np.concatenate([owner, extra[0]]), np.concatenate([cand_face, extra[1]])
        dist, uv, xyz, boundary = (np.concatenate([a, b]) for a, b in zip((dist, uv, xyz, boundary), more))
    best, pick = _least_per_owner(owner, dist, m)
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


