"""A face's trim loops in its surface's parameter plane, made into a trimmed domain.

The loops come from :mod:`scanplan.cad.faces` chained end to end. Here points at a
parametric singularity (pole, apex) are spread along the pole line, loops are
unwrapped across periodic seams and cut where they wrap, a seam is moved off the
loops where it can be, loops that wind once around a periodic direction are closed
along the seam, and the loops are shifted into the surface's parameter range and
assembled into a :class:`~scanplan.geometry.trim.TrimmedDomain`.
"""

from __future__ import annotations

import math

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.trim import polygon_signed_area


def _scale(points: np.ndarray) -> float:
    """The diagonal of the points' bounding box (never zero)."""
    d = points.max(axis=0) - points.min(axis=0)
    return math.sqrt(d.dot(d)) + 1e-300  # np.linalg.norm(d), without its checks


def _singular_probes(sdef, uv: np.ndarray) -> np.ndarray:
    """Where :func:`_fix_singular` looks for a singularity: the loop's points moved by a
    millionth of the parameter range up and down in u, then up and down in v, stacked (4 n, 2)."""
    step_u, step_v = 1e-6 * _axis_span(sdef, 0, uv), 1e-6 * _axis_span(sdef, 1, uv)
    # adding a negated step (-0.0 for a zero one) is subtracting it, bit for bit
    steps = np.array([[step_u, 0.0], [-step_u, -0.0], [0.0, step_v], [-0.0, -step_v]])
    return (uv[None, :, :] + steps[:, None, :]).reshape(-1, 2)


def _fix_singular(sdef, uv: np.ndarray, scale: float, probes: np.ndarray | None = None) -> np.ndarray:
    """Spread points at a parametric singularity (pole, apex) along the pole line.

    At a pole one analytic parameter is undetermined; the point is replaced by two
    points carrying the previous and the next well-defined value of that parameter.
    ``probes`` are the model-space points of :func:`_singular_probes` where the
    caller evaluated them.
    """
    n0 = uv.shape[0]
    if probes is None:  # both directions' probes in one evaluation (the surface maps every point on its own)
        probes = sdef.points(_singular_probes(sdef, uv))
    for axis in (0, 1):
        if uv.shape[0] == n0:  # the loop is as probed
            plus = probes[2 * axis * n0 : (2 * axis + 1) * n0]
            minus = probes[(2 * axis + 1) * n0 : (2 * axis + 2) * n0]
        else:  # points were spread along a pole line in u
            du = np.zeros(2)
            du[axis] = 1e-6 * _axis_span(sdef, axis, uv)
            plus, minus = sdef.points(uv + du), sdef.points(uv - du)
        moved = np.sqrt(np.add.reduce(np.square(plus - minus), axis=1))  # np.linalg.norm, without its copy
        singular = moved < 1e-9 * scale
        if not np.any(singular) or np.all(singular):
            continue
        good = np.flatnonzero(~singular)
        out = []
        n = uv.shape[0]
        for i in range(n):
            if not singular[i]:
                out.append(uv[i])
                continue
            prev = good[good < i][-1] if np.any(good < i) else good[-1]
            nxt = good[good > i][0] if np.any(good > i) else good[0]
            a = uv[i].copy()
            b = uv[i].copy()
            a[axis] = uv[prev, axis]
            b[axis] = uv[nxt, axis]
            out.append(a)
            out.append(b)
        uv = np.array(out)
    return uv


def _axis_span(sdef, axis: int, uv: np.ndarray) -> float:
    period = sdef.period_u if axis == 0 else sdef.period_v
    if period:
        return float(period)
    lo, hi = (sdef.bounds[0], sdef.bounds[1]) if axis == 0 else (sdef.bounds[2], sdef.bounds[3])
    if np.isfinite(lo) and np.isfinite(hi) and hi > lo:
        return float(hi - lo)
    return float(np.ptp(uv[:, axis])) + 1.0


def _unwrap(uv: np.ndarray, period_u: float | None, period_v: float | None) -> np.ndarray:
    uv = uv.copy()
    if period_u:
        uv[:, 0] = np.unwrap(uv[:, 0], period=period_u)
    if period_v:
        uv[:, 1] = np.unwrap(uv[:, 1], period=period_v)
    return uv


