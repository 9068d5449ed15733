"""Adaptive discretization of parametric curves into polylines within a chordal tolerance."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from scanplan.errors import GeometryError

_PROBES = np.array([0.25, 0.5, 0.75])


def _deviation(p0: np.ndarray, p1: np.ndarray, probes: np.ndarray) -> np.ndarray:
    """Largest distance of probe points ``(3, m, k)`` from the chords ``p0 -> p1`` ``(m, k)``."""
    chord = p1 - p0
    length2 = np.einsum("ij,ij->i", chord, chord)
    rel = probes - p0[None]
    safe = np.where(length2 > 0, length2, 1.0)
    s = np.clip(np.einsum("kij,ij->ki", rel, chord) / safe, 0.0, 1.0)
    s = np.where(length2 > 0, s, 0.0)
    # the norms as np.linalg.norm takes them (the squares summed along the last axis), without its copy
    return np.sqrt(np.add.reduce(np.square(rel - s[..., None] * chord[None]), axis=-1)).max(axis=0)


def _distinct_breaks(breaks: list) -> tuple[np.ndarray, np.ndarray]:
    """Each curve's breaks sorted without repeats (``np.unique`` of each), laid end to end:
    the values (b,) float and their curve (b,) int.

    Breaks that already increase within every curve (the usual case) are taken in one
    pass; others go through ``np.unique`` one curve at a time.
    """
    arrays = [np.ravel(np.asarray(b, dtype=float)) for b in breaks]
    values = np.concatenate(arrays)
    owner = np.repeat(np.arange(len(arrays)), [b.size for b in arrays])
    same = owner[1:] == owner[:-1]
    if np.all((values[1:] >= values[:-1]) | ~same):  # sorted in every curve (NaN fails)
        keep = np.ones(values.size, dtype=bool)
        keep[1:] = ~same | (values[1:] != values[:-1])
        return values[keep], owner[keep]
    arrays = [np.unique(b) for b in arrays]
    return np.concatenate(arrays), np.repeat(np.arange(len(arrays)), [b.size for b in arrays])


def _start_parameters(breaks: list, per_interval: int) -> tuple[np.ndarray, np.ndarray]:
    """The parameters every curve starts from, laid end to end (m,) float, and their number per curve (k,) int.

    Per curve, its distinct breaks (:func:`_distinct_breaks`, at least two) with
    ``per_interval`` even steps in every interval between them: ``b[i] + (b[i + 1] - b[i]) f``
    for ``f = 0, 1 / per_interval, ...``, and its last break.
    """
    values, owner = _distinct_breaks(breaks)
    counts = np.bincount(owner, minlength=len(breaks))
    if np.any(counts < 2):
        raise GeometryError("adaptive_parameters: a curve needs a parameter range of positive length")
    last = np.cumsum(counts) - 1
    step = np.zeros(values.size)
    step[:-1] = values[1:] - values[:-1]
    rows = values[:, None] + step[:, None] * (np.arange(per_interval) / per_interval)[None, :]
    rows[last, 0] = values[last]
    take = np.ones(rows.shape, dtype=bool)
    take[last, 1:] = False
    return rows[take], (counts - 1) * per_interval + 1


def adaptive_parameters(
    evaluate: Callable[[np.ndarray], np.ndarray],
    breaks: np.ndarray,
    tolerance: float,
    *,
    per_interval: int = 4,
    max_rounds: int = 30,
    max_points: int = 200_000,
) -> np.ndarray:
    """Parameters of a polyline that follows a curve within a chordal tolerance.

    Each interval of consecutive parameters is split at its midpoint while the
    curve point at its midpoint or at its quarter points lies farther than
    ``tolerance`` from the chord between the interval's end points. Accepted
    intervals are not looked at again, and every curve point is evaluated once.

    Parameters
    ----------
    evaluate : callable
        Maps parameters ``(m,)`` to points ``(m, k)`` in the space where the
        tolerance is measured (for a curve on a surface: the model-space image).
    breaks : (b,) float
        Increasing parameters that must be kept (knots, segment ends); at least two.
    tolerance : float
        Largest allowed distance between curve and chord, in the units of ``evaluate``.
    per_interval : int
        Initial uniform subdivisions of every break interval.

    Returns
    -------
    (n,) float
        Increasing parameters, starting and ending with ``breaks[0]`` and ``breaks[-1]``.
    """
    return adaptive_parameters_many(
        lambda t, _owner: evaluate(t),
        [breaks],
        tolerance,
        per_interval=per_interval,
        max_rounds=max_rounds,
        max_points=max_points,
    )[0]


def adaptive_parameters_many(
    evaluate: Callable[[np.ndarray, np.ndarray], np.ndarray],
    breaks: list[np.ndarray],
    tolerance: float,
    *,
    per_interval: int = 4,
    max_rounds: int = 30,
    max_points: int = 200_000,
) -> list[np.ndarray]:
    """:func:`adaptive_parameters` for several curves at once, one evaluation a round.

    The intervals of all curves are refined together, so that ``evaluate`` is
    called once per round for every curve that still has intervals to split
    instead of once per curve and round.  Each curve's parameters are those that
    :func:`adaptive_parameters` gives it alone, provided ``evaluate`` maps every
    parameter independently of the others it is called with.

    Parameters
    ----------
    evaluate : callable
        Maps parameters ``(m,)`` and the index of their curve ``(m,)`` int to points
        ``(m, k)``.
    breaks : list of (b_i,) float
        Per curve, increasing parameters that must be kept; at least two each.
    tolerance : float
        Largest allowed distance between a curve and its chords, in the units of
        ``evaluate``.
    per_interval : int
        Initial uniform subdivisions of every break interval.
    max_rounds : int
        Halving rounds at most.
    max_points : int
        Parameters at most per curve.

    Returns
    -------
    list of (n_i,) float
        Per curve, increasing parameters from its first to its last break.
    """
    return adaptive_samples_many(
        evaluate, breaks, tolerance, per_interval=per_interval, max_rounds=max_rounds, max_points=max_points
    )[0]


def adaptive_samples_many(
    evaluate: Callable[[np.ndarray, np.ndarray], np.ndarray],
    breaks: list[np.ndarray],
    tolerance: float,
    *,
    per_interval: int = 4,
    max_rounds: int = 30,
    max_points: int = 200_000,
) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """:func:`adaptive_parameters_many` with the points ``evaluate`` gave at the parameters.

    Every kept parameter was evaluated while refining, so its point comes from
    there instead of a second evaluation; arguments as for
    :func:`adaptive_parameters_many`.

    Returns
    -------
    parameters : list of (n_i,) float
        Per curve, increasing parameters from its first to its last break.
    points : list of (n_i, k) float
        Per curve, ``evaluate`` at those parameters.
    """
    k = len(breaks)
    t, sizes = _start_parameters(breaks, per_interval) if k else (None, None)
    if not tolerance > 0:
        raise GeometryError(f"adaptive_parameters: tolerance must be > 0, got {tolerance}")
    if k == 0:
        return [], []
    owner_t = np.repeat(np.arange(k), sizes)
    pts = np.asarray(evaluate(t, owner_t), dtype=float)
    # open intervals (start and end parameters and points) of all curves; no interval
    # joins the last point of one curve to the first of the next
    inner = np.ones(t.size, dtype=bool)
    inner[np.cumsum(sizes) - 1] = False
    inner = inner[:-1]
    a, b = t[:-1][inner], t[1:][inner]
    pa, pb = pts[:-1][inner], pts[1:][inner]
    owner = owner_t[:-1][inner]
    increasing = bool(np.all(b > a))  # the start parameters already sorted without repeats
    accepted_t, accepted_owner, accepted_pts = [t], [owner_t], [pts]
    total = sizes.copy()
    for _ in range(max_rounds):
        if a.size == 0:
            break
        tp = a[None, :] + (b - a)[None, :] * _PROBES[:, None]  # (3, m)
        pp = np.asarray(evaluate(tp.ravel(), np.tile(owner, 3)), dtype=float).reshape(3, a.size, -1)
        split = _deviation(pa, pb, pp) > tolerance
        if not np.any(split):
            break
        mid = tp[1, split]
        pm = pp[1, split]
        mid_owner = owner[split]
        total += np.bincount(mid_owner, minlength=k)
        if np.any(total > max_points):
            raise GeometryError(
                f"adaptive_parameters: more than {max_points} points needed for tolerance {tolerance:g}"
            )
        accepted_t.append(mid)
        accepted_owner.append(mid_owner)
        accepted_pts.append(pm)
        a = np.concatenate([a[split], mid])
        b = np.concatenate([mid, b[split]])
        pa, pb = np.concatenate([pa[split], pm]), np.concatenate([pm, pb[split]])
        owner = np.concatenate([mid_owner, mid_owner])
    if len(accepted_t) == 1 and increasing:  # nothing split: the start parameters as they are
        cuts = np.cumsum(sizes)[:-1]
        return np.split(t, cuts), np.split(pts, cuts)
    all_t, all_owner, all_pts = np.concatenate(accepted_t), np.concatenate(accepted_owner), np.concatenate(accepted_pts)
    if k == 1:
        t_sorted, first = np.unique(all_t, return_index=True)
        return [t_sorted], [all_pts[first]]
    # per curve, its parameters sorted without repeats (np.unique of each), all in one sort
    order = np.lexsort((all_t, all_owner))
    t_sorted, owner_sorted = all_t[order], all_owner[order]
    keep = np.ones(t_sorted.size, dtype=bool)
    keep[1:] = (t_sorted[1:] != t_sorted[:-1]) | (owner_sorted[1:] != owner_sorted[:-1])
    t_sorted, owner_sorted, pts_sorted = t_sorted[keep], owner_sorted[keep], all_pts[order[keep]]
    cuts = np.cumsum(np.bincount(owner_sorted, minlength=k))[:-1]
    return np.split(t_sorted, cuts), np.split(pts_sorted, cuts)
