"""Registration of a measured cloud to the exact CAD model: point-to-plane ICP.

The iterative closest point scheme of Besl and McKay (1992) with the
point-to-plane error of Chen and Medioni (1992). With ``A`` the current
cloud-to-part transform, every iteration

1. moves a fixed subset of the cloud's points into the part frame,
   ``q_i = A p_i``;
2. finds each ``q_i``'s nearest point ``c_i`` on the exact trimmed faces and
   the surface normal ``n_i`` there (:func:`scanplan.model_distance.project_points`:
   seeded from dense samples, refined by Newton's method on the NURBS);
3. rejects pairs whose nearest point lies on a trim boundary (there the
   tangent plane is not the local model) and pairs farther than
   ``max(3 median, floor)``;
4. solves the linearized point-to-plane problem
   ``min sum_i ((q_i + w x q_i + t - c_i) . n_i)^2`` for a small rotation
   vector ``w`` and a translation ``t``, i.e. the 6 x 6 least-squares system
   with rows ``[q_i x n_i, n_i]`` and right-hand sides ``(c_i - q_i) . n_i``;
5. updates ``A <- [R(w) | t] A`` with ``R(w)`` the exact rotation of angle
   ``|w|`` about ``w`` (Rodrigues), until the update is below the tolerances.

The result is the part-to-cloud transform ``M = A^-1``: the part placed by
``M`` matches the cloud.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from scanplan.cloud import PointCloud
from scanplan.errors import GeometryError, ScanplanError

__all__ = ["Registration", "register", "rotation_vector_matrix", "pose_difference"]


@dataclass(frozen=True, eq=False)
class Registration:
    """The result of :func:`register`.

    Attributes
    ----------
    matrix : (4, 4) float
        Part-to-cloud rigid transform (the pose of the part in the cloud's frame), mm.
    rms_mm : float, mm
        Root mean square point-to-model distance of the inlier pairs at the end.
    mean_mm : float, mm
        Their mean distance.
    inliers : int
        Pairs used in the last iteration.
    points : int
        Points of the subset used.
    iterations : int
    converged : bool
        The last update was below the tolerances.
    """

    matrix: np.ndarray
    rms_mm: float
    mean_mm: float
    inliers: int
    points: int
    iterations: int
    converged: bool

    def to_json(self) -> dict:
        return {
            "matrix": [[float(x) for x in row] for row in self.matrix],
            "rms_mm": self.rms_mm, "mean_mm": self.mean_mm, "inliers": self.inliers, "points": self.points,
            "iterations": self.iterations, "converged": self.converged,
        }


def rotation_vector_matrix(w: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues' formula): angle ``|w|`` rad about ``w``.

    Parameters
    ----------
    w : (3,) float, rad

    Returns
    -------
    (3, 3) float
    """
    w = np.asarray(w, dtype=float)
    angle = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if angle < 1e-12:
        return np.eye(3) + k
    k /= angle
    return np.eye(3) + math.sin(angle) * k + (1.0 - math.cos(angle)) * (k @ k)


def pose_difference(a: np.ndarray, b: np.ndarray, point_mm: np.ndarray | None = None) -> tuple[float, float]:
    """Rotation angle (degrees) of ``a^-1 b`` and the distance (mm) it moves a point.

    Parameters
    ----------
    a, b : (4, 4) float
        Rigid transforms.
    point_mm : (3,) float, optional
        Where the translation is measured (the origin by default), in the frame ``a`` and ``b`` act on.
    """
    rel = np.linalg.inv(np.asarray(a, float)) @ np.asarray(b, float)
    cos = np.clip((np.trace(rel[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    p = np.zeros(3) if point_mm is None else np.asarray(point_mm, float)
    moved = rel[:3, :3] @ p + rel[:3, 3]
    return float(np.degrees(np.arccos(cos))), float(np.linalg.norm(moved - p))


def _rigid(matrix: Any, what: str) -> np.ndarray:
    from scanplan.frames import rigid_motion

    return rigid_motion(matrix, what)


def register(
    cloud: PointCloud | np.ndarray,
    part,
    *,
    initial: np.ndarray | None = None,
    part_mesh: Any = None,
    index: Any = None,
    max_points: int = 4000,
    max_iter: int = 60,
    tol_mm: float = 1e-7,
    floor_mm: float = 0.05,
    seed: int = 0,
) -> Registration:
    """Register a measured cloud to a part's exact model by point-to-plane ICP (module docstring).

    Parameters
    ----------
    cloud : PointCloud or (n, 3) float, mm
    part : scanplan.cad.part.Part
        In its own frame.
    initial : (4, 4) float, optional
        Rough part-to-cloud pose to start from (identity by default).
    part_mesh : PartMesh, optional
        Tessellation of the part in its own frame (made when neither it nor ``index`` is given).
    index : ModelIndex, optional
        Samples of the part in its own frame (:func:`scanplan.model_distance.model_index`).
    max_points : int
        Size of the random subset of the cloud used in every iteration.
    max_iter : int
    tol_mm : float, mm
        Convergence: the update moves no subset point by more than this.
    floor_mm : float, mm
        Pairs closer than this are never rejected as outliers.
    seed : int
        Seed of the subset.

    Returns
    -------
    Registration

    Raises
    ------
    ScanplanError
        Fewer than 6 usable pairs (the cloud is not near the part from the initial pose).
    """
    from scanplan.model_distance import model_index, project_points

    pts = cloud.points_mm if isinstance(cloud, PointCloud) else np.asarray(cloud, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or pts.shape[0] < 6 or not np.all(np.isfinite(pts)):
        raise GeometryError(f"register: expected at least 6 finite points of shape (n, 3), got {np.shape(pts)}")
    for name, value in (("max_points", max_points), ("max_iter", max_iter)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ScanplanError(f"register: {name}: expected an integer >= 1, got {value!r}")
    start = np.eye(4) if initial is None else _rigid(initial, "register: initial")
    if index is None:
        mesh = part_mesh if part_mesh is not None else part.tessellate(1e-3 * part.diagonal_mm)
        index = model_index(part.faces, mesh)
    rng = np.random.default_rng(seed)
    chosen = rng.choice(pts.shape[0], max_points, replace=False) if pts.shape[0] > max_points else np.arange(pts.shape[0])
    sub = pts[chosen]
    a = np.linalg.inv(start)  # cloud to part
    converged = False
    iterations = 0
    stats = (math.nan, math.nan, 0)
    for iterations in range(1, max_iter + 1):
        q = sub @ a[:3, :3].T + a[:3, 3]
        proj = project_points(index, q)
        d = proj.distance_mm
        usable = ~proj.on_boundary & np.all(np.isfinite(proj.normal), axis=1)
        limit = max(3.0 * float(np.median(d[usable])), floor_mm) if usable.any() else 0.0
        keep = usable & (d <= limit)
        if np.count_nonzero(keep) < 6:
            raise ScanplanError(
                f"register: only {np.count_nonzero(keep)} usable point pairs; the cloud is not near the part "
                "from the initial pose (give --initial)"
            )
        qk, ck, nk = q[keep], proj.closest_mm[keep], proj.normal[keep]
        stats = (float(np.sqrt(np.mean(d[keep] ** 2))), float(np.mean(d[keep])), int(np.count_nonzero(keep)))
        centre = qk.mean(axis=0)  # rotate about the centroid: better conditioned
        rel = qk - centre
        jac = np.column_stack([np.cross(rel, nk), nk])
        rhs = np.einsum("ij,ij->i", ck - qk, nk)
        scale = np.linalg.norm(jac, axis=0)
        scale[scale == 0] = 1.0
        x = np.linalg.lstsq(jac / scale, rhs, rcond=None)[0] / scale
        rot = rotation_vector_matrix(x[:3])
        step = np.eye(4)
        step[:3, :3] = rot
        step[:3, 3] = centre - rot @ centre + x[3:]
        a = step @ a
        moved = float(np.max(np.linalg.norm(rel @ (rot - np.eye(3)).T + x[3:], axis=1)))
        if moved < tol_mm:
            converged = True
            break
    return Registration(np.linalg.inv(a), stats[0], stats[1], stats[2], int(sub.shape[0]), iterations, converged)