def _winding(uv: np.ndarray, axis: int, period: float | None) -> int:
    """How many times a closed, unwrapped loop winds around a periodic direction."""
    if not period:
        return 0
    step = uv[0, axis] - uv[-1, axis]
    total = uv[-1, axis] - uv[0, axis] + (step - period * np.round(step / period))
    return int(np.round(total / period))


def _cut_wrapping(uv: np.ndarray, axis: int, period: float, start: float) -> np.ndarray:
    """A loop winding once around ``axis`` as an open path over ``[start, start + period]``.

    The loop is rotated to begin where it crosses ``start`` (mod period), the crossing
    point interpolated, and the path runs monotonically (in winding sense) to the same
    crossing one period later. Returned with increasing ``axis`` values.
    """
    closed = np.vstack([uv, uv[:1]])
    # make the closing step continuous
    step = closed[-1, axis] - closed[-2, axis]
    closed[-1, axis] = closed[-2, axis] + (step - period * np.round(step / period))
    if closed[-1, axis] < closed[0, axis]:
        closed = closed[::-1].copy()
    # extend over two turns so that every crossing of `start` is reachable
    two = np.vstack([closed[:-1], closed + [period if axis == 0 else 0.0, period if axis == 1 else 0.0]])
    x = two[:, axis]
    k = np.ceil((x[0] - start) / period)
    c = start + k * period
    i = int(np.searchsorted(x, c, side="left"))
    i = max(i, 1)
    j = int(np.searchsorted(x, c + period, side="left"))
    j = min(max(j, i + 1), two.shape[0] - 1)

    def interp(idx: int, value: float) -> np.ndarray:
        a, b = two[idx - 1], two[idx]
        s = 0.0 if b[axis] == a[axis] else (value - a[axis]) / (b[axis] - a[axis])
        return a + s * (b - a)

    path = np.vstack([interp(i, c), two[i:j], interp(j, c + period)])
    path[:, axis] -= k * period
    return path


class _SeamMap:
    """Analytic-to-NURBS parameters of a surface whose seam moved to ``c``.

    Values beyond the natural range's end ``b1`` are taken one period back, mapped,
    and pushed past the NURBS range's end by its length.
    """

    def __init__(self, base, axis: int, b1: float, period: float, nurbs_length: float) -> None:
        self.base, self.axis, self.b1, self.period, self.length = base, axis, b1, period, nurbs_length

    def __call__(self, uv: np.ndarray) -> np.ndarray:
        uv = np.asarray(uv, dtype=float)
        beyond = uv[:, self.axis] > self.b1
        shifted = uv.copy()
        shifted[beyond, self.axis] -= self.period
        out = self.base(shifted)
        out[beyond, self.axis] += self.length
        return out


def _moved_seam(surface, uv_map, sdef, axis: int, c: float):
    from scanplan.geometry.seams import rotate_closed

    b0, b1 = sdef.bounds[2 * axis], sdef.bounds[2 * axis + 1]
    d = surface.domain
    n0, n1 = d[2 * axis], d[2 * axis + 1]
    probe = np.zeros((1, 2))
    probe[0, axis] = c
    probe[0, 1 - axis] = 0.5 * (d[2 * (1 - axis)] + d[2 * (1 - axis) + 1])
    c_n = float(uv_map(probe)[0, axis]) if axis in (0, 1) else c
    rotated = rotate_closed(surface, axis, c_n)
    return rotated, _SeamMap(uv_map, axis, b1, b1 - b0, n1 - n0)


