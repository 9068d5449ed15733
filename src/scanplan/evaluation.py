"""Statistics of measured points' distances to the exact model, coverage, point selection.

A point's distance to the part and its face come from
:func:`scanplan.model_distance.project_points`; here they are summarised per
face and overall, each face's measured share of area is found, and the points
that belong to the surfaces of interest are picked (the paper's Figure 13).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from scanplan.cloud import PointCloud
from scanplan.errors import ScanplanError
from scanplan.model_distance import ModelIndex, Projection, assign_faces, model_index, project_points

__all__ = [
    "FaceStatistics",
    "Evaluation",
    "EvaluationOptions",
    "distance_statistics",
    "coverage",
    "beam_faces",
    "select_points",
    "best_view_points",
    "evaluate",
]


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

