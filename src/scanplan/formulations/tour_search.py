"""From the ordering QP's fractional successors to a tour, and local search on it.

``formulations/ordering_qp.md`` sections 6 and 7; equation numbers refer to it.
Nodes and costs are those of :mod:`scanplan.formulations.ordering_qp`: node 0
is the depot, trajectory ``i`` has the nodes ``1 + 2 i`` (forwards) and
``2 + 2 i`` (reversed), ``cost[u, v]`` is the time from the end of ``u`` to the
start of ``v``, and ``cost[flip(v), flip(u)] == cost[u, v]``. A tour is an
open path ``[0, p_1, .., p_n]``.

:func:`round_to_path` makes a tour from fractional successors (section 6);
:func:`local_search` improves it by 2-opt and Or-opt moves with direction
flips (section 7): first over each node's cheapest neighbours, then over every
move until none helps.
"""

from __future__ import annotations

import numpy as np

__all__ = ["flip", "path_cost", "round_to_path", "neighbour_lists", "local_search"]


def flip(nodes: np.ndarray | int) -> np.ndarray | int:
    """The same trajectory run the other way (``1 + 2 i <-> 2 + 2 i``); the depot stays 0."""
    if type(nodes) is int:
        return 0 if nodes == 0 else (nodes + 1 if nodes & 1 else nodes - 1)
    v = np.asarray(nodes)
    out = np.where(v == 0, 0, np.where(v % 2 == 1, v + 1, v - 1))
    return int(out) if out.ndim == 0 else out


def path_cost(path: np.ndarray, cost: np.ndarray) -> float:
    """Cost of an open path ``[0, p_1, .., p_n]`` (equation 2 without the free return), s."""
    p = np.asarray(path, dtype=np.int64)
    return float(cost[p[:-1], p[1:]].sum()) if p.size > 1 else 0.0



