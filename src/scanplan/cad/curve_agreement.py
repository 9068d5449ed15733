"""Whether a boundary's parameter-space curve follows its model-space curve.

A 142 curve on a surface carries its boundary twice: in the surface's parameter
space (BPTR) and in model space (CPTR). :mod:`scanplan.cad.faces` takes the
parameter-space curve where the file prefers it, after checking here that its
image on the surface follows the model-space curve: the model-space curve is
sampled densely per knot span (:func:`_dense_samples`) and probe vertices of the
image must lie near that sampled polyline (:func:`_agrees`).

Of the dense samples, only those that can be a probe's nearest one or its
neighbour are evaluated (:func:`_agreements`, many checks in one batch): a span's
samples lie in the box of the control points it is evaluated from (the convex
hull property of NURBS with positive weights, The NURBS Book, P4.4), so a span
whose box is farther from a probe than a sample already found cannot hold the
nearest one. The verdicts are those of all samples.
"""

from __future__ import annotations

import numpy as np

from scanplan.geometry.curve_sets import CurveSet
from scanplan.geometry.nurbs import NurbsCurve, curve_points

_SPAN_FRACTIONS = np.linspace(0, 1, 32, endpoint=False)  # 32 samples a knot span in _agrees
_BRUTE_NEAREST = 20_000  # dense samples up to which nearest ones are found by comparing all distances


