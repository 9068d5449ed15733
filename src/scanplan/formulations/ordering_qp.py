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

:class:`OrderingQP` is the program (equations 3 to 8), built once and solved
by cvxpy with Clarabel (or OSQP); :func:`relax` solves it in rounds, pricing arcs and adding
subtour rows (section 5); :func:`lower_bound` evaluates the bound (10)-(12) from any
multipliers; :func:`order_nodes` runs the whole method, making and improving
a tour with :mod:`scanplan.formulations.tour_search` (``tour_search.md``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from scanplan.errors import MissingDependency, PlanningError, SolverError
from scanplan.formulations.tour_search import local_search, path_cost, round_to_path

__all__ = [
    "QP_SOLVERS",
    "OrderingQP",
    "OrderingSolution",
    "relax",
    "reduced_costs",
    "candidate_arcs",
    "violated_subtours",
    "unit_pairs",
    "Tour",
    "node_units",
    "arc_mask",
    "lower_bound",
    "order_nodes",
]

_STATUS = {"optimal": "optimal", "optimal_inaccurate": "optimal", "infeasible": "infeasible",
           "infeasible_inaccurate": "infeasible", "user_limit": "iteration_limit"}
QP_SOLVERS = ("clarabel", "osqp")  # through cvxpy (section 5), the default first


def node_units(n_nodes: int) -> np.ndarray:
    """``(N,)`` int: the unit of every node (0 the depot, ``1 + i`` trajectory ``i``)."""
    v = np.arange(n_nodes)
    return (v + 1) // 2


def arc_mask(n_nodes: int) -> np.ndarray:
    """``(N, N)`` bool: the arcs, i.e. pairs of nodes of different units (section 2)."""
    units = node_units(n_nodes)
    return units[:, None] != units[None, :]


def _check_cost(cost) -> np.ndarray:
    c = np.array(cost, dtype=float)
    if c.ndim != 2 or c.shape[0] != c.shape[1] or c.shape[0] % 2 != 1:
        raise PlanningError(f"ordering: cost: expected a square (2 n + 1, 2 n + 1) matrix, got shape {c.shape}")
    mask = arc_mask(c.shape[0])
    with np.errstate(invalid="ignore"):
        if np.any(mask & ~(np.isfinite(c) & (c >= 0))):
            raise PlanningError("ordering: cost: expected finite, non-negative costs on every arc")
    n = c.shape[0] // 2
    if n >= 2:
        # blocks[i, a, j, b] = c[1 + 2 i + a, 1 + 2 j + b], and flip(1 + 2 i + a) = 1 + 2 i + (1 - a), so
        # mirrored[i, a, j, b] = c[flip v, flip u] = blocks[j, 1 - b, i, 1 - a]
        blocks = c[1:, 1:].reshape(n, 2, n, 2)
        diff = np.abs(blocks[:, ::-1, :, ::-1].transpose(2, 3, 0, 1) - blocks)
        diff[np.arange(n), :, np.arange(n), :] = 0.0  # no arcs inside a trajectory
        err = float(diff.max())
        if err > 1e-9 * max(1.0, float(np.max(c, where=mask, initial=0.0))):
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
        Fractional successors (zeros where the solver returned none).
    bound_s : float, s
        Lower bound (12) on every tour's cost, at least 0; ``-inf`` where no multipliers came back.
    objective : float
        Value of (3) in scaled units (``nan`` where not solved).
    arcs : int
        Arcs of the QP (section 5).
    subtours : int
        Subtour rows (8) of the QP.
    reduced : (N, N) float
        Reduced costs (9) of all arcs (``nan`` off the arcs, or where no multipliers came back).
    rounds : int
        QP solves that led to this solution (section 5).
    """

    status: str
    x: np.ndarray
    bound_s: float
    objective: float
    arcs: int
    subtours: int
    reduced: np.ndarray
    rounds: int = 1

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"


def reduced_costs(cost: np.ndarray, pi: np.ndarray, rho: np.ndarray, nu: np.ndarray, subtours: np.ndarray,
                  sigma: np.ndarray, *, c_ref: float) -> tuple[np.ndarray, float]:
    """Reduced costs (9) of all arcs and the constant of the Lagrangian.

    Parameters
    ----------
    cost : (N, N) float, s
    pi : (N,) float
        Multipliers of the flow rows (4).
    rho : (n + 1,) float
        Multipliers of the unit rows (5).
    nu : (n + 1, n + 1) float
        Multipliers of the two-cycle rows (7), upper triangle used, clipped at 0.
    subtours : (K, N) bool
        Node sets ``S`` of the subtour rows (8).
    sigma : (K,) float
        Their multipliers, clipped at 0.
    c_ref : float, s
        Cost scale of (3).

    Returns
    -------
    reduced : (N, N) float
        ``nan`` off the arcs.
    constant : float
        ``sum rho - sum nu + sum sigma``.
    """
    n_nodes = cost.shape[0]
    units = node_units(n_nodes)
    nu = np.triu(np.maximum(np.asarray(nu, dtype=float), 0.0), 1)
    sym = nu + nu.T
    sigma = np.maximum(np.asarray(sigma, dtype=float).reshape(-1), 0.0)
    r = cost / c_ref + pi[:, None] - pi[None, :] - rho[units][None, :] + sym[units[:, None], units[None, :]]
    active = sigma > 0  # rows whose multiplier is 0 add nothing to (9)
    if np.any(active):
        m = np.asarray(subtours, dtype=bool).reshape(sigma.size, n_nodes)[active].astype(float)
        r -= (m.T * sigma[active]) @ (1.0 - m)
    r[~arc_mask(n_nodes)] = np.nan
    return r, float(np.sum(rho) - np.sum(nu) + np.sum(sigma))


def lower_bound(cost: np.ndarray, pi: np.ndarray, rho: np.ndarray, nu: np.ndarray, *, mu: float, c_ref: float,
                subtours: np.ndarray | None = None, sigma: np.ndarray | None = None) -> float:
    """The lower bound (12) on every tour's cost from any multipliers, evaluated over all arcs.

    Parameters
    ----------
    cost, pi, rho, nu, subtours, sigma, c_ref
        As for :func:`reduced_costs` (no subtour rows by default).
    mu : float
        Weight of the quadratic term of (3).

    Returns
    -------
    float, s
        ``c_ref max(g_0, g_mu - mu (n + 1) / 2)``, equations (10)-(12); may be negative
        for poor multipliers (costs are non-negative, so 0 is a bound too).
    """
    n_nodes = cost.shape[0]
    if subtours is None or sigma is None:
        subtours, sigma = np.zeros((0, n_nodes), dtype=bool), np.zeros(0)
    reduced, base = reduced_costs(cost, pi, rho, nu, subtours, sigma, c_ref=c_ref)
    return _bound(reduced, base, mu=mu, c_ref=c_ref)


def _bound(reduced: np.ndarray, base: float, *, mu: float, c_ref: float) -> float:
    """(10)-(12) from the reduced costs (9) and the constant ``K``, s."""
    n_nodes = reduced.shape[0]
    r = reduced[arc_mask(n_nodes)]
    g0 = base + float(np.minimum(r, 0.0).sum())
    xs = np.clip(-r / mu, 0.0, 1.0)
    gmu = base + float(np.sum(r * xs + 0.5 * mu * xs * xs))
    n_units = n_nodes // 2 + 1
    return c_ref * max(g0, gmu - 0.5 * mu * n_units)


def unit_pairs(m: np.ndarray, combine) -> np.ndarray:
    """``(n + 1, n + 1)``: the entries of ``m`` between the nodes of each pair of units, combined in node order.

    ``combine`` is a binary ufunc (``np.add``, ``np.minimum``): entry ``(k, l)`` is
    ``combine`` applied left to right over ``m[u, v]``, ``u`` in unit ``k`` and ``v``
    in unit ``l``, row by row.
    """
    n = m.shape[0] // 2
    out = np.empty((n + 1, n + 1))
    b = m[1:, 1:].reshape(n, 2, n, 2)
    out[1:, 1:] = combine(combine(combine(b[:, 0, :, 0], b[:, 0, :, 1]), b[:, 1, :, 0]), b[:, 1, :, 1])
    out[0, 1:] = combine(m[0, 1::2], m[0, 2::2])
    out[1:, 0] = combine(m[1::2, 0], m[2::2, 0])
    out[0, 0] = m[0, 0]
    return out


def candidate_arcs(cost: np.ndarray, candidate_units: int) -> np.ndarray:
    """``(m, 2)`` int: arcs to and from each unit's cheapest units, and all depot arcs (section 5)."""
    n_nodes = cost.shape[0]
    units = node_units(n_nodes)
    mask = arc_mask(n_nodes)
    n_units = n_nodes // 2 + 1
    unit_cost = unit_pairs(np.where(mask, cost + cost.T, np.inf), np.minimum)
    np.fill_diagonal(unit_cost, np.inf)
    k = min(int(candidate_units), n_units - 2)
    keep = np.zeros((n_units, n_units), dtype=bool)
    if k >= 1:
        near = np.argsort(unit_cost[1:, 1:], axis=1, kind="stable")[:, :k] + 1
        keep[np.repeat(np.arange(1, n_units), k), near.ravel()] = True
    keep |= keep.T
    keep[0, :] = keep[:, 0] = True
    u, v = np.nonzero(mask & keep[units[:, None], units[None, :]])
    return np.column_stack([u, v])


@dataclass(frozen=True, eq=False)
class OrderingQP:
    """The relaxation (3)-(8) of the tour over a transition cost matrix, on given arcs and subtour rows.

    Parameters
    ----------
    cost : (2 n + 1, 2 n + 1) float, s
        Transition costs over nodes (module docstring), symmetric under reversal.
    arcs : (m, 2) int, optional
        The arcs ``(u, v)`` of the program; all arcs by default (section 5).
    subtours : (K, N) bool, optional
        Node sets ``S`` (unions of units, without the depot) of the rows (8).
    mu : float
        Weight of the strictly convex term of (3).

    Notes
    -----
    :meth:`build` makes the program's rows once (cached); :meth:`solve` solves it
    with Clarabel or OSQP and never raises on an infeasible or unfinished solve: the status
    says so. :func:`relax` runs the rounds of section 5 (pricing, subtour rows).
    """

    cost: np.ndarray
    arcs: np.ndarray | None = None
    subtours: np.ndarray | None = None
    mu: float = 0.01

    def __post_init__(self) -> None:
        object.__setattr__(self, "cost", _check_cost(self.cost))
        n_nodes = self.cost.shape[0]
        if not (isinstance(self.mu, (int, float)) and self.mu > 0 and math.isfinite(self.mu)):
            raise PlanningError(f"OrderingQP.mu: expected a finite value > 0, got {self.mu!r}")
        if self.arcs is None:
            u, v = np.nonzero(arc_mask(n_nodes))
            arcs = np.column_stack([u, v])
        else:
            arcs = np.unique(np.asarray(self.arcs, dtype=np.int64).reshape(-1, 2), axis=0)
            units = node_units(n_nodes)
            if arcs.size and (arcs.min() < 0 or arcs.max() >= n_nodes or np.any(units[arcs[:, 0]] == units[arcs[:, 1]])):
                raise PlanningError(f"OrderingQP.arcs: expected pairs of nodes 0..{n_nodes - 1} of different units")
        subtours = np.zeros((0, n_nodes), dtype=bool) if self.subtours is None else np.asarray(self.subtours, dtype=bool)
        if subtours.ndim != 2 or subtours.shape[1] != n_nodes:
            raise PlanningError(f"OrderingQP.subtours: expected (K, {n_nodes}) bool, got shape {subtours.shape}")
        for name, arr in (("arcs", arcs), ("subtours", subtours)):
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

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
    def _program(self):
        """The objective (3), the variable, the rows (4)-(8) by name, and the unit pairs of (7)."""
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
        rows = {"flow": flow @ x == 0, "unit": inflow @ x == 1, "lower": x >= 0, "upper": x <= 1}  # (4), (5), (6)
        if self.n >= 2:
            cut = sp.csr_matrix((np.ones(m), (pair_row.reshape(-1), cols)), shape=(pair_id.size, m))
            rows["two_cycle"] = cut @ x <= 1  # (7)
        if self.subtours.shape[0]:
            leaves = (self.subtours[:, u] & ~self.subtours[:, v]).astype(float)
            rows["subtour"] = sp.csr_matrix(leaves) @ x >= 1  # (8)
        return cp.Minimize(c @ x + 0.5 * self.mu * cp.sum_squares(x)), x, rows, pair_id

    def build(self) -> "OrderingQP":
        """Build the program's variable and rows (once); returns ``self``."""
        if self.n >= 1:
            self._program  # noqa: B018 - the cached build
        return self

    def solve(self, *, solver: str = "clarabel", eps: float | None = None, max_iter: int | None = None) -> OrderingSolution:
        """Solve (3)-(8) and evaluate the bound (12) over all arcs.

        Parameters
        ----------
        solver : {"clarabel", "osqp"}
            The interior-point solver Clarabel or the ADMM solver OSQP, through cvxpy
            (section 5).
        eps : float, optional
            The solver's tolerances: Clarabel's gap and feasibility tolerances
            (1e-8 by default), OSQP's absolute and relative ones (1e-5). The bound
            (12) holds whatever they are, and the tour comes from rounding and
            local search.
        max_iter : int, optional
            Iterations, at most (200 for Clarabel, 20 000 for OSQP by default).

        Returns
        -------
        OrderingSolution

        Raises
        ------
        PlanningError
            An unknown solver.
        SolverError
            The solver crashed.
        """
        name, options = _solver_options(solver, eps, max_iter)
        n_nodes = self.cost.shape[0]
        if self.n <= 1:
            return self._trivial()
        cp = _cvxpy()
        objective, x, rows, pair_id = self._program
        # x <= 1 follows from (5) and x >= 0 (section 3): Clarabel is faster without those rows, OSQP's
        # ADMM converges faster with them (section 5)
        problem = cp.Problem(objective, [row for key, row in rows.items() if key != "upper" or name == "OSQP"])
        try:
            with warnings.catch_warnings():  # an inexact or unfinished solve is reported by the status
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                problem.solve(solver=name, **options)
        except cp.error.SolverError as exc:
            raise SolverError(f"OrderingQP: {name} failed: {exc}") from None
        status = _STATUS.get(problem.status, "solver_error")
        xs = np.zeros((n_nodes, n_nodes))
        if x.value is not None:
            xs[self.arcs[:, 0], self.arcs[:, 1]] = np.clip(np.asarray(x.value, dtype=float), 0.0, 1.0)
        bound, reduced = -math.inf, np.full((n_nodes, n_nodes), np.nan)
        if rows["flow"].dual_value is not None and rows["unit"].dual_value is not None:
            n_units = self.n + 1
            nu = np.zeros((n_units, n_units))
            if "two_cycle" in rows and rows["two_cycle"].dual_value is not None:
                nu[pair_id // n_units, pair_id % n_units] = np.asarray(rows["two_cycle"].dual_value, dtype=float)
            sigma = np.zeros(self.subtours.shape[0])
            if "subtour" in rows and rows["subtour"].dual_value is not None:
                sigma = np.asarray(rows["subtour"].dual_value, dtype=float).reshape(-1)
            # cvxpy's Lagrangian is f + y.(A x - b) for A x == b: the flow rows' y is pi of (9),
            # the unit rows' y is -rho (equation 9 writes rho (1 - in_k)); y >= 0 of G x <= 1 and
            # of D x >= 1 enter as + nu G x and - sigma D x
            pi, rho = np.asarray(rows["flow"].dual_value, dtype=float), -np.asarray(rows["unit"].dual_value, dtype=float)
            reduced, base = reduced_costs(self.cost, pi, rho, nu, self.subtours, sigma, c_ref=self.c_ref)
            bound = max(0.0, _bound(reduced, base, mu=self.mu, c_ref=self.c_ref))
        value = float(problem.value) if problem.value is not None and np.isfinite(problem.value) else math.nan
        return OrderingSolution(status, xs, bound, value, int(self.arcs.shape[0]), int(self.subtours.shape[0]), reduced)

    def _trivial(self) -> OrderingSolution:
        """``n = 0`` or ``n = 1``: the exact tour (section 5)."""
        n_nodes = self.cost.shape[0]
        xs = np.zeros((n_nodes, n_nodes))
        nan = np.full((n_nodes, n_nodes), np.nan)
        if self.n == 0:
            return OrderingSolution("optimal", xs, 0.0, 0.0, 0, 0, nan)
        best = 1 if self.cost[0, 1] <= self.cost[0, 2] else 2
        xs[0, best] = xs[best, 0] = 1.0
        return OrderingSolution("optimal", xs, float(self.cost[0, best]), float(self.cost[0, best] / self.c_ref), 2, 0, nan)


def _solver_options(solver: str, eps: float | None, max_iter: int | None) -> tuple[str, dict]:
    """cvxpy's name of a solver of (3)-(8) and its options (section 5)."""
    if solver not in QP_SOLVERS:
        raise PlanningError(f"ordering QP: solver: expected one of {', '.join(QP_SOLVERS)}, got {solver!r}")
    if eps is not None and not (isinstance(eps, (int, float)) and 0 < eps < 1):
        raise PlanningError(f"ordering QP: eps: expected a tolerance in (0, 1), got {eps!r}")
    if max_iter is not None and (isinstance(max_iter, bool) or not isinstance(max_iter, int) or max_iter < 1):
        raise PlanningError(f"ordering QP: max_iter: expected an integer >= 1, got {max_iter!r}")
    if solver == "osqp":
        tol = 1e-5 if eps is None else float(eps)
        return "OSQP", {"eps_abs": tol, "eps_rel": tol, "max_iter": max_iter or 20000, "polishing": True,
                        "warm_start": False}
    tol = 1e-8 if eps is None else float(eps)
    # one thread: the factorisation, and with it the plan, is the same on every machine
    return "CLARABEL", {"tol_gap_abs": tol, "tol_gap_rel": tol, "tol_feas": tol, "max_iter": max_iter or 200,
                        "max_threads": 1}


def violated_subtours(x: np.ndarray, *, thresholds=(1e-6, 0.2, 0.5), tol: float = 1e-3) -> np.ndarray:
    """Node sets whose rows (8) the fractional successors violate (section 5).

    The candidate sets are the connected components (by units, without the
    depot's) of the graph of arcs carrying more than each threshold; a set is
    returned when less than ``1 - tol`` leaves it.

    Returns
    -------
    (K, N) bool
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    n_nodes = x.shape[0]
    units = node_units(n_nodes)
    w = unit_pairs(x, np.add)
    np.fill_diagonal(w, 0.0)
    found: dict[bytes, np.ndarray] = {}
    for t in thresholds:
        count, label = connected_components(csr_matrix((w + w.T) > t), directed=False)
        if count == 1:
            continue
        for k in range(count):
            inside = label == k
            if inside[0]:
                inside = ~inside  # the side without the depot
            if not inside.any() or inside.all():
                continue
            leaving = float(w[np.ix_(inside, ~inside)].sum())
            if leaving < 1.0 - tol:
                found.setdefault(inside.tobytes(), inside[units])
    return np.array(list(found.values()), dtype=bool).reshape(-1, n_nodes)


def relax(cost: np.ndarray, *, mu: float = 0.01, full_arcs_limit: int = 30, candidate_units: int = 10,
          rounds: int = 8, max_new_arcs: int = 20, solver: str = "clarabel") -> OrderingSolution:
    """The relaxation by rounds: solve, price arcs, add violated subtour rows, solve again (section 5).

    Parameters
    ----------
    cost : (N, N) float, s
    mu : float
    full_arcs_limit : int
        All arcs when ``n`` is at most this; a candidate set otherwise.
    candidate_units : int
        Cheapest other units whose arcs each unit keeps in a candidate set.
    rounds : int
        QP solves, at most.
    max_new_arcs : int
        Arcs of negative reduced cost added per node and round, at most (the most negative).
    solver : {"clarabel", "osqp"}
        As for :meth:`OrderingQP.solve`.

    Returns
    -------
    OrderingSolution
        The last round's, with the best bound of all rounds (every one is valid).
    """
    c = _check_cost(cost)
    n_nodes = c.shape[0]
    n = n_nodes // 2
    arcs = candidate_arcs(c, candidate_units) if n > full_arcs_limit else None
    subtours = np.zeros((0, n_nodes), dtype=bool)
    best, sol = -math.inf, None
    for k in range(max(int(rounds), 1)):
        sol = OrderingQP(c, arcs=arcs, subtours=subtours, mu=mu).solve(solver=solver)
        best = max(best, sol.bound_s)
        if n <= 1 or sol.status not in ("optimal", "iteration_limit"):
            break
        added = False
        if arcs is not None and np.all(np.isfinite(sol.reduced[arc_mask(n_nodes)])):
            have = np.zeros((n_nodes, n_nodes), dtype=bool)
            have[arcs[:, 0], arcs[:, 1]] = True
            r = np.where(have | ~arc_mask(n_nodes), np.inf, np.nan_to_num(sol.reduced, nan=np.inf))
            top = min(int(max_new_arcs), n_nodes - 1)
            most = np.argpartition(r, top - 1, axis=1)[:, :top]  # the most negative of each row, in no order
            rows = np.repeat(np.arange(n_nodes), top)
            cols = most.ravel()
            neg = r[rows, cols] < -1e-9
            if np.any(neg):
                arcs = np.vstack([arcs, np.column_stack([rows[neg], cols[neg]])])
                added = True
        cuts = violated_subtours(sol.x)
        if cuts.shape[0]:
            subtours = np.vstack([subtours, cuts])
            added = True
        if not added:
            break
    return replace(sol, bound_s=best, rounds=k + 1)


def _cvxpy():
    try:
        import cvxpy
    except ImportError:  # pragma: no cover - cvxpy is a core dependency
        raise MissingDependency("cvxpy", "all", "The ordering QP") from None
    return cvxpy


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
        Lower bound (12); ``-inf`` where the QP gave no multipliers.
    file_order_cost_s : float, s
        Cost of the trajectories in file order, all forwards.
    status : str
        The QP's status (last round).
    rounds : int
        QP solves.
    """

    path: np.ndarray
    cost_s: float
    bound_s: float
    file_order_cost_s: float
    status: str
    rounds: int = 1

    @property
    def gap(self) -> float | None:
        """``(T - B) / T`` (0 when ``T = 0``); ``None`` without a bound."""
        if not math.isfinite(self.bound_s):
            return None
        if self.cost_s <= 0:
            return 0.0
        return max(0.0, (self.cost_s - self.bound_s) / self.cost_s)


def order_nodes(cost: np.ndarray, *, rounds: int = 8, full_arcs_limit: int = 30, candidate_units: int = 10,
                mu: float = 0.01, solver: str = "clarabel") -> Tour:
    """Order trajectories: the relaxation, rounding, local search from it and from file order (sections 3 to 7; ``tour_search.md``).

    Parameters
    ----------
    cost : (2 n + 1, 2 n + 1) float, s
        Transition costs over nodes (module docstring).
    rounds, full_arcs_limit, candidate_units, mu, solver
        As for :func:`relax`.

    Returns
    -------
    Tour
    """
    c = _check_cost(cost)
    n = c.shape[0] // 2
    solution = relax(c, mu=mu, full_arcs_limit=full_arcs_limit, candidate_units=candidate_units, rounds=rounds,
                     solver=solver)
    file_order = np.r_[0, 1 + 2 * np.arange(n)].astype(np.int64)
    candidates = [local_search(file_order, c)]
    if solution.status in ("optimal", "iteration_limit"):
        candidates.insert(0, local_search(round_to_path(solution.x, c), c))
    costs = [path_cost(p, c) for p in candidates]
    best = int(np.argmin(costs))  # first on ties: the QP's tour
    return Tour(candidates[best], costs[best], min(solution.bound_s, costs[best]), path_cost(file_order, c),
                solution.status, solution.rounds)
