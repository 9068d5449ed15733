"""Trimmed parameter domains: an outer loop and holes as closed uv polylines."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scanplan.errors import GeometryError


def polygon_signed_area(loop: np.ndarray) -> float:
    """Signed area of a closed polyline (shoelace formula); > 0 when counter-clockwise.

    Parameters
    ----------
    loop : (n, 2) float
        Vertices; the closing edge from the last vertex back to the first is implied.
    """
    x, y = loop[:, 0], loop[:, 1]
    return 0.5 * float(np.dot(x, np.concatenate((y[1:], y[:1]))) - np.dot(np.concatenate((x[1:], x[:1])), y))


def points_in_loops(uv: np.ndarray, loops: tuple[np.ndarray, ...]) -> np.ndarray:
    """Even-odd point-in-polygon test of points against a set of closed loops.

    A point is inside when a ray from it towards +u crosses the loop edges an
    odd number of times, counted over all loops together (so holes subtract).
    An edge from ``a`` to ``b`` meets the horizontal line through ``(u, v)``
    when ``min(a_v, b_v) <= v < max(a_v, b_v)``, at
    ``x = a_u + (v - a_v) / (b_v - a_v) (b_u - a_u)``, and is crossed when
    ``u < x``. With the points sorted by ``v``, the points an edge meets are
    one run of them, so the work grows with the number of (edge, point) pairs
    that meet rather than with edges times points.

    Parameters
    ----------
    uv : (m, 2) float
    loops : tuple of (n_k, 2) float

    Returns
    -------
    (m,) bool
    """
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    m = uv.shape[0]
    if m == 0 or not loops:
        return np.zeros(m, dtype=bool)
    a = np.vstack(loops)
    b = np.vstack([np.roll(loop, -1, axis=0) for loop in loops])
    order = np.argsort(uv[:, 1], kind="stable")
    v_sorted = uv[order, 1]
    start = np.searchsorted(v_sorted, np.minimum(a[:, 1], b[:, 1]), side="left")
    stop = np.searchsorted(v_sorted, np.maximum(a[:, 1], b[:, 1]), side="left")
    count = stop - start
    crossings = np.zeros(m, dtype=np.int64)
    edges = np.flatnonzero(count > 0)
    # the (edge, point) pairs, in batches of about 4 million
    group = (np.cumsum(count[edges]) - 1) // 4_000_000
    for g in np.unique(group):
        batch = edges[group == g]
        n = count[batch]
        e = np.repeat(batch, n)
        first = np.repeat(start[batch] - (np.cumsum(n) - n), n)
        p = order[first + np.arange(e.size)]
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t = (uv[p, 1] - a[e, 1]) / (b[e, 1] - a[e, 1])
            x_cross = a[e, 0] + t * (b[e, 0] - a[e, 0])
        crossings += np.bincount(p[uv[p, 0] < x_cross], minlength=m)
    return (crossings % 2).astype(bool)


@dataclass(frozen=True, eq=False)
class TrimmedDomain:
    """The region of a surface's parameter plane that belongs to a face.

    Parameters
    ----------
    outer : (n, 2) float
        Outer boundary, counter-clockwise, closing edge implied (last != first).
    holes : tuple of (m, 2) float
        Inner boundaries, clockwise, closing edge implied.
    tolerance_mm : float
        Bound on the model-space distance between the polylines (mapped through the
        surface) and the exact trimming curves they approximate.
    """

    outer: np.ndarray
    holes: tuple[np.ndarray, ...] = ()
    tolerance_mm: float = 0.0

    def __post_init__(self) -> None:
        outer, area = _clean_loop(np.asarray(self.outer, dtype=float), "outer loop")
        if area < 0:
            outer = outer[::-1].copy()
        holes = []
        for k, hole in enumerate(self.holes):
            hole, area = _clean_loop(np.asarray(hole, dtype=float), f"hole {k}")
            if area > 0:
                hole = hole[::-1].copy()
            holes.append(hole)
        for arr in [outer, *holes]:
            arr.setflags(write=False)
        object.__setattr__(self, "outer", outer)
        object.__setattr__(self, "holes", tuple(holes))
        object.__setattr__(self, "tolerance_mm", float(self.tolerance_mm))

    @classmethod
    def rectangle(cls, u0: float, u1: float, v0: float, v1: float) -> "TrimmedDomain":
        """The natural rectangle of an untrimmed surface."""
        return cls(np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1]], dtype=float))

    @property
    def loops(self) -> tuple[np.ndarray, ...]:
        """Outer loop followed by the holes."""
        return (self.outer, *self.holes)

    @cached_property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(u0, u1, v0, v1)`` of the outer loop."""
        lo = self.outer.min(axis=0)
        hi = self.outer.max(axis=0)
        return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])

    @cached_property
    def uv_area(self) -> float:
        """Area in the parameter plane (outer minus holes)."""
        return polygon_signed_area(self.outer) + sum(polygon_signed_area(h) for h in self.holes)

    def contains(self, uv: np.ndarray) -> np.ndarray:
        """Which parameter points lie inside the domain.

        Parameters
        ----------
        uv : (m, 2) float

        Returns
        -------
        (m,) bool
        """
        return points_in_loops(uv, self.loops)


def _clean_loop(loop: np.ndarray, what: str) -> tuple[np.ndarray, float]:
    """A loop without near-repeated consecutive vertices and closing repeat, C-contiguous,
    and its signed area (:func:`polygon_signed_area`); raises where it is not a loop."""
    if loop.ndim != 2 or loop.shape[1] != 2:
        raise GeometryError(f"{what}: expected an (n, 2) uv polyline, got shape {loop.shape}")
    if not np.all(np.isfinite(loop)):
        raise GeometryError(f"{what}: non-finite uv coordinates")
    # drop consecutive vertices closer than 1e-10 of the loop's extent, and the closing repeat
    eps = 1e-10 * (float(np.ptp(loop, axis=0).max()) if loop.size else 0.0)
    steps = np.abs(np.diff(loop, axis=0)).max(axis=1) if loop.shape[0] > 1 else np.zeros(0)
    near = steps <= eps
    if np.any(near):  # compare each vertex with the last one kept
        keep = np.ones(loop.shape[0], dtype=bool)
        last = 0
        near = near.tolist()
        for i in range(1, loop.shape[0]):
            if last == i - 1 and not near[last]:
                last = i  # the step from the kept predecessor is the comparison
            elif np.abs(loop[i] - loop[last]).max() <= eps:
                keep[i] = False
            else:
                last = i
        loop = loop[keep]
    # else every vertex is farther than eps from its predecessor, which is kept: all are kept
    while loop.shape[0] > 1 and np.abs(loop[0] - loop[-1]).max() <= eps:
        loop = loop[:-1]
    if loop.shape[0] < 3:
        raise GeometryError(f"{what}: a closed loop needs at least 3 distinct vertices, got {loop.shape[0]}")
    area = polygon_signed_area(loop)
    if abs(area) == 0.0:
        raise GeometryError(f"{what}: zero area")
    contiguous = np.ascontiguousarray(loop)
    return contiguous, area if contiguous is loop else polygon_signed_area(contiguous)
