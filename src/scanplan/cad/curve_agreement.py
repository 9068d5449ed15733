"""Whether a boundary's parameter-space curve follows its model-space curve.

A 142 curve on a surface carries its boundary twice: in the surface's parameter
space (BPTR) and in model space (CPTR). :mod:`scanplan.cad.faces` takes the
parameter-space curve where the file prefers it, after checking here that its
image on the surface follows the model-space curve: the model-space curve is
sampled densely per knot span (:func:`_dense_samples`, for many entities in one
evaluation: :func:`_dense_samples_ahead`) and probe vertices of the image must lie
near that sampled polyline (:func:`_agrees`).
"""

from __future__ import annotations

import numpy as np

from scanplan.cad.curves import decode_curve
from scanplan.cad.sections import IgesFile
from scanplan.errors import ScanplanError
from scanplan.geometry.curve_sets import CurveSet
from scanplan.geometry.nurbs import NurbsCurve, curve_points

_SPAN_FRACTIONS = np.linspace(0, 1, 32, endpoint=False)  # 32 samples a knot span in _agrees
_BRUTE_NEAREST = 20_000  # dense samples up to which nearest ones are found by comparing all distances


def _dense_parameters(curves: list[NurbsCurve]) -> tuple[np.ndarray, np.ndarray]:
    """32 even parameters a knot span over each curve's domain, and its end: all curves'
    parameters one after the other, (m,) float, and how many each curve has, (n,) int.

    The spans run between the domain's ends and the distinct knots inside it (the
    knots of a curve do not decrease, so dropping repeats keeps them sorted).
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
    a, b = breaks[:-1][same], breaks[1:][same]
    spans = (a[:, None] + (b - a)[:, None] * _SPAN_FRACTIONS[None]).ravel()
    counts = np.bincount(break_owner[1:][same], minlength=len(curves)) * _SPAN_FRACTIONS.size + 1
    ends = np.cumsum(counts) - 1
    t = np.empty(ends[-1] + 1)
    inner = np.ones(t.size, dtype=bool)
    inner[ends] = False
    t[inner] = spans
    t[ends] = t1
    return t, counts


def _dense_samples(curves: list[NurbsCurve]) -> np.ndarray:
    """The dense samples of model-space curves that :func:`_agrees` compares against, in order."""
    t, counts = _dense_parameters(curves)
    if len({c.dim for c in curves}) == 1:  # all curves' samples in one evaluation
        return CurveSet(tuple(curves)).points(np.repeat(np.arange(len(curves)), counts), t)
    return np.vstack([curve_points(c, s) for c, s in zip(curves, np.split(t, np.cumsum(counts)[:-1]))])


def _dense_samples_ahead(iges: IgesFile, entities: list[int]) -> None:
    """:func:`_dense_samples` of several model-space curve entities in one evaluation, kept in the memo."""
    memo = iges.decoded
    todo = []
    for de in dict.fromkeys(entities):
        if ("dense samples", de) in memo:
            continue
        try:
            curves = decode_curve(iges, de)
        except ScanplanError:
            continue
        if curves and all(c.dim == 3 for c in curves):
            todo.append((de, curves))
    if not todo:
        return
    flat = [c for _, curves in todo for c in curves]
    t, counts = _dense_parameters(flat)
    samples = CurveSet(tuple(flat)).points(np.repeat(np.arange(len(flat)), counts), t)
    per_entity = np.add.reduceat(counts, np.cumsum([0] + [len(curves) for _, curves in todo])[:-1])
    for (de, _), model in zip(todo, np.split(samples, np.cumsum(per_entity)[:-1])):
        memo[("dense samples", de)] = model


def _agrees(
    polyline: np.ndarray, curves: list[NurbsCurve], tol: float, probes: int = 9, model: np.ndarray | None = None
) -> bool:
    """Whether a polyline (from a parameter-space curve) follows model-space curves.

    The curves are sampled densely per knot span (32 points a span, ``model`` when
    given: :func:`_dense_samples`); probe vertices of the polyline must lie within
    ``tol`` of that sampled polyline (exact point-segment distances), and its end
    points within ``tol`` of the polyline's ends, either way round.
    """
    if model is None:
        model = _dense_samples(curves)
    if not np.all(np.isfinite(model)):
        return False
    idx = np.unique(np.linspace(0, polyline.shape[0] - 1, probes).round().astype(int))
    q = polyline[idx]
    if model.shape[0] <= _BRUTE_NEAREST:
        # squared distances summed coordinate by coordinate, as np.sum adds the three
        columns = np.ascontiguousarray(model.T)
        d2 = np.square(q[:, :1] - columns[0])
        for k in range(1, model.shape[1]):
            d2 += np.square(q[:, k : k + 1] - columns[k])
        near = np.argmin(d2, axis=1)
    else:
        from scipy.spatial import cKDTree

        _, near = cKDTree(model).query(q)
    best = np.full(q.shape[0], np.inf)
    for k in (-1, 0):
        a = np.clip(near + k, 0, model.shape[0] - 2)
        p0, p1 = model[a], model[a + 1]
        seg = p1 - p0
        s = np.clip(np.einsum("ij,ij->i", q - p0, seg) / np.maximum(np.einsum("ij,ij->i", seg, seg), 1e-300), 0, 1)
        best = np.minimum(best, np.linalg.norm(q - (p0 + s[:, None] * seg), axis=1))
    if best.max() > tol:
        return False
    ends = np.array([polyline[0], polyline[-1]])
    forward = np.linalg.norm(ends - model[[0, -1]], axis=1).max()
    backward = np.linalg.norm(ends - model[[-1, 0]], axis=1).max()
    return bool(min(forward, backward) <= tol)