def _free_seam(loops: list[np.ndarray], axis: int, start: float, period: float) -> float:
    """A parameter value of a closed direction that no loop crosses (mod the period),
    as far as possible from the loops: where the seam can go."""
    cand = start + (np.arange(720) + 0.5) * period / 720
    covered = np.zeros(cand.size, dtype=bool)
    for lp in loops:
        lo, hi = lp[:, axis].min(), lp[:, axis].max()
        rel = np.mod(cand - lo, period)
        covered |= rel <= (hi - lo)
    if covered.all():
        raise GeometryError("the face covers the whole closed direction without winding around it")
    free = ~covered
    # the middle of the longest run of free candidates (circularly)
    idx = np.flatnonzero(free)
    runs = np.split(idx, np.flatnonzero(np.diff(idx) > 1) + 1)
    if len(runs) > 1 and runs[0][0] == 0 and runs[-1][-1] == cand.size - 1:
        runs = [np.concatenate([runs[-1], runs[0] + cand.size])] + runs[1:-1]
    best = max(runs, key=len)
    mid = best[len(best) // 2] % cand.size
    return float(cand[mid])


def _shift_above(loop: np.ndarray, axis: int, c: float, period: float) -> np.ndarray:
    """Shift a loop by whole periods so that it lies in ``[c, c + period]``."""
    out = loop.copy()
    out[:, axis] -= np.floor((out[:, axis].min() - c) / period) * period
    return out


def _assemble_domain(loops: list[np.ndarray], outer_index: int | None, sdef, sense: int):
    """Outer loop, holes, parameter bounds (analytic parameters) and moved seams."""
    pu, pv = sdef.period_u, sdef.period_v
    wraps_u = [_winding(lp, 0, pu) for lp in loops]
    wraps_v = [_winding(lp, 1, pv) for lp in loops]
    wrapping = [i for i in range(len(loops)) if wraps_u[i] or wraps_v[i]]
    axis = None
    if wrapping:
        axis = 0 if any(wraps_u[i] for i in wrapping) else 1
        if any(wraps_u[i] for i in wrapping) and any(wraps_v[i] for i in wrapping):
            raise GeometryError("loops winding around both periodic directions (a full torus) are not supported")
    if axis is None:
        oi = outer_index
        if oi is None:  # the largest loop
            oi = int(np.argmax([abs(polygon_signed_area(lp)) for lp in loops])) if len(loops) > 1 else 0
        outer = loops[oi]
        holes = [_align_periodic(lp, outer, sdef) for i, lp in enumerate(loops) if i != oi]
    else:
        period = pu if axis == 0 else pv
        other = 1 - axis
        start = float(loops[wrapping[0]][0, axis])
        if axis in getattr(sdef, "closed_axes", ()):
            start = float(sdef.bounds[2 * axis])
        paths = [_cut_wrapping(loops[i], axis, period, start) for i in wrapping]
        if len(paths) == 2:
            a, b = sorted(paths, key=lambda q: q[:, other].mean())
            outer = np.vstack([a, b[::-1]])
        elif len(paths) == 1:
            a = paths[0]
            lo, hi = (sdef.bounds[2], sdef.bounds[3]) if axis == 0 else (sdef.bounds[0], sdef.bounds[1])
            # the face lies to the left of a loop traversed in increasing direction
            # for an outward normal along S_u x S_v
            orig = loops[wrapping[0]]
            increasing = _winding(orig, axis, period) > 0
            left_is_high = (increasing == (sense > 0)) if axis == 0 else (increasing != (sense > 0))
            pole = hi if left_is_high else lo
            if not np.isfinite(pole):
                raise GeometryError("a loop winding around an open periodic surface has no pole to close it")
            cap = np.empty((2, 2))
            cap[:, axis] = [a[-1, axis], a[0, axis]]
            cap[:, other] = pole
            outer = np.vstack([a, cap])
        else:
            raise GeometryError(f"{len(paths)} loops wind around the periodic direction; expected 1 or 2")
        holes = []
        for i, lp in enumerate(loops):
            if i in wrapping:
                continue
            shift = np.floor((lp[:, axis].mean() - start) / period) * period
            lp = lp.copy()
            lp[:, axis] -= shift
            holes.append(lp)
    outer = _full_period_if_degenerate(outer, sdef)
    outer, *holes = _shift_into_bounds([outer, *holes], sdef)
    seams: dict[int, float] = {}
    for ax in getattr(sdef, "closed_axes", ()):
        b0, b1 = sdef.bounds[2 * ax], sdef.bounds[2 * ax + 1]
        allpts = np.vstack([outer, *holes])
        if allpts[:, ax].max() > b1 + 1e-9 * (b1 - b0):
            c = _free_seam([outer, *holes], ax, b0, b1 - b0)
            outer, *holes = [_shift_above(lp, ax, c, b1 - b0) for lp in [outer, *holes]]
            seams[ax] = c
    allpts = np.vstack([outer, *holes]) if holes else outer
    lo = allpts.min(axis=0)
    hi = allpts.max(axis=0)
    b = sdef.bounds
    # clip to the natural bounds in non-periodic directions only
    for axis, period in ((0, sdef.period_u), (1, sdef.period_v)):
        if not period:
            lo[axis] = max(lo[axis], b[2 * axis])
            hi[axis] = min(hi[axis], b[2 * axis + 1])
        if axis in seams:
            # the whole closed range is converted; the seam is moved afterwards
            lo[axis], hi[axis] = b[2 * axis], b[2 * axis + 1]
    return outer, holes, (float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])), seams


