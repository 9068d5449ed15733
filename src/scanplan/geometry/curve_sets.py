"""Several NURBS curves evaluated together (The NURBS Book, A2.1, A2.2, A4.1).

Trim discretization evaluates the curves of a boundary round after round, a few
parameters of each at a time; one evaluation for all of them instead of one per
curve removes most of numpy's per-call cost, with the same floating-point
operations per point as :func:`scanplan.geometry.nurbs.curve_points`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.bspline_basis import _basis_values, _params
from scanplan.geometry.nurbs import NurbsCurve

#: parameters evaluated together by :meth:`CurveSet.points` (on hammer.iges's 47k-point refinement round
#: blocks of 4096 took 19 ms against 24 ms in one block)
_BLOCK = 4096

__all__ = ["CurveSet", "curve_breaks", "curve_points_many"]


def curve_points_many(curves: list[NurbsCurve], index: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Points of several curves at once: ``curves[index[i]](t[i])`` (The NURBS Book, A4.1).

    See :class:`CurveSet`, which keeps the layout for repeated calls.

    Parameters
    ----------
    curves : list of NurbsCurve
        All of one dimension.
    index : (m,) int
        Curve of each parameter.
    t : (m,) float
        Parameters; clamped to each curve's domain.

    Returns
    -------
    points : (m, dim) float
    """
    return CurveSet(tuple(curves)).points(index, t)


def curve_breaks(curves: list[NurbsCurve]) -> list[np.ndarray]:
    """Per curve, its domain ends and the knots strictly inside (repeats kept): the parameters
    every polyline of the curve keeps, (b_i,) float each, found for all curves in one pass."""
    if not curves:
        return []
    sizes = np.array([c.knots.size for c in curves])
    knots = np.concatenate([c.knots for c in curves])
    end = np.cumsum(sizes)
    start = end - sizes
    degrees = np.array([c.degree for c in curves])
    t0, t1 = knots[start + degrees], knots[end - degrees - 1]  # U[p] and U[n]
    owner = np.repeat(np.arange(len(curves)), sizes)
    keep = (knots > t0[owner]) & (knots < t1[owner])
    # the first and last knot of each vector (never inside) make room for its domain ends
    values = knots.copy()
    values[start], values[end - 1] = t0, t1
    keep[start] = keep[end - 1] = True
    return np.split(values[keep], np.cumsum(np.bincount(owner[keep], minlength=len(curves)))[:-1])


def _span_limits_many(knots: np.ndarray, start: np.ndarray, degree: int) -> np.ndarray:
    """:func:`scanplan.geometry.bspline_basis._span_limits` of knot vectors of one degree laid end to end.

    ``start`` (k,) int are the vectors' offsets in ``knots``; returns (k, 4) float:
    per vector its first and last non-empty span ``p <= i < n`` with ``U[i] < U[i + 1]``
    and its domain ``[U[p], U[n]]``.
    """
    sizes = np.diff(np.append(start, knots.size))
    owner = np.repeat(np.arange(start.size), sizes)
    local = np.arange(knots.size) - start[owner]
    n = sizes - degree - 1
    nonempty = np.zeros(knots.size, dtype=bool)
    nonempty[:-1] = (local[:-1] >= degree) & (local[:-1] < n[owner[:-1]]) & (knots[:-1] < knots[1:])
    spans = np.flatnonzero(nonempty)
    of = owner[spans]
    first = spans[np.searchsorted(of, np.arange(start.size), side="left")] - start
    last = spans[np.searchsorted(of, np.arange(start.size), side="right") - 1] - start
    return np.column_stack([first, last, knots[start + degree], knots[start + n]]).astype(float)


