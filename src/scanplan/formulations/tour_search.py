"""From the ordering QP's fractional successors to a tour, and local search on it.

The mathematics is in ``formulations/tour_search.md``; sections below refer to
it, equation numbers to ``formulations/ordering_qp.md``.
Nodes and costs are those of :mod:`scanplan.formulations.ordering_qp`: node 0
is the depot, trajectory ``i`` has the nodes ``1 + 2 i`` (forwards) and
``2 + 2 i`` (reversed), ``cost[u, v]`` is the time from the end of ``u`` to the
start of ``v``, and ``cost[flip(v), flip(u)] == cost[u, v]``. A tour is an
open path ``[0, p_1, .., p_n]``.

:func:`round_to_path` makes a tour from fractional successors (section 1);
:func:`local_search` improves it by 2-opt and Or-opt moves with direction
flips until none helps (section 2).
"""

from __future__ import annotations

import numpy as np

__all__ = ["flip", "path_cost", "round_to_path", "local_search"]


def flip(nodes: np.ndarray | int) -> np.ndarray | int:
    """The same trajectory run the other way (``1 + 2 i <-> 2 + 2 i``); the depot stays 0."""
    v = np.asarray(nodes)
    out = np.where(v == 0, 0, np.where(v % 2 == 1, v + 1, v - 1))
    return int(out) if out.ndim == 0 else out


def path_cost(path: np.ndarray, cost: np.ndarray) -> float:
    """Cost of an open path ``[0, p_1, .., p_n]`` (equation 2 without the free return), s."""
    p = np.asarray(path, dtype=np.int64)
    return float(cost[p[:-1], p[1:]].sum()) if p.size > 1 else 0.0


