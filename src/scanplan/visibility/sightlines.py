"""Sight-line queries: is the segment from a target to the sensor cut by anything?

Two backends answer the same questions on the same :class:`~scanplan.visibility.scene.Scene`:

* :class:`FclSightlines`: python-fcl has no ray or segment query, so each segment
  is a one-triangle sliver BVH ``(a, b, b)`` collided with the part's BVH and the
  declared objects (exact primitives for boxes and cylinders). Where a segment
  is blocked, the triangles FCL reports give the exact crossing points (a
  segment-triangle intersection in float64); primitives are crossed
  analytically. FCL distance queries give witness points: the nearest points
  between the blocking geometry and a segment.
* :class:`EmbreeSightlines`: Embree rays (embreex, float32) against the triangle
  soup of the scene (cylinders as their circumscribed 64-sided prisms), with the
  ray's far distance set to the segment's length. Boxes and cylinders are solids
  in both backends: a segment with an end inside one is blocked (the part and
  mesh objects are surfaces in both).

A sight segment of a target ``q`` seen from a point ``c`` runs from
``q + e u`` to ``c``, ``u = (c - q) / |c - q|``: its first ``e = exclude_tol_mm``
next to the target are left out, so that the target's own face (whose chords
stand off the exact surface by the tessellation tolerance) does not hide it.
A triangulation sensor (``sensor.detector_offset_mm`` set) sees a target only if
the detector's return segment, from the target to ``c + R d``, is free too.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from scanplan.errors import MissingDependency, PlanningError
from scanplan.frames import viewpoint_frames
from scanplan.visibility.scene import Scene, _fcl

__all__ = [
    "SegmentHits",
    "Nearest",
    "SightBackend",
    "FclSightlines",
    "EmbreeSightlines",
    "sightlines",
    "sight_segments",
    "ViewCheck",
    "check_view",
    "blocked_points",
    "BACKENDS",
]

BACKENDS = ("fcl", "embree")


@dataclass(frozen=True, eq=False)
class SegmentHits:
    """First crossings of segments with the scene, from their start.

    Attributes
    ----------
    blocked : (m,) bool
    distance_mm : (m,) float, mm
        Distance from the start to the first crossing; ``inf`` where free.
    points : (m, 3) float, mm
        The first crossing; NaN where free.
    object_index : (m,) int
        0 the part, ``1 + k`` the k-th object; -1 where free.
    triangle : (m,) int
        Triangle of the object's mesh (part and mesh objects; for Embree also the
        prism triangles of primitives); -1 where unknown or free.
    """

    blocked: np.ndarray
    distance_mm: np.ndarray
    points: np.ndarray
    object_index: np.ndarray
    triangle: np.ndarray


@dataclass(frozen=True, eq=False)
class Nearest:
    """Nearest points between segments and the scene (FCL distance queries).

    Attributes
    ----------
    distance_mm : (m,) float, mm
        0 where the segment meets the scene.
    on_segment, on_scene : (m, 3) float, mm
        The nearest points; NaN where the segment meets the scene.
    object_index : (m,) int
        Object holding ``on_scene``.
    """

    distance_mm: np.ndarray
    on_segment: np.ndarray
    on_scene: np.ndarray
    object_index: np.ndarray


@runtime_checkable
class SightBackend(Protocol):
    """The interface both backends share."""

    name: str

    def blocked(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        """(m,) bool: which segments ``starts[i] -> ends[i]`` (mm) meet the scene."""
        ...

    def hits(self, starts: np.ndarray, ends: np.ndarray) -> SegmentHits:
        """First crossings from the starts."""
        ...


def _segments(starts, ends) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(starts, dtype=float)
    b = np.asarray(ends, dtype=float)
    if a.ndim == 1:
        a = a[None, :]
    if b.ndim == 1:
        b = np.broadcast_to(b, a.shape)
    if a.ndim != 2 or a.shape[1] != 3 or b.shape != a.shape:
        raise PlanningError(f"sight segments: expected starts and ends (m, 3), got {np.shape(starts)} and {np.shape(ends)}")
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise PlanningError("sight segments: expected finite coordinates")
    return a, b


# ----------------------------------------------------------------------------- exact crossings


def segment_triangle_t(a: np.ndarray, b: np.ndarray, tri: np.ndarray) -> np.ndarray:
    """Parameters ``t`` in [0, 1] where segments ``a + t (b - a)`` cross triangles.

    Moller-Trumbore in float64, one triangle per segment.

    Parameters
    ----------
    a, b : (m, 3) float, mm
    tri : (m, 3, 3) float, mm

    Returns
    -------
    (m,) float
        NaN where the segment misses its triangle.
    """
    d = b - a
    e1 = tri[:, 1] - tri[:, 0]
    e2 = tri[:, 2] - tri[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    scale = np.linalg.norm(e1, axis=1) * np.linalg.norm(e2, axis=1) * np.linalg.norm(d, axis=1)
    ok = np.abs(det) > 1e-14 * np.maximum(scale, 1e-300)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = a - tri[:, 0]
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = np.einsum("ij,ij->i", d, q) * inv
    t = np.einsum("ij,ij->i", e2, q) * inv
    eps = 1e-12
    inside = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (t >= -eps) & (t <= 1 + eps)
    return np.where(inside, np.clip(t, 0.0, 1.0), np.nan)


def _box_entry(a: np.ndarray, b: np.ndarray, rot: np.ndarray, center: np.ndarray, half: np.ndarray) -> np.ndarray:
    """First ``t`` in [0, 1] of segments inside a box (slabs), NaN where they miss."""
    la = (a - center) @ rot
    ld = (b - a) @ rot
    with np.errstate(divide="ignore", invalid="ignore"):
        t1 = (-half - la) / ld
        t2 = (half - la) / ld
    flat = np.abs(ld) < 1e-300
    lo = np.where(flat, np.where(np.abs(la) <= half, -np.inf, np.inf), np.minimum(t1, t2))
    hi = np.where(flat, np.where(np.abs(la) <= half, np.inf, -np.inf), np.maximum(t1, t2))
    t_in = np.max(lo, axis=1)
    t_out = np.min(hi, axis=1)
    t0 = np.maximum(t_in, 0.0)
    return np.where((t0 <= np.minimum(t_out, 1.0)), t0, np.nan)


def _cylinder_entry(a, b, rot, center, radius, half_length) -> np.ndarray:
    """First ``t`` in [0, 1] of segments inside a solid cylinder, NaN where they miss."""
    la = (a - center) @ rot
    ld = (b - a) @ rot
    # axial slab
    with np.errstate(divide="ignore", invalid="ignore"):
        z1 = (-half_length - la[:, 2]) / ld[:, 2]
        z2 = (half_length - la[:, 2]) / ld[:, 2]
    flat_z = np.abs(ld[:, 2]) < 1e-300
    inside_z = np.abs(la[:, 2]) <= half_length
    zlo = np.where(flat_z, np.where(inside_z, -np.inf, np.inf), np.minimum(z1, z2))
    zhi = np.where(flat_z, np.where(inside_z, np.inf, -np.inf), np.maximum(z1, z2))
    # radial: |p_xy + t d_xy|^2 <= r^2
    qa = ld[:, 0] ** 2 + ld[:, 1] ** 2
    qb = 2 * (la[:, 0] * ld[:, 0] + la[:, 1] * ld[:, 1])
    qc = la[:, 0] ** 2 + la[:, 1] ** 2 - radius**2
    disc = qb**2 - 4 * qa * qc
    flat_r = qa < 1e-300
    with np.errstate(divide="ignore", invalid="ignore"):
        root = np.sqrt(np.maximum(disc, 0.0))
        r1 = (-qb - root) / (2 * qa)
        r2 = (-qb + root) / (2 * qa)
    rlo = np.where(flat_r, np.where(qc <= 0, -np.inf, np.inf), np.where(disc >= 0, r1, np.inf))
    rhi = np.where(flat_r, np.where(qc <= 0, np.inf, -np.inf), np.where(disc >= 0, r2, -np.inf))
    t_in = np.maximum(zlo, rlo)
    t_out = np.minimum(zhi, rhi)
    t0 = np.maximum(t_in, 0.0)
    return np.where(t0 <= np.minimum(t_out, 1.0), t0, np.nan)


# ----------------------------------------------------------------------------- FCL


class FclSightlines:
    """Sight segments as one-triangle sliver BVHs collided with the scene in FCL.

    Parameters
    ----------
    scene : Scene
    """

    name = "fcl"

    def __init__(self, scene: Scene) -> None:
        self.scene = scene
        self._fcl = _fcl()
        self._entries = scene.fcl_entries

    def _sliver(self, a: np.ndarray, b: np.ndarray):
        fcl = self._fcl
        model = fcl.BVHModel()
        model.beginModel(3, 1)
        model.addSubModel(np.array([a, b, b], dtype=float), np.array([[0, 1, 2]], dtype=np.int64))
        model.endModel()
        return fcl.CollisionObject(model, fcl.Transform())

    def _candidates(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(m, n_objects) bool: segment box overlaps object box."""
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        boxes = np.stack([e.aabb for e in self._entries])  # (n, 2, 3)
        return np.all((hi[:, None, :] >= boxes[None, :, 0]) & (lo[:, None, :] <= boxes[None, :, 1]), axis=2)

    def blocked(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        a, b = _segments(starts, ends)
        fcl = self._fcl
        near = self._candidates(a, b) & (np.linalg.norm(b - a, axis=1) > 0)[:, None]
        request = fcl.CollisionRequest()
        out = np.zeros(a.shape[0], dtype=bool)
        for i in np.flatnonzero(near.any(axis=1)):
            seg = self._sliver(a[i], b[i])
            for k in np.flatnonzero(near[i]):
                if fcl.collide(seg, self._entries[k].obj, request, fcl.CollisionResult()):
                    out[i] = True
                    break
        return out

    def hits(self, starts: np.ndarray, ends: np.ndarray) -> SegmentHits:
        a, b = _segments(starts, ends)
        fcl = self._fcl
        m = a.shape[0]
        near = self._candidates(a, b) & (np.linalg.norm(b - a, axis=1) > 0)[:, None]
        # contact ids without contact geometry: FCL's contact computation misses crossings of slivers
        request = fcl.CollisionRequest(num_max_contacts=10000, enable_contact=False)
        best_t = np.full(m, np.inf)
        best_obj = np.full(m, -1)
        best_tri = np.full(m, -1)
        blocked = np.zeros(m, dtype=bool)
        rows, tris, owners = [], [], []  # mesh crossings, solved together below
        for i in np.flatnonzero(near.any(axis=1)):
            seg = self._sliver(a[i], b[i])
            for k in np.flatnonzero(near[i]):
                entry = self._entries[k]
                result = fcl.CollisionResult()
                if not fcl.collide(seg, entry.obj, request, result):
                    continue
                blocked[i] = True
                if entry.is_mesh:
                    ids = np.unique([c.b2 for c in result.contacts])
                    ids = ids[(ids >= 0) & (ids < entry.triangles.shape[0])]
                    rows.append(np.full(ids.size, i))
                    tris.append(ids)
                    owners.append(np.full(ids.size, k))
                else:
                    obj = self.scene.objects[k - 1]
                    rot, center = obj.fcl_pose()
                    if obj.kind == "box":
                        t = _box_entry(a[i:i + 1], b[i:i + 1], rot, center, 0.5 * obj.size_mm)[0]
                    else:
                        t = _cylinder_entry(a[i:i + 1], b[i:i + 1], rot, center, obj.radius_mm, 0.5 * obj.length_mm)[0]
                    t = 0.0 if np.isnan(t) else t  # FCL says they meet: a touch
                    if t < best_t[i]:
                        best_t[i], best_obj[i], best_tri[i] = t, k, -1
        if rows and sum(r.size for r in rows):
            rows_a = np.concatenate(rows)
            tri_a = np.concatenate(tris)
            own_a = np.concatenate(owners)
            geometry = np.empty((rows_a.size, 3, 3))
            for k in np.unique(own_a):
                sel = own_a == k
                geometry[sel] = self._entries[k].triangles[tri_a[sel]]
            if rows_a.size:
                t = segment_triangle_t(a[rows_a], b[rows_a], geometry)
                t = np.where(np.isnan(t), np.inf, t)
                order = np.lexsort((t, rows_a))
                first = order[np.r_[True, rows_a[order][1:] != rows_a[order][:-1]]]
                for j in first:
                    i = rows_a[j]
                    if t[j] < best_t[i]:
                        best_t[i], best_obj[i], best_tri[i] = t[j], own_a[j], tri_a[j]
        length = np.linalg.norm(b - a, axis=1)
        # FCL's box test may report a touch without a crossing inside [0, 1]: keep it, at the start
        lost = blocked & ~np.isfinite(best_t)
        best_t[lost] = 0.0
        dist = np.where(blocked, best_t * length, np.inf)
        points = np.where(blocked[:, None], a + np.where(blocked, best_t, 0.0)[:, None] * (b - a), np.nan)
        return SegmentHits(blocked, dist, points, np.where(blocked, best_obj, -1), np.where(blocked, best_tri, -1))

    def nearest(self, starts: np.ndarray, ends: np.ndarray, objects: Sequence[int] | None = None) -> Nearest:
        """Nearest points between each segment and the scene (or some of its objects)."""
        a, b = _segments(starts, ends)
        fcl = self._fcl
        m = a.shape[0]
        chosen = range(len(self._entries)) if objects is None else [int(k) for k in objects]
        request = fcl.DistanceRequest(enable_nearest_points=True)
        dist = np.full(m, np.inf)
        on_seg = np.full((m, 3), np.nan)
        on_scene = np.full((m, 3), np.nan)
        owner = np.full(m, -1)
        for i in range(m):
            seg = self._sliver(a[i], b[i])
            d_ab = b[i] - a[i]
            for k in chosen:
                result = fcl.DistanceResult()
                d = fcl.distance(seg, self._entries[k].obj, request, result)
                if d <= 0:
                    dist[i], on_seg[i], on_scene[i], owner[i] = 0.0, np.nan, np.nan, k
                    break
                if d < dist[i]:
                    p0, p1 = (np.asarray(p, dtype=float) for p in result.nearest_points)
                    # which of the two lies on the segment does not depend on FCL's argument order
                    off = [np.linalg.norm(np.cross(p - a[i], d_ab)) for p in (p0, p1)]
                    ps, po = (p0, p1) if off[0] <= off[1] else (p1, p0)
                    dist[i], on_seg[i], on_scene[i], owner[i] = d, ps, po, k
        return Nearest(dist, on_seg, on_scene, owner)


# ----------------------------------------------------------------------------- Embree


class EmbreeSightlines:
    """Sight segments as Embree rays whose far distance is the segment's length.

    Parameters
    ----------
    scene : Scene
    """

    name = "embree"

    def __init__(self, scene: Scene) -> None:
        try:
            from embreex import rtcore_scene
            from embreex.mesh_construction import TriangleMesh
        except ImportError:
            raise MissingDependency("embreex", "all", "Embree sight-line checks") from None
        self.scene = scene
        tris, owner = scene.soup
        self._embree = rtcore_scene.EmbreeScene()
        self._first = []
        for k in range(len(scene.names)):
            sel = np.flatnonzero(owner == k)
            self._first.append(int(sel[0]) if sel.size else 0)
            if sel.size:
                TriangleMesh(self._embree, np.ascontiguousarray(tris[sel], dtype=np.float32))
        self._geom_owner = np.array([k for k in range(len(scene.names)) if np.any(owner == k)])

    def _rays(self, a, b):
        d = b - a
        length = np.linalg.norm(d, axis=1)
        unit = d / np.where(length > 0, length, 1.0)[:, None]
        return (np.ascontiguousarray(a, dtype=np.float32), np.ascontiguousarray(unit, dtype=np.float32),
                np.ascontiguousarray(length, dtype=np.float32), length)

    def _inside(self, points: np.ndarray) -> np.ndarray:
        """(m,) int: the solid primitive (object index) holding each point, -1 for none.

        Boxes and cylinders are solids in FCL; Embree sees their surfaces only, so a
        segment that starts inside one is caught here."""
        owner = np.full(points.shape[0], -1)
        for k, obj in enumerate(self.scene.objects, start=1):
            if obj.kind == "mesh":
                continue
            rot, center = obj.fcl_pose()
            local = (points - center) @ rot
            if obj.kind == "box":
                inside = np.all(np.abs(local) <= 0.5 * obj.size_mm, axis=1)
            else:
                inside = (np.hypot(local[:, 0], local[:, 1]) <= obj.radius_mm) & (np.abs(local[:, 2]) <= 0.5 * obj.length_mm)
            owner = np.where((owner < 0) & inside, k, owner)
        return owner

    def blocked(self, starts: np.ndarray, ends: np.ndarray) -> np.ndarray:
        a, b = _segments(starts, ends)
        if a.shape[0] == 0:
            return np.zeros(0, dtype=bool)
        o, d, far, length = self._rays(a, b)
        res = np.asarray(self._embree.run(o, d, dists=far, query="OCCLUDED"))
        solid = (self._inside(a) >= 0) | (self._inside(b) >= 0)
        return ((res >= 0) | solid) & (length > 0)

    def hits(self, starts: np.ndarray, ends: np.ndarray) -> SegmentHits:
        a, b = _segments(starts, ends)
        m = a.shape[0]
        if m == 0:
            z = np.zeros(0)
            return SegmentHits(z.astype(bool), z, np.zeros((0, 3)), z.astype(int), z.astype(int))
        o, d, far, length = self._rays(a, b)
        res = self._embree.run(o, d, dists=far, query="INTERSECT", output=1)
        geom = np.asarray(res["geomID"])
        blocked = (geom >= 0) & (length > 0)
        t = np.where(blocked, np.asarray(res["tfar"], dtype=float), np.inf)
        unit = (b - a) / np.where(length > 0, length, 1.0)[:, None]
        points = np.where(blocked[:, None], a + np.where(blocked, t, 0.0)[:, None] * unit, np.nan)
        owner = np.where(blocked, self._geom_owner[np.clip(geom, 0, None)], -1)
        triangle = np.where(blocked, np.asarray(res["primID"]), -1)
        start_in = self._inside(a)
        solid = (start_in >= 0) & (length > 0)
        blocked = blocked | solid
        t = np.where(solid, 0.0, t)
        points = np.where(solid[:, None], a, points)
        owner = np.where(solid, start_in, owner)
        triangle = np.where(solid, -1, triangle)
        return SegmentHits(blocked, t, points, owner, triangle)


def sightlines(scene: Scene, backend: str = "fcl") -> SightBackend:
    """The backend of a scene, built once and kept with the scene."""
    if backend not in BACKENDS:
        raise PlanningError(f"sightlines: backend: expected one of {list(BACKENDS)}, got {backend!r}")
    cache = scene.backends
    if backend not in cache:
        cache[backend] = FclSightlines(scene) if backend == "fcl" else EmbreeSightlines(scene)
    return cache[backend]


# ----------------------------------------------------------------------------- views


def sight_segments(sources: np.ndarray, targets: np.ndarray, exclude_tol_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """Sight segments from targets (their first ``exclude_tol_mm`` left out) to sources.

    Parameters
    ----------
    sources : (m, 3) or (3,) float, mm
        The laser's projection centre or the detector, per target.
    targets : (m, 3) float, mm
    exclude_tol_mm : float, mm

    Returns
    -------
    starts, ends : (m, 3) float, mm
        ``q + e u`` and the source; a target closer than ``e`` to its source
        gets a zero-length segment (never blocked).
    """
    q = np.asarray(targets, dtype=float).reshape(-1, 3)
    c = np.broadcast_to(np.asarray(sources, dtype=float), q.shape)
    d = c - q
    length = np.linalg.norm(d, axis=1)
    u = d / np.where(length > 0, length, 1.0)[:, None]
    step = np.minimum(float(exclude_tol_mm), length)
    return q + step[:, None] * u, np.array(c)


def _sources(sensor, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Projection centres (m, 3) and detector positions (m, 3) or None."""
    rot = viewpoint_frames(poses[:, :6])
    centers = poses[:, :3]
    if sensor is None or sensor.detector_offset_mm is None:
        return centers, None
    return centers, centers + rot @ np.asarray(sensor.detector_offset_mm, dtype=float)


@dataclass(frozen=True, eq=False)
class ViewCheck:
    """What blocks one viewpoint.

    Attributes
    ----------
    laser_blocked : (k,) bool
        The laser's segment to the target meets the scene.
    detector_blocked : (k,) bool
        The detector's return segment meets the scene (all False for a sensor
        without a detector offset).
    head_objects : tuple of int
        Objects the head's box meets (0 the part).
    """

    laser_blocked: np.ndarray
    detector_blocked: np.ndarray
    head_objects: tuple[int, ...]

    @property
    def blocked(self) -> np.ndarray:
        """(k,) bool: the target is not seen (either segment blocked)."""
        return self.laser_blocked | self.detector_blocked

    @property
    def head_collision(self) -> bool:
        return bool(self.head_objects)

    @property
    def free(self) -> bool:
        return not self.head_collision and not bool(np.any(self.blocked))


def _pose_rows(poses, m: int | None, where: str) -> np.ndarray:
    p = np.asarray(poses, dtype=float)
    if p.ndim == 1:
        p = p[None, :]
    if p.ndim != 2 or p.shape[1] not in (6, 7) or not np.all(np.isfinite(p)):
        raise PlanningError(f"{where}: poses: expected finite (6|7,) or (m, 6|7), got {np.shape(poses)}")
    if m is not None and p.shape[0] not in (1, m):
        raise PlanningError(f"{where}: poses: expected 1 or {m} rows, got {p.shape[0]}")
    return np.broadcast_to(p, (m if m is not None else p.shape[0], p.shape[1]))


def check_view(scene: Scene, sensor, pose: np.ndarray, targets: np.ndarray, *,
               exclude_tol_mm: float | None = None, backend: str = "fcl", head_inflate_mm: float = 0.0) -> ViewCheck:
    """Laser (and detector) segments to every target, and the head's box, at one viewpoint.

    Parameters
    ----------
    scene : Scene
    sensor : Sensor
    pose : (6|7,) float
    targets : (k, 3) float, mm
    exclude_tol_mm : float, mm, optional
        ``scene.exclude_tol_mm`` by default.
    backend : {"fcl", "embree"}
    head_inflate_mm : float, mm
        Clearance asked of the head's box.

    Returns
    -------
    ViewCheck
    """
    q = np.asarray(targets, dtype=float)
    if q.ndim != 2 or q.shape[1] != 3 or not np.all(np.isfinite(q)):
        raise PlanningError(f"check_view: targets: expected finite (k, 3), got {q.shape}")
    pose = _pose_rows(pose, 1, "check_view")
    tol = scene.exclude_tol_mm if exclude_tol_mm is None else float(exclude_tol_mm)
    sight = sightlines(scene, backend)
    centers, detectors = _sources(sensor, pose)
    laser = sight.blocked(*sight_segments(centers[0], q, tol))
    if detectors is not None:
        detector = sight.blocked(*sight_segments(detectors[0], q, tol))
    else:
        detector = np.zeros(q.shape[0], dtype=bool)
    contacts = scene.head_contacts(sensor, pose[0], head_inflate_mm)
    return ViewCheck(laser, detector, tuple(c.object_index for c in contacts))


def blocked_points(scene: Scene, poses: np.ndarray, points: np.ndarray, face_ids: np.ndarray | None = None,
                   exclude_tol_mm: float | None = None, *, sensor=None, backend: str = "embree") -> np.ndarray:
    """Which points a viewpoint's laser cannot reach (batched over points).

    Parameters
    ----------
    scene : Scene
    poses : (6|7,) or (m, 6|7) float
        One viewpoint for all points, or one per point (a scanning sensor's
        pose shifted into each point's laser plane).
    points : (m, 3) float, mm
    face_ids : (m,) int, optional
        The part face each point lies on. Where given, a first crossing on that
        same face within ``4 exclude_tol_mm`` of the point is looked past (the
        segment is cast again from just beyond it), so the face's own chords
        never hide its points while any other face there still does.
    exclude_tol_mm : float, mm, optional
        ``scene.exclude_tol_mm`` by default.
    sensor : Sensor, optional
        Where given and it has a detector offset, the detector's return segments
        are checked as well.
    backend : {"embree", "fcl"}

    Returns
    -------
    (m,) bool
    """
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or not np.all(np.isfinite(pts)):
        raise PlanningError(f"blocked_points: points: expected finite (m, 3), got {pts.shape}")
    m = pts.shape[0]
    rows = _pose_rows(poses, m, "blocked_points")
    if face_ids is not None:
        face_ids = np.asarray(face_ids)
        if face_ids.shape != (m,):
            raise PlanningError(f"blocked_points: face_ids: expected ({m},), got {face_ids.shape}")
    tol = scene.exclude_tol_mm if exclude_tol_mm is None else float(exclude_tol_mm)
    sight = sightlines(scene, backend)
    centers, detectors = _sources(sensor, np.ascontiguousarray(rows))
    out = np.zeros(m, dtype=bool)
    for source in (centers, detectors):
        if source is None:
            continue
        starts, ends = sight_segments(source, pts, tol)
        if face_ids is None:
            out |= sight.blocked(starts, ends)
            continue
        hits = sight.hits(starts, ends)
        on_part = (hits.object_index == 0) & (hits.triangle >= 0)
        hit_face = np.full(m, -1)
        hit_face[on_part] = scene.face_ids[hits.triangle[on_part]]
        own = hits.blocked & (hit_face == face_ids) & (hits.distance_mm <= 3.0 * tol)
        again = np.flatnonzero(own)
        blocked = hits.blocked.copy()
        if again.size:
            restart, _ = sight_segments(ends[again], hits.points[again], tol)
            blocked[again] = sight.blocked(restart, ends[again])
        out |= blocked
    return out