def round_to_path(x: np.ndarray, cost: np.ndarray) -> np.ndarray:
    """Round fractional successors to an open path (section 6).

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
    """Merge the cycles of a successor permutation by cheapest arc exchanges (section 6, step 3)."""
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


def neighbour_lists(cost: np.ndarray, k: int) -> np.ndarray:
    """The ``k`` nodes each node reaches cheapest (section 7).

    Parameters
    ----------
    cost : (N, N) float, s
    k : int
        Neighbours per node; at most ``N - 3``, the nodes of the other trajectories.

    Returns
    -------
    (N, k) int
        Row ``u``: nodes ``v`` of other trajectories (never the depot), by
        ``cost[u, v]`` rising, ties by node.
    """
    n_nodes = cost.shape[0]
    k = max(0, min(int(k), n_nodes - 3))
    out = np.zeros((n_nodes, k), dtype=np.int64)
    if k == 0:
        return out
    units = (np.arange(n_nodes) + 1) // 2
    block = 1024
    for r0 in range(0, n_nodes, block):
        rows = np.arange(r0, min(r0 + block, n_nodes))
        sub = np.array(cost[rows], dtype=float)
        sub[:, 0] = np.inf
        sub[units[rows][:, None] == units[None, :]] = np.inf
        part = np.sort(np.argpartition(sub, k - 1, axis=1)[:, :k], axis=1)  # the k cheapest, by node
        vals = np.take_along_axis(sub, part, axis=1)
        out[rows] = np.take_along_axis(part, np.argsort(vals, axis=1, kind="stable"), axis=1)
    return out


def _neighbour_search(path: np.ndarray, cost: np.ndarray, near: np.ndarray, *, tol: float,
                      max_sweeps: int) -> np.ndarray:
    """2-opt and Or-opt moves whose new arcs join a node to one of its neighbours (section 7, first phase).

    The moves and their order are those of :func:`local_search`'s second phase;
    only the candidates differ: a 2-opt reversing ``p_i .. p_j`` is tried when
    ``flip(p_j)`` is a neighbour of ``p_{i-1}`` or ``p_{j+1}`` one of
    ``flip(p_i)``, or when ``j = n``; an Or-opt move to the gap ``(x, y)`` when
    the arc into the run (as it is or reversed) leaves a node whose
    neighbours hold the run's new first node, when the arc out of it reaches a
    neighbour of its new last node, or when the gap is the path's end.
    """
    n_nodes = cost.shape[0]
    cf = memoryview(np.ascontiguousarray(cost, dtype=float).reshape(-1))
    p = [int(v) for v in path]
    n = len(p) - 1
    pos = [0] * (n + 1)  # position of each unit on the path
    for idx, v in enumerate(p):
        pos[(v + 1) >> 1] = idx
    nb = near.tolist()
    fl = flip
    for _ in range(max_sweeps):
        improved = False
        for i in range(1, n + 1):
            # 2-opt: reverse p[i..j] and flip each node
            a, b = p[i - 1], p[i]
            fb = fl(b)
            old = cf[a * n_nodes + b]
            best, bj = cf[a * n_nodes + fl(p[n])] - old, n
            for v in nb[a]:
                j = pos[(v + 1) >> 1]
                if j < i or p[j] != fl(v):
                    continue
                if j < n:
                    y = p[j + 1]
                    d = cf[a * n_nodes + v] + cf[fb * n_nodes + y] - old - cf[p[j] * n_nodes + y]
                else:
                    d = cf[a * n_nodes + v] - old
                if d < best:
                    best, bj = d, j
            for w in nb[fb]:
                k = pos[(w + 1) >> 1]
                if k <= i or p[k] != w:
                    continue
                j = k - 1
                d = cf[a * n_nodes + fl(p[j])] + cf[fb * n_nodes + w] - old - cf[p[j] * n_nodes + w]
                if d < best:
                    best, bj = d, j
            if best < -tol:
                p[i:bj + 1] = [fl(v) for v in reversed(p[i:bj + 1])]
                for idx in range(i, bj + 1):
                    pos[(p[idx] + 1) >> 1] = idx
                improved = True
            # Or-opt: move p[i..last] to another gap, as it is or reversed and flipped
            for length in (1, 2, 3):
                last = i + length - 1
                if last > n or n < 2:
                    break
                sf, sl = p[i], p[last]
                fsf, fsl = fl(sf), fl(sl)
                prev = p[i - 1]
                nx = p[last + 1] if last < n else -1
                gain = cf[prev * n_nodes + sf]
                if nx >= 0:
                    gain += cf[sl * n_nodes + nx] - cf[prev * n_nodes + nx]
                # gaps by the position of their first node x, with the run taken out
                gaps = [n if last < n else i - 1]
                for u in nb[fsf]:  # cost[x, sf] = cost[fsf, flip(x)]
                    gaps.append(pos[(u + 1) >> 1] if p[pos[(u + 1) >> 1]] == fl(u) else -1)
                for u in nb[sl]:  # cost[x, fsl] = cost[sl, flip(x)]
                    gaps.append(pos[(u + 1) >> 1] if p[pos[(u + 1) >> 1]] == fl(u) else -1)
                for y in nb[sl] + nb[fsf]:  # the arc out of the run: sl -> y or fsf -> y
                    py = pos[(y + 1) >> 1]
                    if p[py] == y and not i <= py <= last:
                        gaps.append(i - 1 if py == last + 1 else py - 1)
                best, bx, brev = -tol, -1, False
                for px in gaps:
                    if px < 0 or i <= px <= last:
                        continue
                    x = p[px]
                    y = nx if px == i - 1 else (p[px + 1] if px < n else -1)
                    if y >= 0:
                        o = cf[x * n_nodes + y]
                        fwd = cf[x * n_nodes + sf] + cf[sl * n_nodes + y] - o - gain
                        rev = cf[x * n_nodes + fsl] + cf[fsf * n_nodes + y] - o - gain
                    else:
                        fwd = cf[x * n_nodes + sf] - gain
                        rev = cf[x * n_nodes + fsl] - gain
                    if px == i - 1:
                        fwd = np.inf  # the move back to where it was
                    if fwd < best:
                        best, bx, brev = fwd, px, False
                    if rev < best:
                        best, bx, brev = rev, px, True
                if bx >= 0:
                    seg = p[i:last + 1]
                    if brev:
                        seg = [fl(v) for v in reversed(seg)]
                    del p[i:last + 1]
                    k = bx if bx < i else bx - length
                    p[k + 1:k + 1] = seg
                    for idx in range(min(i, k + 1), min(n, max(last, k + length)) + 1):
                        pos[(p[idx] + 1) >> 1] = idx
                    improved = True
        if not improved:
            break
    return np.array(p, dtype=np.int64)


def _full_search(path: np.ndarray, cost: np.ndarray, *, tol: float, max_sweeps: int) -> np.ndarray:
    """Every 2-opt and Or-opt move, the best at each position, until none helps (section 7, second phase).

    At position ``i``: the best 2-opt reversing ``p_i .. p_j`` over all
    ``j >= i``, then for runs of 1, 2 and 3 from ``p_i`` the best other gap,
    as it is or reversed; each applied when it shortens the path by more than
    ``tol``. By the symmetry of (1), ``cost[x, v] = cost[flip(v), flip(x)]``
    for every ``x`` but the depot, so the costs a move needs are read along
    rows of ``cost``.
    """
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
            # Or-opt: p[i..last] into the gap after x = p[px] (y its successor once the run is out)
            for length in (1, 2, 3):
                last = i + length - 1
                if last > n or n < 2:
                    break
                sf, sl, prev = p[i], p[last], p[i - 1]
                rfs, rsl = cost[fp[i]], cost[sl]
                gain = cost[prev, sf]
                if last < n:
                    gain += cost[sl, p[last + 1]] - cost[prev, p[last + 1]]
                # gaps in path order: before the run, its own place (reversed only), after it, the end
                px = np.r_[np.arange(i - 1), np.arange(last + 1, n)]
                fwd = rfs[fp[px]] + rsl[head[px]] - arc[px]
                rev = rsl[fp[px]] + rfs[head[px]] - arc[px]
                here = rsl[fp[i - 1]] + (rfs[p[last + 1]] - cost[prev, p[last + 1]] if last < n else 0.0)
                cut = i - 1
                px = np.r_[px[:cut], i - 1, px[cut:]]
                fwd = np.r_[fwd[:cut], np.inf, fwd[cut:]]
                rev = np.r_[rev[:cut], here, rev[cut:]]
                if last < n:
                    px, fwd, rev = np.r_[px, n], np.r_[fwd, rfs[fp[n]]], np.r_[rev, rsl[fp[n]]]
                # the depot's arcs are not mirrored (cost[u, 0] = 0): x = p[0] reads its own row
                fwd[0] += cost[0, sf]
                rev[0] += cost[0, flip(sl)]
                best = np.minimum(fwd, rev)
                k = int(np.argmin(best))
                if best[k] - gain < -tol:
                    seg = p[i:last + 1]
                    seg = flip(seg[::-1]) if rev[k] < fwd[k] else seg
                    q = np.r_[p[:i], p[last + 1:]]
                    at = int(px[k]) if px[k] < i else int(px[k]) - length
                    p = np.r_[q[:at + 1], seg, q[at + 1:]]
                    fp, head, arc = arcs(p)
                    improved = True
        if not improved:
            break
    return p


def local_search(path: np.ndarray, cost: np.ndarray, *, neighbours: int = 15, max_sweeps: int = 1000) -> np.ndarray:
    """2-opt and Or-opt with direction flips on an open path, until no move helps (section 7).

    Two phases: moves whose new arcs join nodes to their ``neighbours``
    cheapest successors (:func:`neighbour_lists`), until none of them helps;
    then every move, until none helps.

    Parameters
    ----------
    path : (n + 1,) int
        ``[0, p_1, .., p_n]``.
    cost : (N, N) float, s
        Symmetric under reversal (module docstring).
    neighbours : int
        Neighbours per node in the first phase; 0 skips it.
    max_sweeps : int
        Sweeps over the path, at most, in each phase.

    Returns
    -------
    (n + 1,) int
        A path no 2-opt or Or-opt move (segments of 1 to 3) shortens by more than ``1e-9`` s,
        unless a phase ran out of sweeps.
    """
    p = np.array(path, dtype=np.int64)
    tol = 1e-9
    if neighbours > 0 and p.size > 2:
        p = _neighbour_search(p, cost, neighbour_lists(cost, neighbours), tol=tol, max_sweeps=max_sweeps)
    return _full_search(p, cost, tol=tol, max_sweeps=max_sweeps)
