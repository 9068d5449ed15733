"""Boundary-conforming Delaunay triangulation of trimmed parameter domains.

A :class:`~scanplan.geometry.trim.TrimmedDomain` is triangulated in its own
(u, v) plane, measured in a metric scaled per direction, ``x = s_u u``,
``y = s_v v``: the trim loops are split to a target edge length, interior
points are laid on a hexagonal lattice, and the Delaunay triangulation
(``scipy.spatial.Delaunay``) is made to contain every loop segment by splitting
missing segments at their midpoints and triangulating again (a conforming
Delaunay triangulation: the diametral circle of a segment shrinks with every
split, so it eventually holds no other vertex and the segment is a Delaunay
edge). Triangles are then labelled inside or outside by flooding across the
non-segment edges, each region taking the side of the segments around it (the
domain lies to the left of every directed loop segment), so holes stay holes.

The lattice is graded by the target length (nested lattices) and thinned
inside the segments' diametral circles. Refinement afterwards is by
longest-edge bisection (:func:`bisect_triangles`), which keeps the mesh
conforming without triangulating again. The surface's metric and the chordal
tolerance are added by :mod:`scanplan.geometry.face_triangulation`.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import Delaunay, QhullError, cKDTree

from scanplan.errors import GeometryError
from scanplan.geometry.trim import TrimmedDomain

__all__ = [
    "UvTriangulation",
    "triangulate_domain",
    "bisect_triangles",
]

EdgeLength = float | Callable[[np.ndarray], np.ndarray]

# far points around the unit box the triangulation is normalised to
_FRAME_ANGLES = np.linspace(0.1, 0.1 + 2 * np.pi, 12, endpoint=False)
_FRAME = 0.5 + 2.0 * np.column_stack([np.cos(_FRAME_ANGLES), np.sin(_FRAME_ANGLES)])

@dataclass(frozen=True, eq=False)
class UvTriangulation:
    """A triangulation of a trimmed domain in its (u, v) plane.

    Parameters
    ----------
    uv : (n, 2) float
        Vertices. Trim-loop vertices and the points that split loop segments
        are boundary vertices; the others are interior.
    triangles : (t, 3) int
        Vertex indices, counter-clockwise in (u, v).
    segments : (s, 2) int
        Directed boundary segments, the domain on their left (outer loop
        counter-clockwise, holes clockwise). Every segment is a triangle edge.
    scale : (2,) float
        The metric ``(s_u, s_v)`` the triangulation is Delaunay in.
    """

    uv: np.ndarray
    triangles: np.ndarray
    segments: np.ndarray
    scale: np.ndarray

    def __post_init__(self) -> None:
        for name in ("uv", "triangles", "segments", "scale"):
            arr = np.ascontiguousarray(getattr(self, name))
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @cached_property
    def is_boundary(self) -> np.ndarray:
        """(n,) bool: the vertex lies on a trim loop."""
        flag = np.zeros(self.uv.shape[0], dtype=bool)
        flag[self.segments.ravel()] = True
        return flag

    @cached_property
    def edges(self) -> np.ndarray:
        """(e, 2) int: every edge once, lower index first."""
        return _unique_edges(self.triangles)


def triangulate_domain(
    domain: TrimmedDomain,
    edge_length: EdgeLength,
    *,
    scale: tuple[float, float] | np.ndarray = (1.0, 1.0),
    max_points: int = 2_000_000,
    max_rounds: int = 64,
) -> UvTriangulation:
    """Conforming Delaunay triangulation of a trimmed domain with a target edge length.

    Parameters
    ----------
    domain : TrimmedDomain
    edge_length : float or callable
        Target edge length in the scaled metric: a constant, or a function
        mapping ``(m, 2)`` uv points to ``(m,)`` positive lengths.
    scale : (2,) float
        Metric ``(s_u, s_v)``; lengths are ``sqrt((s_u du)^2 + (s_v dv)^2)``.
    max_points : int
        Refuse (GeometryError) rather than build more vertices than this.
    max_rounds : int
        Bound on segment-recovery and refinement rounds.

    Returns
    -------
    UvTriangulation

    Raises
    ------
    GeometryError
        Crossing trim loops, a target edge length that asks for more than
        ``max_points`` vertices, or segments still missing after ``max_rounds``.
    """
    if not isinstance(domain, TrimmedDomain):
        raise GeometryError(f"triangulate_domain: expected a TrimmedDomain, got {type(domain).__name__}")
    scale = _check_scale(scale)
    field = _as_field(edge_length)
    points, segments = _split_loops(domain.loops, field, scale, max_points)

    # spacing of the interior lattice: the field's coarsest value, refined below
    lo = np.array([domain.bounds[0], domain.bounds[2]])
    hi = np.array([domain.bounds[1], domain.bounds[3]])
    gu, gv = np.meshgrid(np.linspace(lo[0], hi[0], 17), np.linspace(lo[1], hi[1], 17))
    h_probe = field(np.column_stack([gu.ravel(), gv.ravel()]))
    if not np.all(np.isfinite(h_probe)) or np.any(h_probe <= 0):
        raise GeometryError("triangulate_domain: the edge length field must be finite and positive")
    h0 = float(np.max(h_probe))
    h_min = float(np.min(h_probe))
    lattice = _graded_lattice(lo * scale, hi * scale, h0, h_min, field, scale, max_points) / scale
    lattice = _thin_lattice(lattice, points, segments, field, scale)

    # lattice points on either side of the loops take part; those outside end up
    # in outside triangles only and are dropped with them
    n_boundary = points.shape[0]
    conf = _conforming(np.vstack([points, lattice]), segments, scale, max_rounds, max_points)
    tri = _drop_unused(conf, n_boundary)
    if callable(edge_length):
        tri = _refine_to_field(tri, field, max_rounds)
    return tri


def bisect_triangles(tri: UvTriangulation, marked: np.ndarray, *, max_passes: int = 200) -> UvTriangulation:
    """Split marked triangles by longest-edge bisection (Rivara's LEPP algorithm).

    A marked triangle is split at the midpoint of its longest metric edge once
    that edge is also the longest of the triangle across it (a terminal edge;
    trim segments and hull edges are terminal on their own); otherwise the
    neighbour is split first, along the longest-edge propagation path. Both
    triangles on a terminal edge are split, so the result stays conforming, and
    the smallest angle never drops below half of the initial one. Ties between
    equally long edges go to the larger edge key, so paths cannot cycle.

    Parameters
    ----------
    tri : UvTriangulation
    marked : (t,) bool
        Triangles to split (each at least once).

    Returns
    -------
    UvTriangulation
        Old vertices keep their indices; midpoints are appended, and a split
        trim segment becomes two segments in the same direction.
    """
    marked = np.asarray(marked, dtype=bool)
    if marked.shape != (tri.triangles.shape[0],):
        raise GeometryError(
            f"bisect_triangles: expected {tri.triangles.shape[0]} marks, got shape {marked.shape}"
        )
    tris = tri.triangles.astype(np.int64)
    uv = tri.uv
    segments = tri.segments.astype(np.int64)
    need = marked.copy()
    base = np.int64(1) << 31
    for _ in range(max_passes):
        if not need.any():
            return UvTriangulation(uv, tris, segments, tri.scale)
        a = tris
        b = np.roll(tris, -1, axis=1)
        length = np.linalg.norm((uv[b] - uv[a]) * tri.scale, axis=2)
        keys = np.minimum(a, b) * base + np.maximum(a, b)
        top = length >= length.max(axis=1, keepdims=True) * (1.0 - 1e-12)
        k = np.argmax(np.where(top, keys, -1), axis=1)
        rows = np.arange(tris.shape[0])
        choice = keys[rows, k]
        flat = keys.ravel()
        order = np.argsort(flat, kind="stable")
        sorted_keys = flat[order]
        idx = np.flatnonzero(need)
        pos = np.searchsorted(sorted_keys, choice[idx])
        first = order[pos] // 3
        nxt = np.minimum(pos + 1, flat.size - 1)
        second = np.where((pos + 1 < flat.size) & (sorted_keys[nxt] == choice[idx]), order[nxt] // 3, -1)
        other = np.where(first == idx, second, first)
        terminal = (other < 0) | (choice[np.maximum(other, 0)] == choice[idx])
        need[other[~terminal]] = True
        split = np.unique(np.concatenate([idx[terminal], other[terminal & (other >= 0)]]))
        accepted = np.unique(choice[split])
        mid_index = uv.shape[0] + np.arange(accepted.size)
        ea, eb = accepted // base, accepted % base
        uv = np.vstack([uv, 0.5 * (uv[ea] + uv[eb])])
        m = mid_index[np.searchsorted(accepted, choice[split])]
        ks = k[split]
        x0 = tris[split, ks]
        x1 = tris[split, (ks + 1) % 3]
        x2 = tris[split, (ks + 2) % 3]
        tris[split] = np.column_stack([x0, m, x2])
        tris = np.vstack([tris, np.column_stack([m, x1, x2])])
        need[split] = False
        need = np.concatenate([need, np.zeros(split.size, dtype=bool)])
        seg_key = np.minimum(segments[:, 0], segments[:, 1]) * base + np.maximum(segments[:, 0], segments[:, 1])
        hit = np.isin(seg_key, accepted)
        if hit.any():
            sm = mid_index[np.searchsorted(accepted, seg_key[hit])]
            sa, sb = segments[hit, 0], segments[hit, 1]
            segments = np.vstack([segments[~hit], np.column_stack([sa, sm]), np.column_stack([sm, sb])])
    raise GeometryError(f"bisect_triangles: longest-edge bisection did not finish in {max_passes} passes")


# ---------------------------------------------------------------- internals


def _conforming(
    uv: np.ndarray, segments: np.ndarray, scale: np.ndarray, max_rounds: int, max_points: int
) -> UvTriangulation:
    """Delaunay triangulation of ``uv`` recovering every segment by midpoint splits; inside triangles."""
    uv, segments = _merge_coincident(uv, segments, scale)
    for _ in range(max_rounds):
        xy = uv * scale
        origin = xy.min(axis=0)
        extent = float(np.max(xy.max(axis=0) - origin))
        if not extent > 0:
            raise GeometryError("triangulation: the domain has no extent in the scaled metric")
        # a frame of far points keeps long straight loop chains off the convex
        # hull, where Qhull slows down on collinear runs
        try:
            dt = Delaunay(np.vstack([(xy - origin) / extent, _FRAME]))
        except QhullError as err:
            raise GeometryError(f"triangulation: Qhull failed on {uv.shape[0]} points: {err}") from err
        if dt.coplanar.size:
            raise GeometryError(
                f"triangulation: {dt.coplanar.shape[0]} vertices too close to others to be kept, "
                f"first at uv {uv[dt.coplanar[0, 0]]} (crossing or overlapping trim loops?)"
            )
        n = uv.shape[0]
        simp = dt.simplices[np.all(dt.simplices < n, axis=1)]
        present = np.isin(_edge_key(segments[:, 0], segments[:, 1], n), _edge_key_all(simp, n))
        if present.all():
            simp = _ccw(uv, simp)
            return UvTriangulation(uv, simp[_label_inside(uv, simp, segments)], segments, scale)
        missing = segments[~present]
        where = uv[missing[0, 0]]
        if n + missing.shape[0] > max_points:
            break
        uv, segments = _split_missing(uv, segments, ~present, scale)
    raise GeometryError(
        f"triangulation: {missing.shape[0]} trim segments could not be recovered after "
        f"{max_rounds} rounds ({uv.shape[0]} vertices); the trim loops probably cross or "
        f"overlap near uv {where}"
    )


def _drop_unused(tri: UvTriangulation, n_keep: int) -> UvTriangulation:
    """Remove vertices at index >= n_keep that no triangle uses; compact indices."""
    n = tri.uv.shape[0]
    used = np.zeros(n, dtype=bool)
    used[tri.triangles.ravel()] = True
    used[tri.segments.ravel()] = True
    used[: min(n_keep, n)] = True
    if used.all():
        return tri
    remap = np.cumsum(used) - 1
    return UvTriangulation(tri.uv[used], remap[tri.triangles], remap[tri.segments], tri.scale)


def _split_missing(
    uv: np.ndarray, segments: np.ndarray, missing: np.ndarray, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Split missing segments: at a vertex lying on the segment (loops touching), else at the midpoint.

    A vertex exactly on a segment's interior (another loop touching it) blocks
    the segment for good; it becomes the split point, which joins the loops there.
    """
    idx = np.flatnonzero(missing)
    pt, sg = _encroached(uv, uv, segments[idx], scale)
    a, b = segments[idx[sg], 0], segments[idx[sg], 1]
    other = (pt != a) & (pt != b)
    pt, sg, a, b = pt[other], sg[other], a[other], b[other]
    pa, pb = uv[a] * scale, uv[b] * scale
    d = pb - pa
    w = uv[pt] * scale - pa
    length2 = np.einsum("ij,ij->i", d, d)
    off = np.abs(d[:, 0] * w[:, 1] - d[:, 1] * w[:, 0]) / np.sqrt(length2)
    on = off <= 1e-9 * np.sqrt(length2)
    touch = np.full(idx.size, -1, dtype=np.int64)
    touch[sg[on]] = pt[on]
    at_vertex = touch >= 0
    keep = np.ones(segments.shape[0], dtype=bool)
    keep[idx[at_vertex]] = False
    halve = np.zeros(segments.shape[0], dtype=bool)
    halve[idx[~at_vertex]] = True
    ta, tb, tv = segments[idx[at_vertex], 0], segments[idx[at_vertex], 1], touch[at_vertex]
    uv, rest = _split_segments(uv, segments[keep], halve[keep])
    return uv, np.vstack([rest, np.column_stack([ta, tv]), np.column_stack([tv, tb])])


def _split_segments(uv: np.ndarray, segments: np.ndarray, split: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split the flagged segments at their midpoints (new vertices appended)."""
    if not split.any():
        return uv, segments
    a, b = segments[split, 0], segments[split, 1]
    new = uv.shape[0] + np.arange(a.size)
    uv = np.vstack([uv, 0.5 * (uv[a] + uv[b])])
    segments = np.vstack([segments[~split], np.column_stack([a, new]), np.column_stack([new, b])])
    return uv, segments


def _merge_coincident(uv: np.ndarray, segments: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Merge vertices closer than 1e-11 of the extent (touching loops), drop null segments.

    Keeps the first vertex of each cluster at its index; later duplicates are
    removed and indices compacted, which only happens for input points.
    """
    xy = uv * scale
    extent = float(np.max(xy.max(axis=0) - xy.min(axis=0)))
    pairs = cKDTree(xy).query_pairs(1e-11 * max(extent, 1e-300), output_type="ndarray")
    if pairs.size == 0:
        return uv, segments
    n = uv.shape[0]
    graph = coo_matrix((np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    # representative: the lowest index of each cluster
    rep = np.full(label.max() + 1, n, dtype=np.int64)
    np.minimum.at(rep, label, np.arange(n))
    target = rep[label]
    keep = target == np.arange(n)
    new_index = np.cumsum(keep) - 1
    remap = new_index[target]
    segments = remap[segments]
    segments = segments[segments[:, 0] != segments[:, 1]]
    segments = np.unique(segments, axis=0)
    return uv[keep], segments


def _label_inside(uv: np.ndarray, simp: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Inside flags of counter-clockwise triangles, flooding across non-segment edges."""
    n = uv.shape[0]
    t = simp.shape[0]
    a = simp.ravel()
    b = np.roll(simp, -1, axis=1).ravel()
    tri_of = np.repeat(np.arange(t), 3)
    directed = a * n + b
    seg_directed = segments[:, 0] * n + segments[:, 1]
    seg_undirected = _edge_key(segments[:, 0], segments[:, 1], n)
    undirected = _edge_key(a, b, n)
    wall = np.isin(undirected, seg_undirected)
    # adjacency across non-wall edges: pair each directed edge with its reverse
    order = np.argsort(undirected, kind="stable")
    su = undirected[order]
    same = np.flatnonzero(su[1:] == su[:-1])
    e1, e2 = order[same], order[same + 1]
    open_ = ~wall[e1]
    graph = coo_matrix(
        (np.ones(np.count_nonzero(open_)), (tri_of[e1[open_]], tri_of[e2[open_]])), shape=(t, t)
    )
    n_comp, comp = connected_components(graph, directed=False)
    # votes: a triangle holding a segment in its direction is inside, reversed outside
    vote = np.zeros(n_comp)
    left = np.isin(directed, seg_directed)
    right = np.isin(b * n + a, seg_directed)
    np.add.at(vote, comp[tri_of[left]], 1.0)
    np.add.at(vote, comp[tri_of[right]], -1.0)
    # a region no segment borders lies outside every loop (vote 0), and so does
    # one whose segments disagree (a slit traversed both ways)
    return vote[comp] > 0


def _split_loops(
    loops: tuple[np.ndarray, ...], field: Callable[[np.ndarray], np.ndarray], scale: np.ndarray, max_points: int
) -> tuple[np.ndarray, np.ndarray]:
    """Split every loop segment into equal pieces no longer than the target length."""
    pts, segs = [], []
    offset = 0
    for loop in loops:
        nxt = np.roll(loop, -1, axis=0)
        length = np.linalg.norm((nxt - loop) * scale, axis=1)
        target = field(0.5 * (loop + nxt))
        pieces = np.maximum(np.ceil(length / target - 1e-9), 1).astype(np.int64)
        total = int(pieces.sum())
        if offset + total > max_points:
            raise GeometryError(
                f"triangulation: splitting the trim loops to the target edge length needs "
                f"{offset + total} vertices, more than max_points={max_points}"
            )
        seg_of = np.repeat(np.arange(loop.shape[0]), pieces)
        first = np.cumsum(pieces) - pieces
        frac = (np.arange(total) - first[seg_of]) / pieces[seg_of]
        p = loop[seg_of] + frac[:, None] * (nxt[seg_of] - loop[seg_of])
        idx = offset + np.arange(total)
        pts.append(p)
        segs.append(np.column_stack([idx, np.roll(idx, -1)]))
        offset += total
    return np.vstack(pts), np.vstack(segs)


def _graded_lattice(
    lo: np.ndarray,
    hi: np.ndarray,
    h0: float,
    h_min: float,
    field: Callable[[np.ndarray], np.ndarray],
    scale: np.ndarray,
    max_points: int,
) -> np.ndarray:
    """Nested hexagonal lattices of spacing ``h0 / 2^k`` thinned to the target length.

    The lattice of spacing ``h / 2`` contains the one of spacing ``h``; a point
    first present at level ``k`` is kept where the coarser spacing
    ``h0 / 2^(k-1)`` exceeds ``sqrt(2)`` times the target length, so the local
    spacing stays within a factor ``sqrt(2)`` of the target. Metric units.
    A small fixed jitter (5 % of the local spacing) breaks the lattice's
    cocircular sextets; the result is deterministic.
    """
    levels = max(0, int(np.ceil(np.log2(h0 / h_min * np.sqrt(2.0)))))
    h = h0 / 2.0**levels
    dy = 0.5 * np.sqrt(3.0) * h
    size = hi - lo
    expected = 2.0 * float(np.prod(size + 2 * h)) / (np.sqrt(3.0) * h * h)
    if expected > 4 * max_points:
        raise GeometryError(
            f"triangulation: edge length {h_min:.3g} asks for about {expected / 4:.3g} lattice "
            f"points, more than max_points={max_points}"
        )
    ny = int(np.ceil(size[1] / dy)) + 2
    nx = int(np.ceil(size[0] / h)) + 2
    j = np.arange(-1, ny)
    i = np.arange(-(ny // 2) - 2, nx + 1)
    ii, jj = np.meshgrid(i, j, indexing="xy")
    ii, jj = ii.ravel(), jj.ravel()
    x = lo[0] + (ii + 0.5 * jj) * h
    y = lo[1] + jj * dy
    box = (x >= lo[0] - h) & (x <= hi[0] + h) & (y >= lo[1] - h) & (y <= hi[1] + h)
    ii, jj, pts = ii[box], jj[box], np.column_stack([x[box], y[box]])
    # level: the coarsest lattice holding the point (both indices divisible by 2^(levels - level))
    level = np.full(ii.shape, levels)
    for step in range(levels, 0, -1):
        div = 2**step
        level = np.where((ii % div == 0) & (jj % div == 0), np.minimum(level, levels - step), level)
    target = field(pts / scale)
    keep = (level == 0) | (h0 / 2.0 ** (level - 1) > np.sqrt(2.0) * target)
    pts, level = pts[keep], level[keep]
    spacing = h0 / 2.0**level
    jitter = np.random.default_rng(0).uniform(-0.05, 0.05, pts.shape) * spacing[:, None]
    return pts + jitter


def _thin_lattice(
    lattice: np.ndarray,
    uv: np.ndarray,
    segments: np.ndarray,
    field: Callable[[np.ndarray], np.ndarray],
    scale: np.ndarray,
) -> np.ndarray:
    """Drop lattice points near boundary vertices or inside a segment's diametral circle."""
    if lattice.shape[0] == 0:
        return lattice
    h = field(lattice)
    dist, _ = cKDTree(uv * scale).query(lattice * scale)
    keep = dist > 0.5 * h
    lattice = lattice[keep]
    hit_point, _ = _encroached(lattice, uv, segments, scale)
    keep = np.ones(lattice.shape[0], dtype=bool)
    keep[hit_point] = False
    return lattice[keep]


def _encroached(
    points: np.ndarray, uv: np.ndarray, segments: np.ndarray, scale: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pairs (point, segment) with the point inside the segment's diametral circle.

    Returns
    -------
    point_index, segment_index : (k,) int
    """
    if points.shape[0] == 0 or segments.shape[0] == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    a = uv[segments[:, 0]] * scale
    b = uv[segments[:, 1]] * scale
    centre = 0.5 * (a + b)
    radius = 0.5 * np.linalg.norm(b - a, axis=1)
    tree = cKDTree(points * scale)
    hits = tree.query_ball_point(centre, radius * (1.0 + 1e-9), return_sorted=False)
    counts = np.fromiter((len(h) for h in hits), dtype=np.int64, count=len(hits))
    if counts.sum() == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    point_index = np.concatenate([np.asarray(h, dtype=np.int64) for h in hits if h])
    segment_index = np.repeat(np.arange(segments.shape[0]), counts)
    return point_index, segment_index


def _refine_to_field(
    tri: UvTriangulation, field: Callable[[np.ndarray], np.ndarray], max_rounds: int
) -> UvTriangulation:
    """Bisect triangles whose longest edge exceeds twice the target length."""
    for _ in range(max_rounds):
        a = tri.triangles
        b = np.roll(a, -1, axis=1)
        length = np.linalg.norm((tri.uv[b] - tri.uv[a]) * tri.scale, axis=2).max(axis=1)
        long_ = length > 2.0 * field(tri.uv[a].mean(axis=1))
        if not long_.any():
            return tri
        tri = bisect_triangles(tri, long_)
    raise GeometryError(f"triangulate_domain: edge length field not met after {max_rounds} rounds")


def _ccw(uv: np.ndarray, simp: np.ndarray) -> np.ndarray:
    """Reorder triangles counter-clockwise in (u, v)."""
    p = uv[simp]
    cross = (p[:, 1, 0] - p[:, 0, 0]) * (p[:, 2, 1] - p[:, 0, 1]) - (p[:, 1, 1] - p[:, 0, 1]) * (
        p[:, 2, 0] - p[:, 0, 0]
    )
    out = simp.copy()
    flip = cross < 0
    out[flip, 1], out[flip, 2] = simp[flip, 2], simp[flip, 1]
    return out


def _edge_key(a: np.ndarray, b: np.ndarray, n: int) -> np.ndarray:
    a = np.asarray(a, dtype=np.int64)
    b = np.asarray(b, dtype=np.int64)
    return np.minimum(a, b) * n + np.maximum(a, b)


def _edge_key_all(simp: np.ndarray, n: int) -> np.ndarray:
    return _edge_key(simp.ravel(), np.roll(simp, -1, axis=1).ravel(), n)


def _unique_edges(triangles: np.ndarray) -> np.ndarray:
    a = triangles.ravel()
    b = np.roll(triangles, -1, axis=1).ravel()
    e = np.column_stack([np.minimum(a, b), np.maximum(a, b)])
    return np.unique(e, axis=0)


def _triangle_key(triangles: np.ndarray) -> np.ndarray:
    """A key per triangle independent of corner order (indices below 2**21)."""
    s = np.sort(triangles.astype(np.int64), axis=1)
    return (s[:, 0] << 42) | (s[:, 1] << 21) | s[:, 2]


def _as_field(edge_length: EdgeLength) -> Callable[[np.ndarray], np.ndarray]:
    if callable(edge_length):

        def field(uv: np.ndarray) -> np.ndarray:
            return np.broadcast_to(np.asarray(edge_length(uv), dtype=float), (uv.shape[0],))

        return field
    h = _check_positive(edge_length, "edge_length")
    return lambda uv: np.full(uv.shape[0], h)


def _check_scale(scale) -> np.ndarray:
    scale = np.asarray(scale, dtype=float).reshape(-1)
    if scale.shape != (2,) or not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise GeometryError(f"scale: expected two positive finite numbers (s_u, s_v), got {scale}")
    return scale


def _check_positive(value, name: str) -> float:
    try:
        value = float(value)
    except (TypeError, ValueError) as err:
        raise GeometryError(f"{name}: expected a positive number, got {value!r}") from err
    if not np.isfinite(value) or value <= 0:
        raise GeometryError(f"{name}: expected a positive finite number, got {value}")
    return value

