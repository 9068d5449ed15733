"""Boundary pieces of a face and their chaining into closed loops.

A piece is a polyline of one boundary curve in model space with its points'
analytic surface parameters (:mod:`scanplan.cad.faces` reads and maps them);
the pieces of a loop are chained end to end in model space, in whatever order
and direction the file lists them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scanplan.cad.trim_domains import _scale
from scanplan.errors import GeometryError


@dataclass
class _Piece:
    """A boundary piece: model-space points and their analytic surface parameters."""

    xyz: np.ndarray  # (k, 3)
    uv: np.ndarray  # (k, 2)


def _gap(a: np.ndarray, b: np.ndarray) -> float:
    """The distance of two points, as :func:`np.linalg.norm` of their difference gives it."""
    d = a - b
    return math.sqrt(d.dot(d))


def _least(values: list[float]) -> float:
    """The least of values as ``np.min`` finds it: NaN where one is NaN."""
    return math.nan if any(math.isnan(v) for v in values) else min(values)


def _nan_first(value: float) -> tuple[bool, float]:
    """A sort key that puts NaN before all numbers, as ``np.argmin`` takes it."""
    return (not math.isnan(value), value)


def _chain(pieces: list[_Piece], join_tol: float) -> _Piece:
    """Concatenate pieces into one closed loop, in whatever order and direction they come.

    Exporters list a boundary's curves in order, in reverse order (CATIA writes some
    composite curves backwards) or with reversed constituents; the loop is grown
    from the first piece by always taking the unused piece with an end nearest to
    the loop's current end (model space), reversed where needed.
    """
    pieces = [pc for pc in pieces if pc.xyz.shape[0] >= 2]
    if not pieces:
        raise GeometryError("a boundary loop with no curves")
    ends = np.array([[pc.xyz[0], pc.xyz[-1]] for pc in pieces]).reshape(-1, 3)  # start and stop of each piece
    # every end's distance to every end (the norm of their difference, summed in order), and
    # from every end to each piece's nearer end (np.minimum), for the choices below
    dist = np.sqrt(np.add.reduce(np.square(ends[:, None, :] - ends[None, :, :]), axis=-1))
    if np.isnan(dist).any():  # np.min and np.argmin take a NaN as the least
        least, key = _least, _nan_first
    else:
        least, key = min, float
    nearer = np.minimum(dist[:, 0::2], dist[:, 1::2]).tolist()
    dist = dist.tolist()
    first = pieces[0]
    rest = list(range(1, len(pieces)))
    if rest:
        # orient the first piece so that its end leads on to the nearest other piece
        if least(dist[0][2:]) < least(dist[1][2:]):
            first = _Piece(first.xyz[::-1], first.uv[::-1])
    xyz = [first.xyz]
    uv = [first.uv]
    end = first.xyz[-1]
    at = 1 if first is pieces[0] else 0  # the end of the loop so far, among the ends
    while rest:
        # the first piece with the nearest end, as np.argmin finds it
        candidates = [key(nearer[at][j]) for j in rest]
        k = min(range(len(rest)), key=candidates.__getitem__)
        j = rest.pop(k)
        pc = pieces[j]
        reverse = dist[at][2 * j + 1] < dist[at][2 * j]
        if reverse:
            pc = _Piece(pc.xyz[::-1], pc.uv[::-1])
        if _gap(pc.xyz[0], end) <= join_tol:
            xyz.append(pc.xyz[1:])
            uv.append(pc.uv[1:])
        else:
            xyz.append(pc.xyz)
            uv.append(pc.uv)
        end = pc.xyz[-1]
        at = 2 * j if reverse else 2 * j + 1
    xyz_all = np.concatenate(xyz)
    uv_all = np.concatenate(uv)
    if xyz_all.shape[0] > 2 and _gap(xyz_all[-1], xyz_all[0]) <= join_tol:
        xyz_all, uv_all = xyz_all[:-1], uv_all[:-1]
    return _Piece(xyz_all, uv_all)


def _chained(pieces: list[_Piece | None], tolerance: float, scale: float) -> tuple[_Piece | None, float]:
    """One loop of a face chained (:func:`_chain`), None when it has no pieces, and the
    model scale of the face's loops so far (``scale`` and this loop's bounding box);
    pieces join within 1e3 times the chordal tolerance or 1e-4 of that scale."""
    pieces = [pc for pc in pieces if pc is not None]
    if not pieces:
        return None, scale
    scale = max(scale, _scale(np.vstack([pc.xyz for pc in pieces])))
    return _chain(pieces, join_tol=max(1e3 * tolerance, 1e-4 * scale)), scale
