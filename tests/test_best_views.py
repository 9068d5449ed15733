"""Keeping, where trajectories overlap, the points of the one predicted to measure each cell best."""

from __future__ import annotations

import numpy as np
import pytest

from scanplan.cloud import PointCloud
from scanplan.errors import ScanplanError
from scanplan.evaluation import best_view_points


def strip(x0, x1, traj, sigma, face=1, step=0.05):
    """Points on the plane z = 0 over x0 <= x < x1, 0 <= y < 2, all of one trajectory."""
    x, y = np.meshgrid(np.arange(x0, x1 - 1e-9, step) + step / 2, np.arange(0.0, 2.0, step) + step / 2, indexing="ij")
    pts = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    n = pts.shape[0]
    return pts, np.full(n, face), np.full(n, traj), np.full(n, sigma)


def cloud_of(*strips):
    pts, face, traj, sigma = (np.concatenate(a) for a in zip(*strips))
    return PointCloud(pts, face_id=face, trajectory_id=traj, sigma_mm=sigma, sensor_mm=pts + [0.0, 0.0, 200.0])


def test_overlap_keeps_the_better_trajectory_cell_by_cell():
    # trajectory 0 over x in [0, 2), trajectory 1 (better) over [1, 2); cells of 0.5 mm
    cloud = cloud_of(strip(0.0, 2.0, 0, 0.004), strip(1.0, 2.0, 1, 0.003))
    keep = best_view_points(cloud, np.ones(len(cloud), dtype=bool), cell_mm=0.5)
    x, traj = cloud.points_mm[:, 0], cloud.trajectory_id
    assert keep[(traj == 0) & (x < 1.0)].all()  # only trajectory 0 there
    assert not keep[(traj == 0) & (x >= 1.0)].any()  # trajectory 1 measures those cells better
    assert keep[traj == 1].all()


def test_a_cell_goes_to_the_least_mean_sigma_and_ties_to_the_lower_id():
    a = strip(0.0, 0.5, 0, 0.004)
    b = strip(0.0, 0.5, 1, 0.004)
    c = (a[0], a[1], np.full(a[0].shape[0], 2), np.where(a[0][:, 1] < 1.0, 0.002, 0.006))  # better in half the cells
    cloud = cloud_of(a, b, c)
    keep = best_view_points(cloud, np.ones(len(cloud), dtype=bool), cell_mm=0.5)
    traj, y = cloud.trajectory_id, cloud.points_mm[:, 1]
    assert keep[(traj == 2) & (y < 1.0)].all() and not keep[(traj == 2) & (y >= 1.0)].any()
    assert keep[(traj == 0) & (y >= 1.0)].all() and not keep[traj == 1].any()


def test_faces_and_the_given_selection_are_kept_apart():
    # the same place hit on two faces (a seam): each face's cell is decided on its own
    cloud = cloud_of(strip(0.0, 1.0, 0, 0.004, face=1), strip(0.0, 1.0, 1, 0.003, face=2))
    keep = best_view_points(cloud, np.ones(len(cloud), dtype=bool), cell_mm=0.5)
    assert keep.all()
    # points left out before stay out, and do not take part in the choice
    given = cloud.trajectory_id != 1
    cloud2 = cloud_of(strip(0.0, 1.0, 0, 0.004), strip(0.0, 1.0, 1, 0.003))
    keep2 = best_view_points(cloud2, given, cell_mm=0.5)
    assert np.array_equal(keep2, given)


def test_bad_input_is_refused():
    cloud = cloud_of(strip(0.0, 1.0, 0, 0.004))
    with pytest.raises(ScanplanError, match="keep"):
        best_view_points(cloud, np.ones(3, dtype=bool))
    with pytest.raises(ScanplanError, match="cell_mm"):
        best_view_points(cloud, np.ones(len(cloud), dtype=bool), cell_mm=0.0)
    bare = PointCloud(cloud.points_mm)
    with pytest.raises(ScanplanError, match="sigma_mm"):
        best_view_points(bare, np.ones(len(bare), dtype=bool))
