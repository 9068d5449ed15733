"""Transformation matrices of IGES entities (Transformation Matrix Entity, Type 124).

Every IGES entity may point, through field 7 of its directory entry, to a 124
entity that maps its definition space into model space (IGES 5.3, Directory Entry
field 7, and the Transformation Matrix Entity, Type 124). The 124 holds a 3 x 4 matrix
``[R | T]`` read row by row::

    R11 R12 R13 T1  R21 R22 R23 T2  R31 R32 R33 T3

and maps a point ``x`` to ``R x + T``. A 124 may itself point to another 124 in its
own directory entry; the matrices then compose from the inside out: the entity's
own 124 acts first and the 124 it points to acts on the result, so the composite is
``M = M_outer @ M_inner`` in homogeneous 4 x 4 form. Forms 0 (rotation, det R = +1)
and 1 (reflection, det R = -1) are the geometric ones; forms 10, 11 and 12
(Cartesian, cylindrical and spherical coordinate systems of finite-element data)
carry the same ``[R | T]`` placement and are read the same way.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING

import numpy as np

from scanplan.errors import GeometryError

if TYPE_CHECKING:
    from scanplan.cad.sections import IgesFile

__all__ = ["TRANSFORM_FORMS", "apply_transform", "apply_to_vectors", "entity_transform", "matrix_of_124"]

#: Form numbers of the Transformation Matrix Entity that this module reads.
TRANSFORM_FORMS = (0, 1, 10, 11, 12)

#: Largest deviation of ``R^T R`` from the identity accepted silently for forms 0 and 1.
_ORTHONORMAL_TOLERANCE = 1e-6

#: The twelve parameters of the identity ``[I | 0]``, row by row: what defaulted ones read as.
_IDENTITY_ROWS = (1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0)
_IDENTITY_3 = np.eye(3)
_IDENTITY_3.setflags(write=False)


def matrix_of_124(iges: IgesFile, de: int) -> np.ndarray:
    """The matrix of one Transformation Matrix Entity (Type 124), not chained.

    Parameters
    ----------
    iges : IgesFile
    de : int
        DE number of the 124 entity.

    Returns
    -------
    (4, 4) float
        Homogeneous matrix ``[[R, T], [0, 0, 0, 1]]``.

    Raises
    ------
    IgesError
        When ``de`` is not a 124, has a form other than 0, 1, 10, 11 or 12, or lacks
        one of its twelve parameters.

    Notes
    -----
    A defaulted (empty) parameter reads as the identity's value: 1 on the diagonal
    of ``R``, 0 elsewhere. For forms 0 and 1 a rotation part that is not orthonormal
    (``|R^T R - I| > 1e-6``) or whose determinant has the wrong sign raises a
    ``UserWarning`` and is used as written.
    """
    entry = iges.entries.get(de)
    if entry is None:
        raise iges.error(f"transformation matrix pointer {de} names no directory entry")
    if entry.entity_type != 124:
        raise iges.error(
            f"expected a transformation matrix (type 124) at DE {de}, got type {entry.entity_type}", entity=de
        )
    if entry.form not in TRANSFORM_FORMS:
        raise iges.error(
            f"transformation matrix form must be one of {TRANSFORM_FORMS}, got {entry.form}", entity=de
        )
    values = iges.parameters.get(de, ())
    if len(values) < 12:
        raise iges.error(f"transformation matrix needs 12 parameters, got {len(values)}", entity=de)
    raw = []
    for k in range(12):
        value = values[k]
        if value is None:
            raw.append(_IDENTITY_ROWS[k])
        elif isinstance(value, (int, float)) and not isinstance(value, bool):
            raw.append(float(value))
        else:
            raise iges.error(f"transformation matrix parameter {k + 1}: expected a number, got {value!r}", entity=de)
    if not all(map(math.isfinite, raw)):
        raise iges.error("transformation matrix has non-finite entries", entity=de)
    matrix = np.array([*raw, 0.0, 0.0, 0.0, 1.0]).reshape(4, 4)
    if entry.form in (0, 1):
        rot = matrix[:3, :3]
        deviation = float(np.abs(rot.T @ rot - _IDENTITY_3).max())
        expected_sign = 1.0 if entry.form == 0 else -1.0
        if deviation <= _ORTHONORMAL_TOLERANCE:
            # |det R| is then within 1e-5 of 1, and the triple product of the rows has its sign
            r11, r12, r13, _, r21, r22, r23, _, r31, r32, r33, _ = raw
            triple = r11 * (r22 * r33 - r23 * r32) - r12 * (r21 * r33 - r23 * r31) + r13 * (r21 * r32 - r22 * r31)
            if triple * expected_sign > 0:
                return matrix
        det = float(np.linalg.det(rot))
        if deviation > _ORTHONORMAL_TOLERANCE or det * expected_sign <= 0:
            warnings.warn(
                f"{iges.path}: transformation matrix DE {de} (form {entry.form}) is not "
                f"{'a rotation' if entry.form == 0 else 'a reflection'} (|R^T R - I| = {deviation:.3g}, "
                f"det R = {det:.6g}); used as written",
                UserWarning,
                stacklevel=3,
            )
    return matrix


def entity_transform(iges: IgesFile, de: int) -> np.ndarray:
    """The composite transformation that maps an entity's definition space to model space.

    Follows the chain from the entity's directory-entry transform pointer through 124
    entities that themselves point to further 124s (IGES 5.3, Transformation Matrix
    Entity, Type 124): ``M = M_k @ ... @ M_2 @ M_1`` where ``M_1`` is the 124 the entity
    points to and ``M_{i+1}`` the one ``M_i`` points to.

    Parameters
    ----------
    iges : IgesFile
    de : int
        DE number of any entity (for a 124, its own matrix is the first of the chain).

    Returns
    -------
    (4, 4) float
        Homogeneous matrix; the identity when the entity has no transform.

    Raises
    ------
    IgesError
        When ``de`` is not in the file, a pointer in the chain names a missing or
        non-124 entity, or the chain runs in a cycle (the error names the entity
        whose chain it is and the DE where the cycle closes).
    """
    entry = iges.entries.get(de)
    if entry is not None and entry.entity_type != 124 and not entry.transform:
        return np.eye(4)  # no chain to follow
    # the chain starts at the entity's 124 (itself, for a 124), and so does the memo: entities
    # that point to the same 124 share its composition (the errors name each entity, and
    # are not kept: they are raised again, from scratch, on every call)
    key = ("transform", de if entry is None or entry.entity_type == 124 else int(entry.transform))
    kept = iges.decoded.get(key)
    if kept is None:
        failure = None
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            try:
                matrix = _entity_transform(iges, de)
            except Exception as exc:  # raised again below, after the warnings
                failure = exc
        notes = tuple((w.message, w.category) for w in caught)
        if failure is not None:
            for message, category in notes:
                warnings.warn(message, category, stacklevel=2)
            raise failure
        kept = iges.decoded[key] = (matrix, notes)
    matrix, notes = kept
    for message, category in notes:  # the warnings of the first composition, on every call
        warnings.warn(message, category, stacklevel=2)
    return matrix.copy()


def _entity_transform(iges: IgesFile, de: int) -> np.ndarray:
    """:func:`entity_transform` without the memo."""
    entry = iges.entries.get(de)
    if entry is None:
        raise iges.error(f"no directory entry {de}")
    current = de if entry.entity_type == 124 else int(entry.transform)
    matrix = np.eye(4)
    seen: list[int] = []
    while current:
        if current < 0:
            raise iges.error(f"negative transformation matrix pointer {current}", entity=de)
        if current in seen:
            chain = " -> ".join(str(s) for s in [*seen, current])
            raise iges.error(f"transformation matrices point to each other in a cycle ({chain})", entity=de)
        seen.append(current)
        matrix = matrix_of_124(iges, current) @ matrix
        current = int(iges.entries[current].transform)
    return matrix


def _check_matrix(matrix: np.ndarray) -> np.ndarray:
    m = np.asarray(matrix, dtype=float)
    if m.shape == (3, 4):
        m = np.vstack([m, [0.0, 0.0, 0.0, 1.0]])
    if m.shape != (4, 4):
        raise GeometryError(f"transform: expected a (4, 4) or (3, 4) matrix, got shape {m.shape}")
    return m


def apply_transform(matrix: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Map points by an affine ``[R | T]`` matrix.

    Parameters
    ----------
    matrix : (4, 4) or (3, 4) float
        Homogeneous transform; the bottom row of a (4, 4) matrix is ignored.
    points : (m, 3) or (m, 2) float
        Points; 2D points are taken in the plane z = 0 and come back as 2D (the z of
        the transformed point dropped).

    Returns
    -------
    (m, 3) or (m, 2) float
        ``R p + T`` for each point, in the input's dimension.
    """
    m = _check_matrix(matrix)
    pts = np.asarray(points, dtype=float)
    single = pts.ndim == 1
    pts = np.atleast_2d(pts)
    if pts.ndim != 2 or pts.shape[1] not in (2, 3):
        raise GeometryError(f"apply_transform: expected (m, 3) or (m, 2) points, got shape {np.shape(points)}")
    dim = pts.shape[1]
    p3 = pts if dim == 3 else np.column_stack([pts, np.zeros(pts.shape[0])])
    out = p3 @ m[:3, :3].T + m[:3, 3]
    out = out[:, :dim]
    return out[0] if single else out


def apply_to_vectors(matrix: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Map direction vectors by the linear part ``R`` of an affine matrix (no translation).

    Parameters
    ----------
    matrix : (4, 4) or (3, 4) float
    vectors : (m, 3) or (3,) float

    Returns
    -------
    (m, 3) or (3,) float
        ``R d`` for each vector.
    """
    m = _check_matrix(matrix)
    vec = np.asarray(vectors, dtype=float)
    if vec.shape[-1] != 3:
        raise GeometryError(f"apply_to_vectors: expected (m, 3) vectors, got shape {vec.shape}")
    return vec @ m[:3, :3].T