def round_to_path(x: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Round fractional successors to an open path (section 1).

    Parameters
    ----------
    x : (N, N) float
        Fractional successors.
    cost : (N, N) float, s

    Returns
    -------
    (n + 1,) int
        ``[0, p_1, .., p_n]``.
    """
    from scipy.optimize import linear_sum_assignment

    n_nodes = cost.shape[0]
    n = n_nodes // 2
    if n == 0:
        return np.zeros(1, dtype=np.int64)
    inflow = x.sum(axis=0)
    forward = inflow[1::2] >= inflow[2::2]  # step 1
    chosen = np.r_[0, np.where(forward, 1 + 2 * np.arange(n), 2 + 2 * np.arange(n))]
    cc = cost[np.ix_(chosen, chosen)]
    scale = float(cc.max()) if cc.max() > 0 else 1.0
    score = -x[np.ix_(chosen, chosen)] + 1e-3 * cc / scale  # step 2
    np.fill_diagonal(score, np.inf)
    big = 1e6
    score = np.where(np.isfinite(score), score, big)
    rows, succ = linear_sum_assignment(score)
    nxt = np.empty(n + 1, dtype=np.int64)
    nxt[rows] = succ
    nxt = _merge_cycles(nxt, cc)  # step 3
    order = [0]
    for _ in range(n):
        order.append(int(nxt[order[-1]]))
    return chosen[np.array(order)]  # step 4


def _cycles(nxt: np.ndarray) -> list[list[int]]:
    seen = np.zeros(nxt.size, dtype=bool)
    out = []
    for s in range(nxt.size):
        if seen[s]:
            continue
        cyc, k = [], s
        while not seen[k]:
            seen[k] = True
            cyc.append(k)
            k = int(nxt[k])
        out.append(cyc)
    return out


def _merge_cycles(nxt: np.ndarray, cc: np.ndarray) -> np.ndarray:
    """Merge the cycles of a successor permutation by cheapest arc exchanges (section 1, step 3)."""
    nxt = nxt.copy()
    while True:
        cycles = _cycles(nxt)
        if len(cycles) == 1:
            return nxt
        small = min(range(len(cycles)), key=lambda k: (len(cycles[k]), cycles[k][0]))
        a = np.array(cycles[small])
        b = np.array([k for i, cyc in enumerate(cycles) if i != small for k in cyc])
        a2, b2 = nxt[a], nxt[b]
        delta = cc[a[:, None], b2[None, :]] + cc[b[None, :], a2[:, None]] - cc[a, a2][:, None] - cc[b, b2][None, :]
        i, j = np.unravel_index(int(np.argmin(delta)), delta.shape)
        nxt[a[i]], nxt[b[j]] = b2[j], a2[i]


def local_search(path: np.ndarray, cost: np.ndarray, *, max_sweeps: int = 1000) -> np.ndarray:
    """2-opt and Or-opt with direction flips on an open path, until no move helps (section 2).

    At each position ``i`` in turn: the best 2-opt reversing ``p_i .. p_j``
    over all ``j >= i``, then for runs of 1, 2 and 3 from ``p_i`` the best
    other gap, as it is or reversed; each applied when it shortens the path by
    more than ``1e-9`` s. By the symmetry of (1),
    ``cost[x, v] = cost[flip(v), flip(x)]`` for every ``x`` but the depot, so
    the costs a move needs are read along rows of ``cost``.

    Parameters
    ----------
    path : (n + 1,) int
        ``[0, p_1, .., p_n]``.
    cost : (N, N) float, s
        Symmetric under reversal (module docstring).
    max_sweeps : int
        Sweeps over the path, at most.

    Returns
    -------
    (n + 1,) int
        A path no 2-opt or Or-opt move (segments of 1 to 3) shortens by more than ``1e-9`` s.
    """
    tol = 1e-9
    p = np.array(path, dtype=np.int64)
    n = p.size - 1
    if n < 1:
        return p

    def arcs(p):
        fp = flip(p)
        return fp, p[1:], cost[p[:-1], p[1:]]  # flipped nodes, arc heads, arc costs

    fp, head, arc = arcs(p)
    for _ in range(max_sweeps):
        improved = False
        for i in range(1, n + 1):
            # 2-opt: new arcs (p[i-1], flip p[j]) and (flip p[i], p[j+1]), j = i..n
            a, fb = p[i - 1], fp[i]
            old = cost[a, p[i]]
            ra, rfb = cost[a], cost[fb]
            delta = np.empty(n - i + 1)
            delta[:-1] = ra[fp[i:n]] + rfb[head[i:n]] - arc[i:n]
            delta[-1] = ra[fp[n]]
            k = int(np.argmin(delta))
            if delta[k] - old < -tol:
                j = i + k
                p[i:j + 1] = fp[i:j + 1][::-1]
                fp, head, arc = arcs(p)
                improved = True
            # Or-opt: p[i..last] into the gap after x = p[px] (y its successor once the run is out), by px:
            # the gaps (p[px], p[px + 1]) off the run, its own place (reversed only) at px = i - 1, the end
            rfs = cost[fp[i]]
            fs_x, fs_y = rfs[fp[:n]], rfs[head]  # cost[x, sf] and cost[flip sf, y] for the gaps (px, px + 1)
            for length in (1, 2, 3):
                last = i + length - 1
                if last > n or n < 2:
                    break
                sf, sl, prev = p[i], p[last], p[i - 1]
                rsl = cost[sl]
                gain = cost[prev, sf]
                if last < n:
                    gain += cost[sl, p[last + 1]] - cost[prev, p[last + 1]]
                fwd = fs_x + rsl[head] - arc
                rev = rsl[fp[:n]] + fs_y - arc
                fwd[i - 1:last + 1] = np.inf
                rev[i - 1:last + 1] = np.inf
                rev[i - 1] = rsl[fp[i - 1]] + (rfs[p[last + 1]] - cost[prev, p[last + 1]] if last < n else 0.0)
                # the depot's arcs are not mirrored (cost[u, 0] = 0): x = p[0] reads its own row
                fwd[0] += cost[0, sf]
                rev[0] += cost[0, flip(sl)]
                best = np.minimum(fwd, rev)
                px = int(np.argmin(best))
                value, reverse = float(best[px]), bool(rev[px] < fwd[px])
                if last < n:  # the end, after p[n]
                    end_fwd, end_rev = rfs[fp[n]], rsl[fp[n]]
                    if min(end_fwd, end_rev) < value:
                        px, value, reverse = n, float(min(end_fwd, end_rev)), bool(end_rev < end_fwd)
                if value - gain < -tol:
                    seg = p[i:last + 1]
                    seg = flip(seg[::-1]) if reverse else seg
                    q = np.r_[p[:i], p[last + 1:]]
                    at = px if px < i else px - length
                    p = np.r_[q[:at + 1], seg, q[at + 1:]]
                    fp, head, arc = arcs(p)
                    rfs = cost[fp[i]]
                    fs_x, fs_y = rfs[fp[:n]], rfs[head]
                    improved = True
        if not improved:
            break
    return p


