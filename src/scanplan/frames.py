"""Viewpoint frames: z-y-z Euler angles and rotation matrices.

A viewpoint is ``(x, y, z, phi, theta, psi[, gamma])``: the position of the
laser's projection centre in the part frame (mm) and intrinsic z-y-z Euler
angles (degrees), ``R = Rz(phi) Ry(theta) Rz(psi)`` (equation 2 of
``formulations/viewpoint_nlp.md``). The columns of ``R`` are the travel axis
``t``, the sweep axis ``s`` and the boresight ``b`` (equation 1), with
``t x s = b``.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import GeometryError

__all__ = [
    "rotation_zyz",
    "euler_zyz",
    "viewpoint_frames",
    "frame_from_axes",
    "poses_from_frames",
    "tangent_frames",
    "tilted_directions",
]

_SINGULAR = 1e-12


def rotation_zyz(phi_deg, theta_deg, psi_deg) -> np.ndarray:
    """Rotation matrices of intrinsic z-y-z Euler angles (equation 2).

    Parameters
    ----------
    phi_deg, theta_deg, psi_deg : (...) float, degrees
        Broadcast together.

    Returns
    -------
    (..., 3, 3) float
        ``Rz(phi) Ry(theta) Rz(psi)``; columns ``t, s, b``.
    """
    phi, theta, psi = np.broadcast_arrays(
        *(np.radians(np.asarray(a, dtype=float)) for a in (phi_deg, theta_deg, psi_deg))
    )
    c1, s1 = np.cos(phi), np.sin(phi)
    c2, s2 = np.cos(theta), np.sin(theta)
    c3, s3 = np.cos(psi), np.sin(psi)
    rot = np.empty(phi.shape + (3, 3))
    rot[..., 0, 0] = c1 * c2 * c3 - s1 * s3
    rot[..., 0, 1] = -c1 * c2 * s3 - s1 * c3
    rot[..., 0, 2] = c1 * s2
    rot[..., 1, 0] = s1 * c2 * c3 + c1 * s3
    rot[..., 1, 1] = -s1 * c2 * s3 + c1 * c3
    rot[..., 1, 2] = s1 * s2
    rot[..., 2, 0] = -s2 * c3
    rot[..., 2, 1] = s2 * s3
    rot[..., 2, 2] = c2
    return rot


def euler_zyz(rot: np.ndarray) -> np.ndarray:
    """Intrinsic z-y-z Euler angles of rotation matrices (inverse of equation 2).

    ``theta`` is in [0, 180]; ``phi`` and ``psi`` in (-180, 180]. Where the
    boresight is along ``+-z`` (``theta`` = 0 or 180) only ``phi +- psi`` is
    defined and ``psi`` is set to 0.

    Parameters
    ----------
    rot : (..., 3, 3) float
        Rotation matrices.

    Returns
    -------
    (..., 3) float, degrees
        ``(phi, theta, psi)``.
    """
    rot = np.asarray(rot, dtype=float)
    if rot.shape[-2:] != (3, 3):
        raise GeometryError(f"euler_zyz: expected (..., 3, 3) matrices, got {rot.shape}")
    sin_theta = np.hypot(rot[..., 0, 2], rot[..., 1, 2])
    theta = np.arctan2(sin_theta, rot[..., 2, 2])
    regular = sin_theta > _SINGULAR
    phi_regular = np.arctan2(rot[..., 1, 2], rot[..., 0, 2])
    psi_regular = np.arctan2(rot[..., 2, 1], -rot[..., 2, 0])
    # theta = 0: R = Rz(phi + psi); theta = 180: R = Rz(phi - psi) Ry(180). psi := 0.
    up = rot[..., 2, 2] > 0
    phi_singular = np.where(
        up,
        np.arctan2(rot[..., 1, 0], rot[..., 0, 0]),
        np.arctan2(-rot[..., 1, 0], -rot[..., 0, 0]),
    )
    phi = np.where(regular, phi_regular, phi_singular)
    psi = np.where(regular, psi_regular, 0.0)
    return np.degrees(np.stack([phi, theta, psi], axis=-1))


def viewpoint_frames(poses: np.ndarray) -> np.ndarray:
    """Sensor frames of viewpoints (equations 1 and 2).

    Parameters
    ----------
    poses : (n, 6) or (n, 7) float
        ``x, y, z`` in mm, ``phi, theta, psi`` (and ``gamma``) in degrees.

    Returns
    -------
    (n, 3, 3) float
        Rotation matrices; columns travel ``t``, sweep ``s``, boresight ``b``.
    """
    poses = np.asarray(poses, dtype=float)
    if poses.ndim != 2 or poses.shape[1] not in (6, 7):
        raise GeometryError(f"viewpoint_frames: expected poses (n, 6) or (n, 7), got {poses.shape}")
    return rotation_zyz(poses[:, 3], poses[:, 4], poses[:, 5])


def frame_from_axes(boresight: np.ndarray, sweep: np.ndarray) -> np.ndarray:
    """Right-handed sensor frame from a boresight and a sweep direction.

    The sweep direction is made perpendicular to the boresight (Gram-Schmidt)
    and the travel axis is ``t = s x b``.

    Parameters
    ----------
    boresight : (3,) float
        Beam direction, any length > 0.
    sweep : (3,) float
        Direction of the laser line, not parallel to the boresight.

    Returns
    -------
    (3, 3) float
        Columns ``t, s, b``.
    """
    b = np.asarray(boresight, dtype=float).reshape(3)
    s = np.asarray(sweep, dtype=float).reshape(3)
    nb = np.linalg.norm(b)
    if not np.isfinite(nb) or nb <= _SINGULAR:
        raise GeometryError(f"frame_from_axes: expected a non-zero boresight, got {b}")
    b = b / nb
    s = s - np.dot(s, b) * b
    ns = np.linalg.norm(s)
    if not np.isfinite(ns) or ns <= 1e-9:
        raise GeometryError("frame_from_axes: the sweep direction is parallel to the boresight")
    s = s / ns
    return np.column_stack([np.cross(s, b), s, b])


def poses_from_frames(positions: np.ndarray, frames: np.ndarray, gamma_deg=None) -> np.ndarray:
    """Pose vectors of positions and frames (inverse of :func:`viewpoint_frames`).

    Parameters
    ----------
    positions : (n, 3) float, mm
    frames : (n, 3, 3) float
        Rotation matrices, columns ``t, s, b``.
    gamma_deg : float or (n,) float, degrees, optional
        Sweep angles; when given the poses have 7 columns.

    Returns
    -------
    (n, 6) or (n, 7) float
    """
    positions = np.asarray(positions, dtype=float).reshape(-1, 3)
    angles = euler_zyz(np.asarray(frames, dtype=float).reshape(-1, 3, 3))
    parts = [positions, angles]
    if gamma_deg is not None:
        parts.append(np.broadcast_to(np.asarray(gamma_deg, dtype=float), (positions.shape[0],))[:, None])
    return np.hstack(parts)


def rigid_motion(matrix, what: str) -> np.ndarray:
    """A 4x4 rigid motion, validated: finite, orthonormal rotation with det +1, last row 0 0 0 1.

    Raises
    ------
    GeometryError
        Naming ``what`` and what is wrong.
    """
    from scanplan.errors import GeometryError

    m = np.asarray(matrix, dtype=float)
    if m.shape != (4, 4) or not np.all(np.isfinite(m)):
        raise GeometryError(f"{what}: expected a finite 4x4 matrix, got shape {m.shape}")
    rot = m[:3, :3]
    if not np.allclose(rot.T @ rot, np.eye(3), atol=1e-6) or np.linalg.det(rot) <= 0 or not np.allclose(m[3], [0, 0, 0, 1]):
        raise GeometryError(f"{what}: expected a rigid motion (orthonormal rotation, det +1, last row 0 0 0 1)")
    return m


def tangent_frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit tangents ``(a1, a2)`` per normal, with ``(a1, a2, n)`` right-handed.

    Parameters
    ----------
    normals : (n, 3) float
        Unit normals.

    Returns
    -------
    a1, a2 : (n, 3) float
    """
    helper = np.where(np.abs(normals[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    a1 = np.cross(normals, helper)
    a1 /= np.linalg.norm(a1, axis=1, keepdims=True)
    return a1, np.cross(normals, a1)


def tilted_directions(normals: np.ndarray, tilt_rad: float, count: int = 8) -> list[np.ndarray]:
    """The normals, then ``count`` unit directions tilted from them by ``tilt_rad`` at equal azimuths.

    Parameters
    ----------
    normals : (n, 3) float
        Unit normals.
    tilt_rad : float, radians
    count : int
        Azimuths, from ``a1`` of :func:`tangent_frames` towards ``a2``.

    Returns
    -------
    list of ``count + 1`` (n, 3) float
    """
    a1, a2 = tangent_frames(normals)
    ring = [np.cos(tilt_rad) * normals + np.sin(tilt_rad) * (np.cos(a) * a1 + np.sin(a) * a2)
            for a in np.linspace(0.0, 2.0 * np.pi, count, endpoint=False)]
    return [normals] + ring