@dataclass(frozen=True, eq=False)
class CurveSet:
    """Several curves of one dimension, evaluated together (The NURBS Book, A2.1, A2.2, A4.1).

    Curves of one degree are laid end to end: their knot vectors and homogeneous
    control points are concatenated and every parameter reads its own curve's part,
    so each point comes out as :func:`curve_points` gives it (the same floating-point
    operations), with one pass of A2.2 and one gather per degree instead of one per
    curve.

    Parameters
    ----------
    curves : tuple of NurbsCurve
    """

    curves: tuple[NurbsCurve, ...]

    def __post_init__(self) -> None:
        dims = {c.dim for c in self.curves}
        if len(dims) > 1:
            raise GeometryError(f"CurveSet: expected curves of one dimension, got {sorted(dims)}")
        object.__setattr__(self, "curves", tuple(self.curves))

    @cached_property
    def _groups(self) -> dict[int, tuple]:
        """Per degree: member curves, knot keys, knot and control offsets, columns, limits."""
        degrees = np.array([c.degree for c in self.curves])
        groups = {}
        for p in np.unique(degrees):
            members = np.flatnonzero(degrees == p)
            curves = [self.curves[i] for i in members]
            knots = np.concatenate([c.knots for c in curves])
            # (curve, knot) pairs in lexicographic order, as complex numbers sort: A2.1 for all curves
            # in one search
            keys = np.repeat(np.arange(len(curves), dtype=float), [c.knots.size for c in curves]) + 1j * knots
            knot_start = np.cumsum([0] + [c.knots.size for c in curves])[:-1]
            ctrl = np.concatenate([c.control_points for c in curves])
            w = np.concatenate([c.weights for c in curves])[:, None]
            columns = np.ascontiguousarray(np.concatenate([ctrl * w, w], axis=1).T)  # (dim + 1, total n): Pw
            ctrl_start = np.cumsum([0] + [c.weights.size for c in curves])[:-1]
            limits = _span_limits_many(knots, knot_start, int(p))  # first span, last span, t0, t1
            groups[int(p)] = (members, knots, keys, knot_start, columns, ctrl_start, limits)
        return groups

    @cached_property
    def _membership(self) -> tuple[np.ndarray, np.ndarray]:
        """Per curve, (n,) int each: the number of its degree's group (in :attr:`_groups` order) and its place there."""
        group_of = np.empty(len(self.curves), dtype=np.intp)
        position = np.empty(len(self.curves), dtype=np.intp)
        for g, (members, *_) in enumerate(self._groups.values()):
            group_of[members] = g
            position[members] = np.arange(members.size)
        return group_of, position

    def points(self, index: np.ndarray, t: np.ndarray) -> np.ndarray:
        """Points ``curves[index[i]](t[i])``, (m, dim).

        Parameters
        ----------
        index : (m,) int
        t : (m,) float
            Clamped to each curve's domain.
        """
        t = _params(t, "CurveSet.points")
        index = np.asarray(index)
        if index.shape != t.shape or not np.issubdtype(index.dtype, np.integer):
            raise GeometryError(
                f"CurveSet.points: expected integer indices of shape {t.shape}, got {index.dtype} {index.shape}"
            )
        if index.size and (index.min() < 0 or index.max() >= len(self.curves)):
            raise GeometryError(f"CurveSet.points: indices must lie in [0, {len(self.curves) - 1}]")
        if not self.curves:
            return np.zeros((0, 3))
        groups = self._groups
        if len(groups) == 1:
            (p, group), = groups.items()
            return self._blocks(group, index, t, p)
        out = np.empty((t.size, self.curves[0].dim))
        group_of, position = self._membership
        in_group = group_of[index]
        for g, (p, group) in enumerate(groups.items()):
            rows = np.flatnonzero(in_group == g)
            if rows.size:
                out[rows] = self._blocks(group, position[index[rows]], t[rows], p)
        return out

    @classmethod
    def _blocks(cls, group: tuple, which: np.ndarray, t: np.ndarray, p: int) -> np.ndarray:
        """:meth:`_group_points` in blocks of ``_BLOCK`` parameters (each block's arrays stay in cache)."""
        if t.size <= _BLOCK:
            return cls._group_points(group, which, t, p)
        return np.concatenate([
            cls._group_points(group, which[i : i + _BLOCK], t[i : i + _BLOCK], p) for i in range(0, t.size, _BLOCK)
        ])

    @staticmethod
    def _group_points(group: tuple, which: np.ndarray, t: np.ndarray, p: int) -> np.ndarray:
        """Points of curves of degree ``p``; ``which`` (m,) indexes the group's curves."""
        _, knots, keys, knot_start, columns, ctrl_start, limits = group
        t = np.minimum(np.maximum(t, limits[which, 2]), limits[which, 3])
        local = np.searchsorted(keys, which + 1j * t, side="right") - knot_start[which]  # U[span] <= t < U[span + 1]
        span = np.minimum(np.maximum(local - 1, limits[which, 0].astype(np.intp)), limits[which, 1].astype(np.intp))
        nders = _basis_values(knots, p, span + knot_start[which], t)  # (p + 1, m)
        gathered = columns.take((span - p + ctrl_start[which])[None, :] + np.arange(p + 1)[:, None], axis=1)
        aw = nders[0, None, :] * gathered[:, 0]
        for a in range(1, p + 1):
            aw += nders[a, None, :] * gathered[:, a]
        return np.ascontiguousarray((aw[:-1] / aw[-1:]).T)