def _span_layout(curves: list[NurbsCurve]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The knot spans of the dense sampling of curves, in sample order.

    The spans run between each curve's domain ends and the distinct knots inside
    it (the knots of a curve do not decrease, so dropping repeats keeps them
    sorted). Returns per span its start ``a`` and end ``b`` (S,) float and its curve
    (S,) int, and per curve the number of its dense samples (n,) int: 32 a span and
    its end.
    """
    sizes = np.array([c.knots.size for c in curves])
    knots = np.concatenate([c.knots for c in curves])
    owner = np.repeat(np.arange(len(curves)), sizes)
    local = np.arange(knots.size) - np.repeat(np.cumsum(sizes) - sizes, sizes)
    degrees = np.array([c.degree for c in curves])
    first, last = degrees[owner], (sizes - degrees - 1)[owner]  # U[p] = t0 and U[n] = t1 of each knot's curve
    t0, t1 = knots[local == first], knots[local == last]
    repeat = np.zeros(knots.size, dtype=bool)
    repeat[1:] = knots[1:] == knots[:-1]
    inside = (knots > t0[owner]) & (knots < t1[owner]) & ~repeat
    keep = (local == first) | inside | (local == last)
    breaks, break_owner = knots[keep], owner[keep]
    same = break_owner[1:] == break_owner[:-1]  # consecutive breaks of one curve bound a span
    span_curve = break_owner[1:][same]
    counts = np.bincount(span_curve, minlength=len(curves)) * _SPAN_FRACTIONS.size + 1
    return breaks[:-1][same], breaks[1:][same], span_curve, counts


def _dense_parameters(curves: list[NurbsCurve]) -> tuple[np.ndarray, np.ndarray]:
    """32 even parameters a knot span over each curve's domain, and its end (:func:`_span_layout`):
    all curves' parameters one after the other, (m,) float, and how many each curve has, (n,) int."""
    a, b, _, counts = _span_layout(curves)
    spans = (a[:, None] + (b - a)[:, None] * _SPAN_FRACTIONS[None]).ravel()
    ends = np.cumsum(counts) - 1
    t = np.empty(ends[-1] + 1)
    inner = np.ones(t.size, dtype=bool)
    inner[ends] = False
    t[inner] = spans
    t[ends] = [c.domain[1] for c in curves]
    return t, counts


def _dense_samples(curves: list[NurbsCurve]) -> np.ndarray:
    """The dense samples of model-space curves that :func:`_agrees` compares against, in order."""
    t, counts = _dense_parameters(curves)
    if len({c.dim for c in curves}) == 1:  # all curves' samples in one evaluation
        return CurveSet(tuple(curves)).points(np.repeat(np.arange(len(curves)), counts), t)
    return np.vstack([curve_points(c, s) for c, s in zip(curves, np.split(t, np.cumsum(counts)[:-1]))])


def _probe_rows(polylines: list[np.ndarray], probes: int) -> tuple[np.ndarray, np.ndarray]:
    """The probe vertices of polylines (none empty) that :func:`_agrees` checks (``probes >= 2``
    a polyline), stacked (k, dim), and the polyline of each (k,) int.

    Per polyline of ``n`` vertices: those at ``np.linspace(0, n - 1, probes)`` rounded, without
    repeats (the same multiples of ``(n - 1) / (probes - 1)``, the last ``n - 1``).
    """
    sizes = np.array([polyline.shape[0] for polyline in polylines])
    index = np.arange(probes)[None, :] * ((sizes - 1) / (probes - 1))[:, None]
    index[:, -1] = sizes - 1
    index = index.round().astype(int)
    keep = np.ones(index.shape, dtype=bool)
    keep[:, 1:] = index[:, 1:] != index[:, :-1]  # rounded positions do not decrease
    start = np.cumsum(sizes) - sizes
    rows = (index + start[:, None])[keep]
    return np.concatenate(polylines)[rows], np.repeat(np.arange(len(polylines)), keep.sum(axis=1))


def _nearest(q: np.ndarray, model: np.ndarray) -> np.ndarray:
    """Index of the nearest model point of each probe (the first of equals), (k,) int.

    Squared distances are summed coordinate by coordinate, as ``np.sum`` adds the three.
    """
    columns = np.ascontiguousarray(model.T)
    d2 = np.square(q[:, :1] - columns[0])
    for k in range(1, model.shape[1]):
        d2 += np.square(q[:, k : k + 1] - columns[k])
    return np.argmin(d2, axis=1)


def _verdicts(
    polylines: list[np.ndarray], q: np.ndarray, probe_check: np.ndarray, near: np.ndarray,
    model: np.ndarray, start: np.ndarray, tols: list[float],
) -> list[bool]:
    """:func:`_agrees` of several checks once each probe's nearest dense sample is known.

    ``q`` (k, 3) are the probes of all checks, ``probe_check`` (k,) their check and
    ``near`` (k,) their nearest samples' indices among the check's; ``model`` holds
    the samples of check ``i`` at ``start[i]:start[i + 1]`` (those around the
    nearest ones and the ends at least). A check agrees when every probe lies
    within its ``tol`` of the sampled segments on either side of its nearest
    sample, and its polyline's ends within ``tol`` of the samples' ends, either way
    round.
    """
    n = (start[1:] - start[:-1])[probe_check]
    base = start[probe_check]
    best = np.full(q.shape[0], np.inf)
    for k in (-1, 0):
        a = base + np.clip(near + k, 0, n - 2)
        p0, p1 = model[a], model[a + 1]
        seg = p1 - p0
        s = np.clip(np.einsum("ij,ij->i", q - p0, seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-300), 0, 1)
        best = np.minimum(best, np.linalg.norm(q - (p0 + s[:, None] * seg), axis=1))
    worst = np.full(len(polylines), -np.inf)
    np.maximum.at(worst, probe_check, best)
    ends = np.array([[polyline[0], polyline[-1]] for polyline in polylines])  # (checks, 2, 3)
    first_last = model[np.stack([start[:-1], start[1:] - 1], axis=1)]
    forward = np.linalg.norm(ends - first_last, axis=2).max(axis=1)
    backward = np.linalg.norm(ends - first_last[:, ::-1], axis=2).max(axis=1)
    tol = np.asarray(tols, dtype=float)
    return [bool(not w > t and min(f, b) <= t) for w, f, b, t in zip(worst, forward, backward, tol)]


def _agrees(polyline: np.ndarray, curves: list[NurbsCurve], tol: float, probes: int = 9) -> bool:
    """Whether a polyline (from a parameter-space curve) follows model-space curves.

    The curves are sampled densely per knot span (32 points a span:
    :func:`_dense_samples`); probe vertices of the polyline must lie within ``tol``
    of that sampled polyline (exact point-segment distances), and its end points
    within ``tol`` of the polyline's ends, either way round. See :func:`_agreements`
    for several polylines at once.
    """
    return _agreements([polyline], [curves], [tol], probes)[0]


def _agrees_dense(polyline: np.ndarray, model: np.ndarray, tol: float, probes: int) -> bool:
    """:func:`_agrees` against all the dense samples ``model`` of the curves."""
    if not np.all(np.isfinite(model)):
        return False
    q, _ = _probe_rows([polyline], probes)
    if model.shape[0] <= _BRUTE_NEAREST:
        near = _nearest(q, model)
    else:
        from scipy.spatial import cKDTree

        _, near = cKDTree(model).query(q)
    one = np.zeros(q.shape[0], dtype=np.intp)  # every probe of the one check
    return _verdicts([polyline], q, one, near, model, np.array([0, model.shape[0]]), [tol])[0]


def _agreements(
    polylines: list[np.ndarray], curve_lists: list[list[NurbsCurve]], tols: list[float], probes: int = 9
) -> list[bool]:
    """:func:`_agrees` of several polylines, each against its model-space curves, in one batch.

    Each probe's nearest dense sample is found among few: the samples of the span
    whose control-point box is nearest the probe give a distance ``d``; any span
    whose box lies farther than ``d`` (less a margin far above rounding) cannot
    hold a sample as near, so only the spans within ``d`` are evaluated, and the
    neighbours of the nearest sample; all evaluations of all checks go in three
    calls. Checks where that does not hold (:func:`_prunable`) compare against all
    their samples (:func:`_agrees_dense`). The verdicts are those of all samples.
    """
    todo = [
        k for k, (p, curves) in enumerate(zip(polylines, curve_lists))
        if np.all(np.isfinite(p)) and all(c.dim == 3 for c in curves)
    ]
    found = _pruned_agreements(
        [polylines[k] for k in todo], [curve_lists[k] for k in todo], [tols[k] for k in todo], probes
    )
    verdicts = dict(zip(todo, found))
    return [
        verdicts[k] if verdicts.get(k) is not None else _agrees_dense(polyline, _dense_samples(curves), tol, probes)
        for k, (polyline, curves, tol) in enumerate(zip(polylines, curve_lists, tols))
    ]


def _prunable(curves: list[NurbsCurve], check_of_curve: np.ndarray, counts: np.ndarray, a: np.ndarray,
              b: np.ndarray, span_check: np.ndarray, n_checks: int) -> np.ndarray:
    """Per check, whether its dense samples can be evaluated span by span, (checks,) bool.

    Its samples are surely finite (moderate coordinates, weights, knots and span
    lengths), at most :data:`_BRUTE_NEAREST`, and each span's last one lies before
    the span's end (so that all are evaluated from the span's control points).
    """
    limit = 1e150
    knots = np.concatenate([c.knots for c in curves])
    knot_check = np.repeat(check_of_curve, [c.knots.size for c in curves])
    ctrl = np.concatenate([c.control_points for c in curves])
    w = np.concatenate([c.weights for c in curves])
    ctrl_check = np.repeat(check_of_curve, [c.weights.size for c in curves])
    bad_knots = np.bincount(knot_check[np.abs(knots) > limit], minlength=n_checks)
    bad_ctrl = np.bincount(ctrl_check[(np.abs(ctrl).max(axis=1) * w > limit) | (w < 1 / limit)], minlength=n_checks)
    past_end = ~(a + (b - a) * _SPAN_FRACTIONS[-1] < b)  # a sample that rounds onto the next span's knot
    bad_spans = np.bincount(span_check[(b - a <= 1 / limit) | past_end], minlength=n_checks)
    samples = np.bincount(check_of_curve, weights=counts, minlength=n_checks)
    return (bad_knots == 0) & (bad_ctrl == 0) & (bad_spans == 0) & (samples <= _BRUTE_NEAREST)


def _span_boxes(curves: list[NurbsCurve], a: np.ndarray, span_curve: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The box of the control points each span of :func:`_span_layout` is evaluated from, (S, 3) each.

    A parameter in ``[a, b)`` falls in the knot span of ``a`` (A2.1), which takes the
    control points ``i - p .. i``; the curve's end is taken from its last span's.
    """
    sizes = np.array([c.knots.size for c in curves])
    knot_start = np.cumsum(sizes) - sizes
    keys = np.repeat(np.arange(len(curves), dtype=float), sizes) + 1j * np.concatenate([c.knots for c in curves])
    span = np.searchsorted(keys, span_curve + 1j * a, side="right") - 1 - knot_start[span_curve]
    ctrl = np.concatenate([c.control_points for c in curves])
    ctrl_start = np.cumsum([0] + [c.weights.size for c in curves])[:-1]
    degrees = np.array([c.degree for c in curves])[span_curve]
    last = (ctrl_start[span_curve] + span)[:, None]
    rows = np.minimum(last - degrees[:, None] + np.arange(degrees.max() + 1)[None, :], last)
    near = ctrl[rows]  # (S, p + 1, 3), the last point repeated for lower degrees
    return near.min(axis=1), near.max(axis=1)


def _firsts(group: np.ndarray) -> np.ndarray:
    """Positions where a sorted group index starts a new group."""
    return np.flatnonzero(np.concatenate([[True], group[1:] != group[:-1]])) if group.size else group


def _pruned_agreements(polylines, curve_lists, tols, probes: int) -> list[bool | None]:
    """:func:`_agreements` of checks of finite polylines against 3-D curves; None for those not
    :func:`_prunable`."""
    if not polylines:
        return []
    flat = [c for curves in curve_lists for c in curves]
    n_checks = len(curve_lists)
    curves_per_check = np.array([len(curves) for curves in curve_lists])
    check_of_curve = np.repeat(np.arange(n_checks), curves_per_check)
    a, b, span_curve, counts = _span_layout(flat)
    span_check = check_of_curve[span_curve]
    ok = _prunable(flat, check_of_curve, counts, a, b, span_check, n_checks)
    if not ok.all():
        keep = np.flatnonzero(ok)
        found = iter(_pruned_agreements([polylines[k] for k in keep], [curve_lists[k] for k in keep],
                                        [tols[k] for k in keep], probes))
        return [next(found) if good else None for good in ok]
    t, _ = _dense_parameters(flat)
    sample_curve = np.repeat(np.arange(len(flat)), counts)
    per_check = np.bincount(check_of_curve, weights=counts, minlength=n_checks)
    check_start = np.concatenate([[0], np.cumsum(per_check)]).astype(np.intp)  # each check's samples
    curve_start = np.cumsum(counts) - counts
    rank = np.arange(a.size) - np.searchsorted(span_curve, span_curve, side="left")  # of each span in its curve
    span_start = curve_start[span_curve] + _SPAN_FRACTIONS.size * rank  # index of each span's first sample
    lo, hi = _span_boxes(flat, a, span_curve)
    batch = CurveSet(tuple(flat))
    points = np.full((t.size, 3), np.nan)
    have = np.zeros(t.size, dtype=bool)

    def evaluate(index: np.ndarray) -> None:
        wanted = np.zeros(t.size, dtype=bool)
        wanted[index] = True
        index = np.flatnonzero(wanted & ~have)
        if index.size:
            points[index] = batch.points(sample_curve[index], t[index])
            have[index] = True

    def span_samples(spans: np.ndarray) -> np.ndarray:
        # a span's samples and the one after (the next span's first or the curve's end, which is
        # evaluated from the curve's last span)
        return (span_start[spans][:, None] + np.arange(_SPAN_FRACTIONS.size + 1)[None, :]).ravel()

    q, probe_check = _probe_rows(polylines, probes)
    # every (probe, span) pair of a check, grouped by probe; the distance of the probe to the span's box
    first_span = np.searchsorted(span_check, np.arange(n_checks), side="left")
    per_probe = np.bincount(span_check, minlength=n_checks)[probe_check]
    group = np.cumsum(per_probe) - per_probe
    pair_probe = np.repeat(np.arange(q.shape[0]), per_probe)
    pair_span = first_span[probe_check][pair_probe] + np.arange(pair_probe.size) - group[pair_probe]
    qp = q[pair_probe]
    gap = np.sqrt(np.sum(np.maximum(np.maximum(lo[pair_span] - qp, qp - hi[pair_span]), 0.0) ** 2, axis=1))
    # per check, the largest control-point coordinate of its curves (each check has some)
    ctrl = np.abs(np.concatenate([c.control_points for c in flat])).max(axis=1)
    curve_scale = np.maximum.reduceat(ctrl, np.cumsum([0] + [c.weights.size for c in flat])[:-1])
    scale = np.maximum.reduceat(curve_scale, np.cumsum(curves_per_check) - curves_per_check)
    margin = 1e-9 * (1.0 + np.maximum(scale[probe_check], np.abs(q).max(axis=1)))
    # first the span with the nearest box of each probe, and the ends of every check
    at_closest = np.flatnonzero(gap == np.minimum.reduceat(gap, group)[pair_probe])
    first_closest = pair_span[at_closest[_firsts(pair_probe[at_closest])]]
    evaluate(np.concatenate([span_samples(first_closest), check_start[:-1], check_start[1:] - 1]))
    # then every span whose box comes within the distance found: the nearest sample is in one of them
    own = span_samples(first_closest).reshape(q.shape[0], -1)
    found = np.sqrt(np.sum((points[own] - q[:, None, :]) ** 2, axis=2)).min(axis=1)
    wanted = np.zeros(a.size, dtype=bool)
    wanted[pair_span[gap - margin[pair_probe] <= (found + margin)[pair_probe]]] = True
    evaluate(span_samples(np.flatnonzero(wanted)))
    near = np.empty(q.shape[0], dtype=np.intp)
    for k in range(n_checks):
        rows = np.flatnonzero(probe_check == k)
        index = np.flatnonzero(have[check_start[k] : check_start[k + 1]])
        near[rows] = index[_nearest(q[rows], points[check_start[k] + index])]
    # the neighbours of the nearest samples, for the segments on either side
    size = (check_start[1:] - check_start[:-1])[probe_check]
    evaluate(np.concatenate([check_start[probe_check] + np.clip(near + k, 0, size - 1) for k in (-1, 1)]))
    return _verdicts(polylines, q, probe_check, near, points, check_start, tols)