def _full_period_if_degenerate(outer: np.ndarray, sdef) -> np.ndarray:
    """A full-period band for an outer loop that spans a whole period without winding.

    Some exporters bound a closed surface of revolution by its rim and a seam line
    written once (not twice in opposite directions); mapped to the parameters such
    a loop spans the whole period in the periodic direction yet does not wind
    around it, or encloses no area. The face is then the whole period between the
    loop's extremes in the other direction.
    """
    if not (sdef.period_u or sdef.period_v):
        return outer
    lo = outer.min(axis=0)
    hi = outer.max(axis=0)
    span = hi - lo
    area = abs(polygon_signed_area(outer))
    for axis, period in ((0, sdef.period_u), (1, sdef.period_v)):
        if not period:
            continue
        other = 1 - axis
        full = span[axis] >= period * (1 - 1e-6) and _winding(outer, axis, period) == 0
        flat = span[axis] < 1e-6 * period or area < 1e-6 * period * max(span[other], 1e-300)
        if full or flat:
            start = lo[axis] if not flat or span[axis] > 1e-6 * period else float(sdef.bounds[2 * axis])
            if not np.isfinite(start):
                start = 0.0
            rect = np.empty((4, 2))
            rect[:, axis] = [start, start + period, start + period, start]
            rect[:, other] = [lo[other], lo[other], hi[other], hi[other]]
            return rect
    return outer


def _align_periodic(loop: np.ndarray, outer: np.ndarray, sdef) -> np.ndarray:
    """Shift a hole by whole periods so that it lies within the outer loop's range."""
    loop = loop.copy()
    for axis, period in ((0, sdef.period_u), (1, sdef.period_v)):
        if not period:
            continue
        lo = outer[:, axis].min()
        k = np.floor((loop[:, axis].mean() - lo) / period)
        loop[:, axis] -= k * period
    return loop


def _shift_into_bounds(loops: list[np.ndarray], sdef) -> list[np.ndarray]:
    """Shift loops by whole periods so that they start inside the natural bounds."""
    out = [lp.copy() for lp in loops]
    allpts = None
    for axis, period in ((0, sdef.period_u), (1, sdef.period_v)):
        if not period:
            continue
        b0 = sdef.bounds[2 * axis]
        if not np.isfinite(b0):
            continue
        allpts = np.vstack(out) if allpts is None else allpts  # as they came (the shifts go into out)
        k = np.floor((allpts[:, axis].min() - b0) / period + 1e-9)
        for lp in out:
            lp[:, axis] -= k * period
    return out


class _ClosedNurbs:
    """A NURBS surface definition that closes on itself in u or v, seen as periodic.

    A closed 128 (a full cylinder or revolution written as a B-spline) has
    coincident opposite edges; its trimming loops cross that seam like loops on a
    periodic surface, so they are unwrapped with the parameter range as period and
    cut at the range's start.
    """

    def __init__(self, sdef, period_u: float | None, period_v: float | None, closed_axes: tuple[int, ...]) -> None:
        self._sdef = sdef
        self.period_u = period_u
        self.period_v = period_v
        self.closed_axes = closed_axes
        self.cut_at_bounds = True

    def __getattr__(self, name):
        return getattr(self._sdef, name)


