"""Frames about surface normals: tangents and the ring of tilted directions."""

import numpy as np
import pytest

from scanplan.frames import tangent_frames, tilted_directions


@pytest.fixture
def normals():
    rng = np.random.default_rng(3)
    n = rng.normal(size=(200, 3))
    n[:3] = [[0, 0, 1], [1, 0, 0], [0, -1, 0]]  # the axes, where the helper vector switches
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def test_tangent_frames_are_right_handed_and_orthonormal(normals):
    a1, a2 = tangent_frames(normals)
    frame = np.stack([a1, a2, normals], axis=2)  # columns a1, a2, n
    assert np.allclose(np.einsum("nki,nkj->nij", frame, frame), np.eye(3), atol=1e-12)
    assert np.allclose(np.linalg.det(frame), 1.0, atol=1e-12)


@pytest.mark.parametrize("count", [3, 8])
def test_tilted_directions_are_at_the_tilt_and_equal_azimuths(normals, count):
    tilt = np.radians(35.0)
    dirs = tilted_directions(normals, tilt, count)
    assert len(dirs) == count + 1 and np.array_equal(dirs[0], normals)
    a1, a2 = tangent_frames(normals)
    azimuths = []
    for d in dirs[1:]:
        assert np.allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
        assert np.allclose(np.arccos(np.clip(np.sum(d * normals, axis=1), -1, 1)), tilt, atol=1e-7)
        azimuths.append(np.arctan2(np.sum(d * a2, axis=1), np.sum(d * a1, axis=1)))
    # about each normal, counter-clockwise from a1 in steps of 2 pi / count
    steps = np.mod(np.diff(np.array(azimuths), axis=0), 2 * np.pi)
    assert np.allclose(steps, 2 * np.pi / count, atol=1e-9)
    assert np.allclose(azimuths[0], 0.0, atol=1e-9)
