"""The ordering QP: a convex relaxation of the scanning tour, its lower bound, rounding and local search.

The mathematics is in ``formulations/ordering_qp.md``; equation numbers below
refer to it. Everything here works on a transition cost matrix over *nodes*:
node 0 is the depot (the head before the first scan) and trajectory ``i``
(0-based) has the nodes ``1 + 2 i`` (run forwards) and ``2 + 2 i`` (reversed).
``cost[u, v]`` is the time from the end of node ``u`` to the start of node
``v`` (equation 1); entries between the two nodes of one trajectory and on the
diagonal are not arcs and are ignored. The costs must be symmetric under
reversal, ``cost[flip(v), flip(u)] == cost[u, v]`` between trajectories, as
equation (1) is.

A tour is an open path ``[0, p_1, .., p_n]``: the depot, then one node of each
trajectory in execution order.

:class:`OrderingQP` is the program (equations 3 to 7), built once and solved
by cvxpy with OSQP; :func:`lower_bound` evaluates the bound (9)-(11) from any
multipliers; :func:`round_to_path` and :func:`local_search` make and improve
a tour (sections 6 and 7); :func:`order_nodes` runs the whole method.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scanplan.errors import MissingDependency, PlanningError, SolverError

__all__ = [
    "OrderingQP",
    "OrderingSolution",
    "Tour",
    "flip",
    "node_units",
    "arc_mask",
    "path_cost",
    "lower_bound",
    "round_to_path",
    "local_search",
    "order_nodes",
]

_STATUS = {"optimal": "optimal", "optimal_inaccurate": "optimal", "infeasible": "infeasible",
           "infeasible_inaccurate": "infeasible", "user_limit": "iteration_limit"}


def flip(nodes: np.ndarray | int) -> np.ndarray | int:
    """The same trajectory run the other way (``1 + 2 i <-> 2 + 2 i``); the depot stays 0."""
    v = np.asarray(nodes)
    out = np.where(v == 0, 0, np.where(v % 2 == 1, v + 1, v - 1))
    return int(out) if out.ndim == 0 else out


def node_units(n_nodes: int) -> np.ndarray:
    """``(N,)`` int: the unit of every node (0 the depot, ``1 + i`` trajectory ``i``)."""
    v = np.arange(n_nodes)
    return (v + 1) // 2


def arc_mask(n_nodes: int) -> np.ndarray:
    """``(N, N)`` bool: the arcs, i.e. pairs of nodes of different units (section 2)."""
    units = node_units(n_nodes)
    return units[:, None] != units[None, :]


def path_cost(path: np.ndarray, cost: np.ndarray) -> float:
    """Cost of an open path ``[0, p_1, .., p_n]`` (equation 2 without the free return), s."""
    p = np.asarray(path, dtype=np.int64)
    return float(cost[p[:-1], p[1:]].sum()) if p.size > 1 else 0.0


def _check_cost(cost) -> np.ndarray:
    c = np.array(cost, dtype=float)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] % 2 != 1:
        raise PlanningError(f"ordering: cost: expected a square (2 n + 1, 2 n + 1) matrix, got shape {c.shape}")
    mask = arc_mask(c.shape[0])
    if not np.all(np.isfinite(c[mask])) or np.any(c[mask] < 0):
        raise PlanningError("ordering: cost: expected finite, non-negative costs on every arc")
    n = c.shape[0] // 2
    if n >= 2:
        inner = mask.copy()
        inner[0, :] = inner[:, 0] = False
        f = flip(np.arange(c.shape[0]))
        mirrored = c[f][:, f].T  # mirrored[u, v] = c[flip v, flip u]
        err = np.max(np.abs(mirrored - c)[inner])
        if err > 1e-9 * max(1.0, float(np.max(c[mask]))):
            raise PlanningError(f"ordering: cost: expected cost[flip v, flip u] == cost[u, v] (equation 1), off by {err:.3g}")
    c[~mask] = 0.0
    c.setflags(write=False)
    return c


@dataclass(frozen=True, eq=False)
class OrderingSolution:
    """The result of the ordering QP.

    Attributes
    ----------
    status : str
        ``"optimal"``, ``"iteration_limit"``, ``"infeasible"`` or ``"solver_error"``.
    x : (N, N) float in [0, 1]
        Fractional successors (zeros where OSQP returned none).
    bound_s : float, s
        Lower bound (11) on every tour's cost; ``-inf`` where no multipliers came back.
    objective : float
        Value of (3) in scaled units (``nan`` where not solved).
    arcs : int
        Arcs of the QP (section 5).
    """

    status: str
    x: np.ndarray
    bound_s: float
    objective: float
    arcs: int

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"


def lower_bound(cost: np.ndarray, pi: np.ndarray, rho: np.ndarray, nu: np.ndarray, *, mu: float, c_ref: float) -> float:
    """The lower bound (11) on every tour's cost from multipliers, evaluated over all arcs.

    Parameters
    ----------
    cost : (N, N) float, s
    pi : (N,) float
        Multipliers of the flow rows (4).
    rho : (n + 1,) float
        Multipliers of the unit rows (5).
    nu : (n + 1, n + 1) float
        Multipliers of the two-cycle rows (7), symmetric; clipped at 0.
    mu : float
        Weight of the quadratic term of (3).
    c_ref : float, s
        Cost scale of (3).

    Returns
    -------
    float, s
        ``c_ref max(g_0, g_mu - mu (n + 1) / 2)``, equations (9)-(11).
    """
    n_nodes = cost.shape[0]
    units = node_units(n_nodes)
    mask = arc_mask(n_nodes)
    nu = np.maximum(np.asarray(nu, dtype=float), 0.0)
    nu = np.triu(nu, 1)
    nu = nu + nu.T
    reduced = cost / c_ref + pi[:, None] - pi[None, :] - rho[units][None, :] + nu[units[:, None], units[None, :]]
    r = reduced[mask]
    base = float(np.sum(rho) - np.sum(np.triu(nu, 1)))
    g0 = base + float(np.minimum(r, 0.0).sum())
    xs = np.clip(-r / mu, 0.0, 1.0)
    gmu = base + float(np.sum(r * xs + 0.5 * mu * xs * xs))
    n_units = int(units[-1]) + 1
    return c_ref * max(g0, gmu - 0.5 * mu * n_units)


@dataclass(frozen=True, eq=False)
class OrderingQP:
    """The relaxation (3)-(7) of the tour over a transition cost matrix.

    Parameters
    ----------
    cost : (2 n + 1, 2 n + 1) float, s
        Transition costs over nodes (module docstring), symmetric under reversal.
    mu : float
        Weight of the strictly convex term of (3).
    full_arcs_limit : int
        All arcs when ``n`` is at most this; a candidate set otherwise (section 5).
    candidate_units : int
        Cheapest other units whose arcs each unit keeps in a candidate set.

    Notes
    -----
    :meth:`build` makes the cvxpy problem once (cached); :meth:`solve` solves it
    with OSQP and never raises on an infeasible or unfinished solve: the status
    says so.
    """

    cost: np.ndarray
    mu: float = 0.01
    full_arcs_limit: int = 120
    candidate_units: int = 10

    def __post_init__(self) -> None:
        object.__setattr__(self, "cost", _check_cost(self.cost))
        if not (isinstance(self.mu, (int, float)) and self.mu > 0 and math.isfinite(self.mu)):
            raise PlanningError(f"OrderingQP.mu: expected a finite value > 0, got {self.mu!r}")
        for name in ("full_arcs_limit", "candidate_units"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise PlanningError(f"OrderingQP.{name}: expected an integer >= 1, got {value!r}")

    @property
    def n(self) -> int:
        """Trajectories."""
        return self.cost.shape[0] // 2

    @cached_property
    def c_ref(self) -> float:
        """Cost scale of (3): the mean positive arc cost, s (1 when there is none)."""
        c = self.cost[arc_mask(self.cost.shape[0])]
        c = c[c > 0]
        return float(c.mean()) if c.size else 1.0

    @cached_property
    def arcs(self) -> np.ndarray:
        """``(m, 2)`` int: the QP's arcs ``(u, v)`` (section 5), in row-major order."""
        n_nodes = self.cost.shape[0]
        mask = arc_mask(n_nodes)
        if self.n > self.full_arcs_limit:
            units = node_units(n_nodes)
            n_units = self.n + 1
            # cheapest connection between units, then each unit's nearest units (both ways)
            unit_cost = np.full((n_units, n_units), np.inf)
            np.minimum.at(unit_cost, (units[:, None].repeat(n_nodes, 1), units[None, :].repeat(n_nodes, 0)),
                          np.where(mask, self.cost + self.cost.T, np.inf))
            np.fill_diagonal(unit_cost, np.inf)
            k = min(self.candidate_units, n_units - 1)
            near = np.argsort(unit_cost[1:, 1:], axis=1, kind="stable")[:, :k] + 1
            keep_units = np.zeros((n_units, n_units), dtype=bool)
            keep_units[np.repeat(np.arange(1, n_units), k), near.ravel()] = True
            keep_units |= keep_units.T
            keep_units[0, :] = keep_units[:, 0] = True
            mask &= keep_units[units[:, None], units[None, :]]
        u, v = np.nonzero(mask)
        return np.column_stack([u, v])

    @cached_property
    def _problem(self):
        cp = _cvxpy()
        import scipy.sparse as sp

        n_nodes = self.cost.shape[0]
        units = node_units(n_nodes)
        n_units = self.n + 1
        u, v = self.arcs[:, 0], self.arcs[:, 1]
        m = u.size
        cols = np.arange(m)
        flow = sp.csr_matrix((np.r_[np.ones(m), -np.ones(m)], (np.r_[u, v], np.r_[cols, cols])), shape=(n_nodes, m))
        inflow = sp.csr_matrix((np.ones(m), (units[v], cols)), shape=(n_units, m))
        lo, hi = np.minimum(units[u], units[v]), np.maximum(units[u], units[v])
        pair_id, pair_row = np.unique(lo * n_units + hi, return_inverse=True)
        x = cp.Variable(m)
        c = self.cost[u, v] / self.c_ref
        constraints = [flow @ x == 0, inflow @ x == 1, x >= 0, x <= 1]  # (4), (5), (6)
        if self.n >= 2:
            cut = sp.csr_matrix((np.ones(m), (pair_row, cols)), shape=(pair_id.size, m))
            constraints.append(cut @ x <= 1)  # (7)
        problem = cp.Problem(cp.Minimize(c @ x + 0.5 * self.mu * cp.sum_squares(x)), constraints)
        return problem, x, constraints, pair_id

    def build(self) -> "OrderingQP":
        """Build the cvxpy problem (once); returns ``self``."""
        if self.n >= 1:
            self._problem  # noqa: B018 - the cached build
        return self

    def solve(self, *, eps: float = 1e-6, max_iter: int = 20000) -> OrderingSolution:
        """Solve (3)-(7) with OSQP and evaluate the bound (11).

        Parameters
        ----------
        eps : float
            OSQP's absolute and relative tolerances.
        max_iter : int
            OSQP iterations, at most.

        Returns
        -------
        OrderingSolution

        Raises
        ------
        SolverError
            OSQP crashed.
        """
        n_nodes = self.cost.shape[0]
        if self.n <= 1:
            return self._trivial()
        cp = _cvxpy()
        problem, x, constraints, pair_id = self._problem
        try:
            problem.solve(solver=cp.OSQP, eps_abs=eps, eps_rel=eps, max_iter=max_iter, polishing=True, warm_start=False)
        except cp.error.SolverError as exc:
            raise SolverError(f"OrderingQP: OSQP failed: {exc}") from None
        status = _STATUS.get(problem.status, "solver_error")
        xs = np.zeros((n_nodes, n_nodes))
        if x.value is not None:
            xs[self.arcs[:, 0], self.arcs[:, 1]] = np.clip(np.asarray(x.value, dtype=float), 0.0, 1.0)
        bound = -math.inf
        duals = [con.dual_value for con in constraints]
        if duals[0] is not None and duals[1] is not None:
            n_units = self.n + 1
            nu = np.zeros((n_units, n_units))
            if len(constraints) > 4 and duals[4] is not None:
                nu[pair_id // n_units, pair_id % n_units] = np.asarray(duals[4], dtype=float)
            # cvxpy's Lagrangian is f + y.(A x - b) for A x == b: the flow rows' y is pi of (8),
            # the unit rows' y is -rho (equation 8 writes rho (1 - in_k))
            pi, rho = np.asarray(duals[0], dtype=float), -np.asarray(duals[1], dtype=float)
            bound = lower_bound(self.cost, pi, rho, nu, mu=self.mu, c_ref=self.c_ref)
        value = float(problem.value) if problem.value is not None and np.isfinite(problem.value) else math.nan
        return OrderingSolution(status, xs, bound, value, int(self.arcs.shape[0]))

    def _trivial(self) -> OrderingSolution:
        """``n = 0`` or ``n = 1``: the exact tour (section 5)."""
        n_nodes = self.cost.shape[0]
        xs = np.zeros((n_nodes, n_nodes))
        if self.n == 0:
            return OrderingSolution("optimal", xs, 0.0, 0.0, 0)
        best = 1 if self.cost[0, 1] <= self.cost[0, 2] else 2
        xs[0, best] = xs[best, 0] = 1.0
        return OrderingSolution("optimal", xs, float(self.cost[0, best]), float(self.cost[0, best] / self.c_ref), 2)


def _cvxpy():
    try:
        import cvxpy
    except ImportError:  # pragma: no cover - cvxpy is a core dependency
        raise MissingDependency("cvxpy", "all", "The ordering QP") from None
    return cvxpy


# ----------------------------------------------------------------------------- from successors to a tour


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


def _best_two_opt(p: np.ndarray, cost: np.ndarray, i: int) -> tuple[float, int]:
    """Best 2-opt-with-flips move reversing ``p[i..j]``, ``j >= i`` (section 7)."""
    n = p.size - 1
    j = np.arange(i, n + 1)
    pj, fj = p[j], flip(p[j])
    before = cost[p[i - 1], p[i]]
    after_old = np.zeros(j.size)
    after_new = np.zeros(j.size)
    inner = j < n
    after_old[inner] = cost[pj[inner], p[j[inner] + 1]]
    after_new[inner] = cost[flip(p[i]), p[j[inner] + 1]]
    delta = cost[p[i - 1], fj] + after_new - before - after_old
    k = int(np.argmin(delta))
    return float(delta[k]), int(j[k])


def _best_or_opt(p: np.ndarray, cost: np.ndarray, i: int, length: int) -> tuple[float, int, bool]:
    """Best Or-opt move of ``p[i .. i + length - 1]`` to another gap, as it is or flipped (section 7)."""
    n = p.size - 1
    last = i + length - 1
    seg_first, seg_last = p[i], p[last]
    gain = cost[p[i - 1], seg_first]
    if last < n:
        gain += cost[seg_last, p[last + 1]] - cost[p[i - 1], p[last + 1]]
    q = np.r_[p[:i], p[last + 1:]]
    k = np.arange(q.size)  # insert after q[k]
    has_next = k < q.size - 1
    nxt = np.where(has_next, q[np.minimum(k + 1, q.size - 1)], 0)
    old = np.where(has_next, cost[q[k], nxt], 0.0)
    fwd = cost[q[k], seg_first] + np.where(has_next, cost[seg_last, nxt], 0.0) - old
    rev = cost[q[k], flip(seg_last)] + np.where(has_next, cost[flip(seg_first), nxt], 0.0) - old
    fwd[i - 1] = np.inf  # the move back to where it was
    delta = np.minimum(fwd, rev) - gain
    kk = int(np.argmin(delta))
    return float(delta[kk]), kk, bool(rev[kk] < fwd[kk])


def local_search(path: np.ndarray, cost: np.ndarray, *, max_sweeps: int = 1000) -> np.ndarray:
    """2-opt and Or-opt with direction flips on an open path, until no move helps (section 7).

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
    p = np.array(path, dtype=np.int64)
    n = p.size - 1
    tol = 1e-9
    for _ in range(max_sweeps):
        improved = False
        for i in range(1, n + 1):
            delta, j = _best_two_opt(p, cost, i)
            if delta < -tol:
                p[i:j + 1] = flip(p[i:j + 1][::-1])
                improved = True
            for length in (1, 2, 3):
                if i + length - 1 > n or n < 2:
                    break
                delta, k, rev = _best_or_opt(p, cost, i, length)
                if delta < -tol:
                    seg = p[i:i + length]
                    seg = flip(seg[::-1]) if rev else seg
                    q = np.r_[p[:i], p[i + length:]]
                    p = np.r_[q[:k + 1], seg, q[k + 1:]]
                    improved = True
        if not improved:
            break
    return p


@dataclass(frozen=True, eq=False)
class Tour:
    """An ordered tour and its certificate.

    Attributes
    ----------
    path : (n + 1,) int
        ``[0, p_1, .., p_n]`` (module docstring).
    cost_s : float, s
        Transition cost of the path (equation 2).
    bound_s : float, s
        Lower bound (11); ``-inf`` where the QP gave no multipliers.
    file_order_cost_s : float, s
        Cost of the trajectories in file order, all forwards.
    status : str
        The QP's status.
    """

    path: np.ndarray
    cost_s: float
    bound_s: float
    file_order_cost_s: float
    status: str

    @property
    def gap(self) -> float | None:
        """``(T - B) / T`` (0 when ``T = 0``); ``None`` without a bound."""
        if not math.isfinite(self.bound_s):
            return None
        if self.cost_s <= 0:
            return 0.0
        return max(0.0, (self.cost_s - self.bound_s) / self.cost_s)


def order_nodes(cost: np.ndarray, *, qp: OrderingQP | None = None) -> Tour:
    """Order trajectories: the QP, rounding, local search from it and from file order (sections 3 to 7).

    Parameters
    ----------
    cost : (2 n + 1, 2 n + 1) float, s
        Transition costs over nodes (module docstring).
    qp : OrderingQP, optional
        The program to use (its ``cost`` must be ``cost``); default options otherwise.

    Returns
    -------
    Tour
    """
    qp = qp if qp is not None else OrderingQP(cost)
    c = qp.cost
    n = qp.n
    solution = qp.solve()
    file_order = np.r_[0, 1 + 2 * np.arange(n)].astype(np.int64)
    candidates = [local_search(file_order, c)]
    if solution.status in ("optimal", "iteration_limit"):
        candidates.insert(0, local_search(round_to_path(solution.x, c), c))
    costs = [path_cost(p, c) for p in candidates]
    best = int(np.argmin(costs))  # first on ties: the QP's tour
    return Tour(candidates[best], costs[best], min(solution.bound_s, costs[best]), path_cost(file_order, c),
                solution.status)