_EDGE_FRACTIONS = np.linspace(0.0, 1.0, 9)  # where _closed_periods compares opposite edges


def _edge_samples(sdef) -> tuple[list[int], np.ndarray]:
    """Where :func:`_closed_periods` compares opposite edges: the directions that are not
    analytic angles and are bounded both ways (the other direction too), and for each
    9 parameter pairs along its first edge then 9 along its last, stacked (18 k, 2)."""
    b = sdef.bounds
    axes, blocks = [], []
    for axis, period in ((0, sdef.period_u), (1, sdef.period_v)):
        lo, hi = b[2 * axis], b[2 * axis + 1]
        other_lo, other_hi = b[2 * (1 - axis)], b[2 * (1 - axis) + 1]
        if period or not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
            continue
        if not (np.isfinite(other_lo) and np.isfinite(other_hi)):
            continue
        block = np.empty((18, 2))
        block[:9, axis], block[9:, axis] = lo, hi
        block[:9, 1 - axis] = block[9:, 1 - axis] = other_lo + _EDGE_FRACTIONS * (other_hi - other_lo)
        axes.append(axis)
        blocks.append(block)
    return axes, np.vstack(blocks) if blocks else np.empty((0, 2))


def _closed_periods(sdef, mapped: np.ndarray | None = None, edges: tuple | None = None) -> object:
    """Wrap a surface definition whose opposite edges coincide in a direction that is
    not an analytic angle (a closed B-spline, a surface of revolution of a closed
    curve): loops are then unwrapped across that seam too (:class:`_ClosedNurbs`).

    ``edges`` is :func:`_edge_samples` and ``mapped`` the model-space points of its
    parameters where the caller has them.
    """
    axes, uv = edges if edges is not None else _edge_samples(sdef)
    if not axes:
        return sdef
    if mapped is None:  # all edges' samples in one evaluation (the surface maps every point on its own)
        mapped = sdef.points(uv)
    mapped = mapped.reshape(len(axes), 2, 9, 3)
    scale = _scale(mapped.reshape(-1, 3))
    closed = [False, False]
    for axis, (pf, pl) in zip(axes, mapped):
        closed[axis] = bool(np.linalg.norm(pf - pl, axis=1).max() <= 1e-7 * scale)
    if not any(closed):
        return sdef
    b = sdef.bounds
    return _ClosedNurbs(
        sdef,
        (b[1] - b[0]) if closed[0] else sdef.period_u,
        (b[3] - b[2]) if closed[1] else sdef.period_v,
        closed_axes=tuple(i for i in (0, 1) if closed[i]),
    )


def _closed_periods_many(sdefs: list) -> list:
    """:func:`_closed_periods` of several surface definitions, the edges of the B-spline
    ones (:class:`~scanplan.cad.surface_defs.BSplineSurfaceDef`, whose points are their
    B-spline's) evaluated in one call (:class:`~scanplan.geometry.surface_sets.SurfaceSet`)."""
    from scanplan.cad.surface_defs import BSplineSurfaceDef
    from scanplan.geometry.surface_sets import SurfaceSet

    edges = [_edge_samples(sdef) for sdef in sdefs]
    batch = [i for i, sdef in enumerate(sdefs) if type(sdef) is BSplineSurfaceDef and edges[i][0]]
    mapped: dict[int, np.ndarray] = {}
    if batch:
        uv = np.vstack([edges[i][1] for i in batch])
        sizes = [edges[i][1].shape[0] for i in batch]
        points = SurfaceSet(tuple(sdefs[i].surface for i in batch)).derivatives(
            np.repeat(np.arange(len(batch)), sizes), uv[:, 0], uv[:, 1], 0
        )[:, 0, 0]
        mapped = dict(zip(batch, np.split(points, np.cumsum(sizes)[:-1])))
    return [_closed_periods(sdef, mapped.get(i), edges[i]) for i, sdef in enumerate(sdefs)]
