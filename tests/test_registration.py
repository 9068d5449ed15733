"""Registration: point-to-plane ICP recovers known poses of a simulated cloud of a real part.

Truth: the pose the test applies to a noise-free simulated cloud of the freeform
hood (no symmetry: a tilted, crowned top with a hole and a cut-out), and
scipy's rotation-vector conversion.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from scanplan.cad.part import load_part
from scanplan.errors import GeometryError
from scanplan.model_distance import model_index
from scanplan.frames import frame_from_axes, poses_from_frames
from scanplan.registration import pose_difference, register, rotation_vector_matrix
from scanplan.sensor import load_sensor
from scanplan.simulation import SimulationOptions, simulate_scans


@pytest.fixture(scope="module")
def hood_scan():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part("data/parts/freeform_hood.igs")
    mesh = part.tessellate(2.0)
    c = 0.5 * (part.bbox_mm[:3] + part.bbox_mm[3:])
    poses = []
    for k, b in enumerate([(0, 0, -1), (0.5, 0, -1), (-0.5, 0, -1), (0, 0.5, -1), (1, 0.2, -0.3), (-1, 0.1, -0.3),
                           (0.1, -1, -0.3)]):
        b = np.asarray(b, float) / np.linalg.norm(b)
        frame = frame_from_axes(b, np.cross(b, [0.3, 1.0, 0.1]))
        target = c + np.array([20 * np.cos(k), 15 * np.sin(k), 0.0])
        poses.append(poses_from_frames((target - 220 * b)[None], frame[None], 16.0)[0])
    sim = simulate_scans(load_sensor("nrcc"), np.array(poses), np.tile([-60.0, 60.0], (len(poses), 1)), part.faces,
                         mesh, options=SimulationOptions(noise=False, n_rays=64, profile_spacing_mm=2.0))
    return part, model_index(part.faces, mesh), sim


def random_pose(rng, angle_deg, shift_mm):
    axis = rng.normal(size=3)
    m = np.eye(4)
    m[:3, :3] = rotation_vector_matrix(np.radians(angle_deg) * axis / np.linalg.norm(axis))
    direction = rng.normal(size=3)
    m[:3, 3] = shift_mm * direction / np.linalg.norm(direction)
    return m


def test_rotation_vectors_match_scipy():
    rng = np.random.default_rng(0)
    for w in [*rng.normal(size=(5, 3)), np.array([1e-14, 0, 0]), np.zeros(3)]:
        np.testing.assert_allclose(rotation_vector_matrix(w), Rotation.from_rotvec(w).as_matrix(), atol=1e-13)


@pytest.mark.parametrize("seed", [1, 2])
def test_icp_recovers_a_known_pose(hood_scan, seed):
    part, index, sim = hood_scan
    assert len(sim.cloud) > 5000 and len(np.unique(sim.cloud.face_id)) >= 4
    rng = np.random.default_rng(seed)
    truth = random_pose(rng, 10.0, 10.0)
    cloud = sim.cloud.transformed(truth)
    reg = register(cloud, part, index=index, max_points=1500)
    assert reg.converged
    angle, _ = pose_difference(truth, reg.matrix)
    corners = np.array(np.meshgrid(*zip(part.bbox_mm[:3], part.bbox_mm[3:]), indexing="ij")).reshape(3, -1).T
    moved = corners @ (reg.matrix[:3, :3] - truth[:3, :3]).T + (reg.matrix[:3, 3] - truth[:3, 3])
    assert angle < 0.01
    assert np.linalg.norm(moved, axis=1).max() < 0.01  # anywhere on the part's bounding box
    assert reg.rms_mm < 1e-4 and reg.inliers > 0.8 * reg.points


def test_register_checks_its_inputs(hood_scan):
    part, index, sim = hood_scan
    with pytest.raises(GeometryError, match="4x4"):
        register(sim.cloud, part, index=index, initial=np.eye(3))
    with pytest.raises(GeometryError, match="rigid"):
        register(sim.cloud, part, index=index, initial=np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(GeometryError, match="at least 6"):
        register(np.zeros((3, 3)), part, index=index)
