"""Tessellation of trimmed NURBS faces into one watertight triangle mesh with face ids.

Each face is triangulated on its own in its (u, v) plane to a chordal tolerance
(:func:`scanplan.geometry.triangulate.triangulate_face`). The faces of a solid
meet along shared edges, but each face places its own vertices there, which
leaves T-junctions. :func:`tessellate_faces` closes them in two steps:

1. *Insertion.* A boundary vertex ``p`` of any face that lies on a boundary
   edge ``(a, b)`` of a face ``F`` is inserted into that edge. "Lies on" is
   decided on the exact surface: with ``t`` the parameter of ``p`` along the uv
   segment ``uv(t) = uv_a + t (uv_b - uv_a)`` (refined by Gauss-Newton on
   ``|S_F(uv(t)) - p|^2``), the distance ``|S_F(uv(t)) - p|`` must not exceed
   the weld distance plus the two trim polylines' own tolerances. The triangle
   on the edge is split into a fan; the new vertex takes ``p``'s position and
   ``uv(t)`` as its parameters in ``F``. A vertex within that distance of an
   edge end is welded to it instead, provided each is the other's nearest
   candidate (from the other's face); any other vertex is inserted, however
   near the end, so neighbouring vertices of one face never weld through a
   common end. A vertex matches an edge of its own face only across a seam.
2. *Welding.* Inserted vertices are merged with the vertices they came from,
   edge end points with the vertices that matched them, and boundary vertices
   closer than the weld distance with each other (seams, poles); triangles that
   collapse are dropped.

After both steps the faces on either side of a shared edge have the same vertex
sequence along it, so every edge of a closed solid is used by exactly two
triangles.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scanplan.files import write_atomic
from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsSurface
from scanplan.geometry.trim import TrimmedDomain

__all__ = ["FaceMesh", "PartMesh", "tessellate_face", "tessellate_faces"]


@dataclass(frozen=True, eq=False)
class FaceMesh:
    """Triangles of one trimmed face.

    Parameters
    ----------
    vertices : (n, 3) float, mm
        Points on the surface, ``S(uv)``.
    uv : (n, 2) float
        Their parameters on the face's surface.
    triangles : (t, 3) int
        Counter-clockwise in (u, v), hence with normals along ``S_u x S_v``.
    boundary : (b, 2) int
        Directed boundary edges, those used by one triangle only, in that
        triangle's order (the face on their left in (u, v)): the trim
        polylines, split where needed.
    """

    vertices: np.ndarray
    uv: np.ndarray
    triangles: np.ndarray
    boundary: np.ndarray

    def __post_init__(self) -> None:
        for name in ("vertices", "uv", "triangles", "boundary"):
            arr = np.ascontiguousarray(getattr(self, name))
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    @cached_property
    def normals(self) -> np.ndarray:
        """(t, 3) float: unit triangle normals (right-hand rule on the corner order)."""
        p = self.vertices[self.triangles]
        n = np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0])
        length = np.linalg.norm(n, axis=1, keepdims=True)
        return n / np.where(length > 0, length, 1.0)

    @cached_property
    def area_mm2(self) -> float:
        """Area of the flat triangles, mm^2."""
        p = self.vertices[self.triangles]
        return 0.5 * float(np.linalg.norm(np.cross(p[:, 1] - p[:, 0], p[:, 2] - p[:, 0]), axis=1).sum())


@dataclass(frozen=True, eq=False)
class PartMesh:
    """The welded triangle mesh of several faces.

    Parameters
    ----------
    mesh : trimesh.Trimesh
        Built with ``process=False`` (vertex order as welded, nothing merged).
    face_ids : (t,) int
        Face id of every triangle.
    triangle_uv : (t, 3, 2) float
        Parameters of each triangle corner on its own face's surface (a welded
        vertex has different parameters on the faces that share it).
    """

    mesh: object
    face_ids: np.ndarray
    triangle_uv: np.ndarray

    def __post_init__(self) -> None:
        for name in ("face_ids", "triangle_uv"):
            arr = np.ascontiguousarray(getattr(self, name))
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def face_mesh(self, face_id: int) -> FaceMesh:
        """The triangles of one face with their own vertex and uv arrays.

        A vertex that carries two parameter pairs on the face (a seam) becomes
        two vertices here.

        Raises
        ------
        GeometryError
            No triangle has this face id.
        """
        sel = np.flatnonzero(self.face_ids == int(face_id))
        if sel.size == 0:
            known = np.unique(self.face_ids)
            raise GeometryError(f"face_mesh: no triangles with face id {face_id}; ids present: {known[:20].tolist()}")
        corner_vertex = np.asarray(self.mesh.faces)[sel].ravel()
        corner_uv = self.triangle_uv[sel].reshape(-1, 2)
        rows = np.column_stack([corner_vertex.astype(float), corner_uv])
        unique, inverse = np.unique(rows, axis=0, return_inverse=True)
        triangles = inverse.reshape(-1, 3)
        vertices = np.asarray(self.mesh.vertices)[unique[:, 0].astype(np.int64)]
        return FaceMesh(vertices, unique[:, 1:], triangles, _open_edges(triangles))

    def export_ply(self, path: str | os.PathLike) -> None:
        """Write a binary PLY with the face id of every triangle, atomically.

        Vertices are stored as doubles (``x, y, z``), faces as
        ``list uchar int vertex_indices`` followed by ``int face_id``. The file
        is written to a temporary file in the same folder and moved into place
        with ``os.replace``.

        Parameters
        ----------
        path : str or path-like
        """
        vertices = np.ascontiguousarray(self.mesh.vertices, dtype="<f8")
        faces = np.asarray(self.mesh.faces)
        header = (
            "ply\nformat binary_little_endian 1.0\ncomment scanplan part mesh, mm\n"
            f"element vertex {vertices.shape[0]}\nproperty double x\nproperty double y\nproperty double z\n"
            f"element face {faces.shape[0]}\nproperty list uchar int vertex_indices\nproperty int face_id\n"
            "end_header\n"
        ).encode("ascii")
        records = np.zeros(faces.shape[0], dtype=[("count", "u1"), ("index", "<i4", (3,)), ("face_id", "<i4")])
        records["count"] = 3
        records["index"] = faces
        records["face_id"] = self.face_ids
        write_atomic(path, [header, vertices.tobytes(), records.tobytes()])


def tessellate_face(surface: NurbsSurface, domain: TrimmedDomain, tolerance_mm: float) -> FaceMesh:
    """Triangulate one trimmed face to a chordal tolerance.

    Parameters
    ----------
    surface : NurbsSurface
    domain : TrimmedDomain
        In the surface's own (u, v).
    tolerance_mm : float
        Largest distance between a flat triangle and the surface along the
        parameter map, mm. Boundary edges follow the trim polylines, which
        themselves stay within ``domain.tolerance_mm`` of the exact trims.

    Returns
    -------
    FaceMesh
    """
    from scanplan.geometry.face_triangulation import triangulate_face

    if not isinstance(surface, NurbsSurface):
        raise GeometryError(f"tessellate_face: expected a NurbsSurface, got {type(surface).__name__}")
    if not isinstance(domain, TrimmedDomain):
        raise GeometryError(f"tessellate_face: expected a TrimmedDomain, got {type(domain).__name__}")
    tri, xyz = triangulate_face(surface, domain, tolerance_mm)
    used = np.zeros(tri.uv.shape[0], dtype=bool)
    used[tri.triangles.ravel()] = True
    remap = np.cumsum(used) - 1
    triangles = remap[tri.triangles]
    return FaceMesh(xyz[used], tri.uv[used], triangles, _open_edges(triangles))


def tessellate_faces(
    items: Sequence[tuple[int, NurbsSurface, TrimmedDomain]],
    tolerance_mm: float,
    *,
    weld_mm: float | None = None,
) -> PartMesh:
    """Tessellate faces and weld them into one mesh without cracks or T-junctions.

    Parameters
    ----------
    items : sequence of (face_id, surface, domain)
    tolerance_mm : float
        Chordal tolerance of every face, mm.
    weld_mm : float, optional
        Distance below which vertices of different faces are one vertex;
        default ``max(0.01 tolerance_mm, 1e-9 * part diagonal)``. Matching a
        vertex to another face's boundary edge also allows for the trim
        polylines' own tolerances.

    Returns
    -------
    PartMesh
    """
    import trimesh

    items = list(items)
    if not items:
        raise GeometryError("tessellate_faces: expected at least one (face_id, surface, domain), got none")
    for k, item in enumerate(items):
        if not (isinstance(item, tuple) and len(item) == 3):
            raise GeometryError(f"tessellate_faces: item {k}: expected (face_id, surface, domain), got {item!r}")
    tol = float(tolerance_mm)
    if not np.isfinite(tol) or tol <= 0:
        raise GeometryError(f"tessellate_faces: tolerance_mm must be positive, got {tolerance_mm}")
    ids = np.array([int(i) for i, _, _ in items], dtype=np.int64)
    if np.unique(ids).size != ids.size:
        raise GeometryError("tessellate_faces: face ids must be unique")
    meshes = [tessellate_face(s, d, tol) for _, s, d in items]
    surfaces = [s for _, s, _ in items]
    trim_tol = np.array([d.tolerance_mm for _, _, d in items])

    counts = np.array([m.vertices.shape[0] for m in meshes])
    offset = np.concatenate([[0], np.cumsum(counts)[:-1]])
    xyz = np.vstack([m.vertices for m in meshes])
    uv = np.vstack([m.uv for m in meshes])
    vface = np.repeat(np.arange(len(meshes)), counts)
    tris = np.vstack([m.triangles + o for m, o in zip(meshes, offset)])
    bnd = np.vstack([m.boundary + o for m, o in zip(meshes, offset)])

    diag = float(np.linalg.norm(xyz.max(axis=0) - xyz.min(axis=0)))
    weld = max(0.01 * tol, 1e-9 * diag) if weld_mm is None else float(weld_mm)
    if not np.isfinite(weld) or weld <= 0:
        raise GeometryError(f"tessellate_faces: weld_mm must be positive, got {weld_mm}")

    xyz, uv, vface, tris, pairs = _insert_boundary_vertices(xyz, uv, vface, tris, bnd, surfaces, trim_tol, tol, weld)
    vertices, tris, corner_uv, tface = _weld(xyz, uv, vface, tris, bnd, pairs, weld)
    mesh = trimesh.Trimesh(vertices=vertices, faces=tris, process=False)
    return PartMesh(mesh, ids[tface], corner_uv)


# ---------------------------------------------------------------- internals


def _open_edges(triangles: np.ndarray) -> np.ndarray:
    """Directed edges used by one triangle only."""
    a = triangles.ravel()
    b = np.roll(triangles, -1, axis=1).ravel()
    key = np.minimum(a, b) * (triangles.max() + 1) + np.maximum(a, b)
    _, inverse, count = np.unique(key, return_inverse=True, return_counts=True)
    once = count[inverse] == 1
    return np.column_stack([a[once], b[once]])


def _insert_boundary_vertices(xyz, uv, vface, tris, bnd, surfaces, trim_tol, tol, weld):
    """Insert boundary vertices lying on other boundary edges; return weld pairs.

    Returns
    -------
    xyz, uv, vface, tris : arrays with inserted vertices appended and triangles fanned
    pairs : (k, 2) int
        Vertex pairs to be merged.
    """
    from scipy.spatial import cKDTree

    bverts = np.unique(bnd)
    a, b = bnd[:, 0], bnd[:, 1]
    chord = xyz[b] - xyz[a]
    length = np.linalg.norm(chord, axis=1)
    eface = vface[a]
    reach = tol + weld + 2.0 * trim_tol.max()
    live = length > weld
    tree = cKDTree(xyz[bverts])
    hits = tree.query_ball_point(0.5 * (xyz[a] + xyz[b])[live], 0.5 * length[live] + reach, return_sorted=False)
    counts = np.fromiter((len(h) for h in hits), dtype=np.int64, count=len(hits))
    empty_pairs = np.zeros((0, 2), dtype=np.int64)
    if counts.sum() == 0:
        return xyz, uv, vface, tris, empty_pairs
    edge = np.repeat(np.flatnonzero(live), counts)
    point = bverts[np.concatenate([np.asarray(h, dtype=np.int64) for h in hits if h])]
    keep = (point != a[edge]) & (point != b[edge])
    edge, point = edge[keep], point[keep]
    ea, eb = a[edge], b[edge]
    t = np.einsum("ij,ij->i", xyz[point] - xyz[ea], chord[edge]) / length[edge] ** 2
    t = np.clip(t, 0.0, 1.0)
    near = np.linalg.norm(xyz[ea] + t[:, None] * chord[edge] - xyz[point], axis=1) <= reach
    edge, point, t = edge[near], point[near], t[near]
    ea, eb = a[edge], b[edge]
    # a vertex matches its own face's edge only across a seam: apart in (u, v)
    own = np.flatnonzero(vface[point] == eface[edge])
    if own.size:
        uv_edge = uv[ea[own]] + t[own, None] * (uv[eb[own]] - uv[ea[own]])
        apart = _apart_in_uv(surfaces, eface[edge[own]], uv[point[own]], uv_edge, xyz[point[own]], 2.0 * reach)
        drop = np.zeros(edge.size, dtype=bool)
        drop[own[~apart]] = True
        edge, point, t = edge[~drop], point[~drop], t[~drop]
        ea, eb = a[edge], b[edge]
    threshold = weld + trim_tol[vface[point]] + trim_tol[eface[edge]]

    # end points: a vertex close to an end of the edge is that end
    ends = _nearest_end_pairs(xyz, vface, point, ea, eb, threshold)
    pairs = [empty_pairs, ends]
    # a vertex not welded to an end of the edge is inserted into it, however near that end
    n = xyz.shape[0]
    welded = np.isin(point * n + ea, ends[:, 0] * n + ends[:, 1]) | np.isin(point * n + eb, ends[:, 0] * n + ends[:, 1])
    gap = np.minimum(t, 1.0 - t) * length[edge]
    inner = ~welded & (gap > weld) & (t > 0.0) & (t < 1.0)
    edge, point, t, threshold = edge[inner], point[inner], t[inner], threshold[inner]

    # the exact test: on the surface of the edge's face, along its uv segment
    t, dist = _project_on_edges(surfaces, eface[edge], uv[a[edge]], uv[b[edge]], xyz[point], t)
    ok = (dist <= threshold) & (t > 0.0) & (t < 1.0)
    edge, point, t, dist = edge[ok], point[ok], t[ok], dist[ok]
    # one edge per (point, face): the nearest
    order = np.lexsort((dist, eface[edge], point))
    edge, point, t = edge[order], point[order], t[order]
    first = np.ones(edge.size, dtype=bool)
    first[1:] = (point[1:] != point[:-1]) | (eface[edge][1:] != eface[edge][:-1])
    edge, point, t = edge[first], point[first], t[first]
    if edge.size == 0:
        return xyz, uv, vface, tris, np.vstack(pairs)

    new = xyz.shape[0] + np.arange(edge.size)
    ea, eb = a[edge], b[edge]
    uv = np.vstack([uv, uv[ea] + t[:, None] * (uv[eb] - uv[ea])])
    xyz = np.vstack([xyz, xyz[point]])
    vface = np.concatenate([vface, eface[edge]])
    pairs.append(np.column_stack([new, point]))
    tris = _fan_split(tris, a, b, edge, t, new)
    return xyz, uv, vface, tris, np.vstack(pairs)


def _nearest_end_pairs(xyz, vface, point, ea, eb, threshold):
    """Pair vertices with edge end points they coincide with, mutually nearest only.

    A vertex pairs with an end closer than its threshold only if that end is
    its nearest among the candidate ends of the end's face, and the vertex is
    the end's nearest among the candidates of the vertex's face. Otherwise
    two neighbouring vertices of one face, both within the trim tolerance of
    one end, would be welded into one through it.

    Parameters
    ----------
    xyz : (n, 3) float, mm
    vface : (n,) int
    point, ea, eb : (k,) int
        Candidate vertex and the two ends of its edge.
    threshold : (k,) float, mm

    Returns
    -------
    (m, 2) int
        Pairs (vertex, end).
    """
    p = np.concatenate([point, point])
    e = np.concatenate([ea, eb])
    dist = np.linalg.norm(xyz[p] - xyz[e], axis=1)
    close = dist <= np.concatenate([threshold, threshold])
    _, once = np.unique(np.column_stack([p[close], e[close]]), axis=0, return_index=True)
    pick = np.flatnonzero(close)[once]
    p, e, dist = p[pick], e[pick], dist[pick]
    keep = np.ones(p.size, dtype=bool)
    for mine, other in ((p, e), (e, p)):
        order = np.lexsort((dist, vface[other], mine))
        first = np.ones(p.size, dtype=bool)
        first[1:] = (mine[order][1:] != mine[order][:-1]) | (vface[other][order][1:] != vface[other][order][:-1])
        best = np.zeros(p.size, dtype=bool)
        best[order[first]] = True
        keep &= best
    return np.column_stack([p[keep], e[keep]])


def _apart_in_uv(surfaces, face, uv_p, uv_q, xyz_p, limit):
    """Whether two parameter points of one face lie on different sheets of it.

    Across a seam the two points are one point in space but far apart in
    (u, v): the surface at their parameter midpoint lies far from both. Two
    neighbouring boundary vertices, or the two sides of a narrow face, have
    their midpoint between them.

    Parameters
    ----------
    surfaces : list of NurbsSurface
    face : (k,) int
        Index into ``surfaces`` of the face holding both points.
    uv_p, uv_q : (k, 2) float
    xyz_p : (k, 3) float, mm
        ``S(uv_p)``.
    limit : float, mm
        Distance from ``xyz_p`` beyond which the midpoint counts as far.

    Returns
    -------
    (k,) bool
    """
    from scanplan.geometry.nurbs import surface_derivatives

    apart = np.zeros(face.shape[0], dtype=bool)
    mid = 0.5 * (uv_p + uv_q)
    for f in np.unique(face):
        sel = np.flatnonzero(face == f)
        d = surface_derivatives(surfaces[f], mid[sel, 0], mid[sel, 1], 0)
        apart[sel] = np.linalg.norm(d[:, 0, 0] - xyz_p[sel], axis=1) > limit
    return apart


def _project_on_edges(surfaces, face, uv_a, uv_b, target, t, iterations: int = 4):
    """Gauss-Newton on ``|S(uv_a + t (uv_b - uv_a)) - target|^2`` over ``t in [0, 1]``.

    Returns
    -------
    t : (k,) float
    dist : (k,) float, mm
    """
    from scanplan.geometry.nurbs import surface_derivatives

    t = t.copy()
    dist = np.full(t.shape, np.inf)
    duv = uv_b - uv_a
    for f in np.unique(face):
        sel = np.flatnonzero(face == f)
        s = surfaces[f]
        for _ in range(iterations):
            q = uv_a[sel] + t[sel, None] * duv[sel]
            d = surface_derivatives(s, q[:, 0], q[:, 1], 1)
            r = d[:, 0, 0] - target[sel]
            c = d[:, 1, 0] * duv[sel, 0:1] + d[:, 0, 1] * duv[sel, 1:2]
            denom = np.einsum("ij,ij->i", c, c)
            step = -np.einsum("ij,ij->i", r, c) / np.where(denom > 0, denom, 1.0)
            t[sel] = np.clip(t[sel] + step, 0.0, 1.0)
        q = uv_a[sel] + t[sel, None] * duv[sel]
        d = surface_derivatives(s, q[:, 0], q[:, 1], 0)
        dist[sel] = np.linalg.norm(d[:, 0, 0] - target[sel], axis=1)
    return t, dist


def _fan_split(tris, a, b, edge, t, new):
    """Split the triangle on each boundary edge into a fan through the inserted points.

    A triangle with several split edges is handled one edge per pass: the fan
    keeps its other two edges intact, each in one of the new triangles.
    """
    n = max(int(tris.max()), int(new.max())) + 1
    ta = tris.ravel()
    tb = np.roll(tris, -1, axis=1).ravel()
    for _ in range(3):
        if edge.size == 0:
            return tris
        # the triangle holding each directed boundary edge (a -> b)
        directed = ta.astype(np.int64) * n + tb
        order = np.argsort(directed)
        key = a[edge].astype(np.int64) * n + b[edge]
        pos = np.clip(np.searchsorted(directed[order], key), 0, directed.size - 1)
        found = directed[order][pos] == key
        if not found.all():
            raise GeometryError(f"tessellate_faces: {np.count_nonzero(~found)} boundary edges lost while splitting")
        slot = order[pos]
        tri_of, corner = slot // 3, slot % 3
        # this pass: for each triangle, only the edges of its lowest-numbered split corner
        first_corner = np.full(tris.shape[0], 3)
        np.minimum.at(first_corner, tri_of, corner)
        now = corner == first_corner[tri_of]
        e_now, t_now, new_now, tri_now, corner_now = edge[now], t[now], new[now], tri_of[now], corner[now]
        # chains a, p_1 .. p_k, b per split edge, sorted by t
        ue, inv = np.unique(e_now, return_inverse=True)
        tri_e = np.zeros(ue.size, dtype=np.int64)
        tri_e[inv] = tri_now
        cor_e = np.zeros(ue.size, dtype=np.int64)
        cor_e[inv] = corner_now
        apex = tris[tri_e, (cor_e + 2) % 3]
        chain_edge = np.concatenate([np.arange(ue.size), inv, np.arange(ue.size)])
        chain_t = np.concatenate([np.zeros(ue.size), t_now, np.ones(ue.size)])
        chain_v = np.concatenate([a[ue], new_now, b[ue]])
        order = np.lexsort((chain_t, chain_edge))
        chain_edge, chain_v = chain_edge[order], chain_v[order]
        link = np.flatnonzero(chain_edge[1:] == chain_edge[:-1])
        fan = np.column_stack([chain_v[link], chain_v[link + 1], apex[chain_edge[link]]])
        keep = np.ones(tris.shape[0], dtype=bool)
        keep[tri_e] = False
        tris = np.vstack([tris[keep], fan])
        ta = tris.ravel()
        tb = np.roll(tris, -1, axis=1).ravel()
        edge, t, new = edge[~now], t[~now], new[~now]
    return tris


def _weld(xyz, uv, vface, tris, bnd, pairs, weld):
    """Merge paired and coincident boundary vertices; drop collapsed triangles.

    Returns
    -------
    vertices : (n, 3) float, mm
    triangles : (t, 3) int
    corner_uv : (t, 3, 2) float
    tface : (t,) int
        Index of each triangle's face in the input order.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    n = xyz.shape[0]
    # boundary vertices: the original boundary ones and every inserted one
    boundary = np.zeros(n, dtype=bool)
    boundary[bnd.ravel()] = True
    boundary[pairs.ravel()] = True  # inserted vertices always come in a pair
    idx = np.flatnonzero(boundary)
    close = cKDTree(xyz[idx]).query_pairs(weld, output_type="ndarray")
    all_pairs = np.vstack([pairs, idx[close]]) if close.size else pairs
    graph = coo_matrix((np.ones(all_pairs.shape[0]), (all_pairs[:, 0], all_pairs[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    rep = np.full(label.max() + 1, n, dtype=np.int64)
    np.minimum.at(rep, label, np.arange(n))
    target = rep[label]
    corner_uv = uv[tris]
    merged = target[tris]
    good = (merged[:, 0] != merged[:, 1]) & (merged[:, 1] != merged[:, 2]) & (merged[:, 2] != merged[:, 0])
    merged, corner_uv = merged[good], corner_uv[good]
    tri_face = vface[tris[good, 0]]
    used = np.zeros(n, dtype=bool)
    used[merged.ravel()] = True
    remap = np.cumsum(used) - 1
    return xyz[used], remap[merged], corner_uv, tri_face
