"""The viewpoint program: place one laser line optimally over a set of targets.

The mathematics is in ``formulations/viewpoint_nlp.md``; equation numbers below
refer to it. A :class:`ViewpointNLP` holds the sensor, the problem shape and the
permanent cuts; :meth:`ViewpointNLP.build` makes the CasADi solver once per
shape, and :meth:`ViewpointNLP.solve` re-solves it with new targets, reach data
and cuts passed as parameters. Infeasibility is a status of the returned
:class:`~scanplan.formulations.viewpoint_data.Solution`, never an exception.
The reach, the cuts and the solution are data classes of
:mod:`scanplan.formulations.viewpoint_data`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

import numpy as np

from scanplan.errors import MissingDependency, PlanningError, SolverError
from scanplan.formulations.viewpoint_data import (
    Cut,
    HalfSpaceCut,
    PointClearanceCut,
    Reach,
    Solution,
    _dot,
    _positive,
)
from scanplan.frames import euler_zyz, frame_from_axes, viewpoint_frames
from scanplan.sensor import (
    PLANE_TOL_MM,
    Sensor,
    incidence_angles_deg,
    math_namespace,
    measure,
    ray_geometry,
    variance_terms,
)

__all__ = [
    "ViewpointNLP",
    "normal_offset_pose",
]

#: Smoothing of |alpha| and |beta| in the program's objective (equation 9), degrees.
EPS_DEG = 0.01
_UM2 = 1e6  # mm^2 -> um^2 (equation 12)

_INFEASIBLE = {"Infeasible_Problem_Detected", "Local_Infeasibility"}
_INFEASIBLE_IF_VIOLATED = {"Restoration_Failed", "Search_Direction_Becomes_Too_Small", "Elastic_Mode_Failed"}
_FATROP_FLAGS = {0: "Solve_Succeeded", 1: "Maximum_Iterations_Exceeded"}
_LIMIT = {"Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded", "Maximum_WallTime_Exceeded"}


def _casadi():
    try:
        import casadi
    except ImportError:  # pragma: no cover - casadi is a core dependency
        raise MissingDependency("casadi", "all", "The viewpoint program") from None
    return casadi


# ----------------------------------------------------------------------------- warm start


def normal_offset_pose(
    sensor: Sensor,
    targets: np.ndarray,
    normals: np.ndarray,
    reach: Reach | None = None,
) -> np.ndarray:
    """The normal-offset starting pose of section 8 (equation 22).

    Parameters
    ----------
    sensor : Sensor
    targets : (n, 3) float, mm
    normals : (n, 3) float, unit
    reach : Reach, optional
        Where given, the position is moved out of the reach sphere along the normal.

    Returns
    -------
    (7,) float
        ``x, y, z`` (mm), ``phi, theta, psi, gamma`` (degrees).
    """
    targets = np.asarray(targets, dtype=float)
    normals = np.asarray(normals, dtype=float)
    centroid = targets.mean(axis=0)
    nbar = normals.sum(axis=0)
    if np.linalg.norm(nbar) < 1e-9 * normals.shape[0]:
        nbar = normals[0]
    nbar = nbar / np.linalg.norm(nbar)
    spread = targets - centroid
    spread_perp = spread - np.outer(spread @ nbar, nbar)
    if targets.shape[0] > 1 and np.linalg.norm(spread_perp) > 1e-9:
        sweep = np.linalg.svd(spread_perp, full_matrices=False)[2][0]
    else:
        helper = np.eye(3)[np.argmin(np.abs(nbar))]
        sweep = np.cross(nbar, helper)
    frame = frame_from_axes(-nbar, sweep)
    extent = float(np.ptp(spread @ frame[:, 1])) if targets.shape[0] > 1 else 0.0
    gamma = sensor.fov_deg
    half_tan = math.tan(math.radians(0.9 * gamma) / 2)
    d0 = float(np.clip(max(sensor.best_standoff_mm, extent / (2 * half_tan)),
                       sensor.standoff_min_mm, sensor.standoff_max_mm))
    position = centroid + d0 * nbar
    if reach is not None and reach.radius_mm > 0:
        rel = centroid - reach.center_mm
        # largest s with |rel + s nbar| = radius
        b_half = float(rel @ nbar)
        disc = b_half**2 - (float(rel @ rel) - reach.radius_mm**2)
        if disc > 0:
            s_out = -b_half + math.sqrt(disc)
            if s_out > d0:
                position = centroid + s_out * nbar
    angles = euler_zyz(frame)
    return np.array([*position, *angles, gamma])


# ----------------------------------------------------------------------------- the program


def _cayley_entries(a):
    """Entries of ``C(a) = I + 2/(1 + a.a) ([a]x + [a]x^2)`` (equation 10), nested lists."""
    aa = a[0] * a[0] + a[1] * a[1] + a[2] * a[2]
    k = 2.0 / (1.0 + aa)
    skew = ((0.0, -a[2], a[1]), (a[2], 0.0, -a[0]), (-a[1], a[0], 0.0))
    return [
        [(1.0 if i == j else 0.0) + k * (skew[i][j] + a[i] * a[j] - (aa if i == j else 0.0)) for j in range(3)]
        for i in range(3)
    ]


def cayley_matrix(a: np.ndarray) -> np.ndarray:
    """Rotation matrix of a Gibbs vector ``a`` (equation 10), numpy."""
    a = np.asarray(a, dtype=float)
    return np.array(_cayley_entries(a), dtype=float)


@dataclass(frozen=True, eq=False)
class _Built:
    """A built program for one shape: the CasADi solver and how to lay out its data."""

    solver: Any
    slots: tuple[tuple[str, int], ...]
    lbg: np.ndarray
    ubg: np.ndarray


_DEFAULT_OPTIONS = {
    "ipopt": {
        "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-8, "ipopt.constr_viol_tol": 1e-8,
        "ipopt.max_iter": 200, "ipopt.expect_infeasible_problem": "yes", "print_time": False,
        "error_on_fail": False,
    },
    "sqpmethod": {
        "qpsol": "osqp",
        "qpsol_options": {"osqp": {"verbose": False, "eps_abs": 1e-10, "eps_rel": 1e-10, "max_iter": 10000,
                                   "polish": False}, "error_on_fail": False},
        "convexify_strategy": "eigen-clip", "max_iter": 100, "tol_pr": 1e-8, "tol_du": 1e-8,
        "print_header": False, "print_iteration": False, "print_status": False, "print_time": False,
        "error_on_fail": False,
    },
    "fatrop": {
        "structure_detection": "none", "fatrop.print_level": 0, "fatrop.tol": 1e-8, "fatrop.max_iter": 200,
        "print_time": False, "error_on_fail": False,
    },
}


def _merge(base: dict, extra: Mapping) -> dict:
    out = dict(base)
    for key, value in extra.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(dict(out[key]), value)
        else:
            out[key] = value
    return out


class ViewpointNLP:
    """The viewpoint program of ``formulations/viewpoint_nlp.md`` for one problem shape.

    Parameters
    ----------
    sensor : Sensor
    n_targets : int
        Number of target points a solve receives.
    objective : {"sum", "worst"}
        Mean variance (equation 12) or worst variance through an epigraph
        variable (equation 13).
    cuts : sequence of Cut
        Permanent cuts, part of every solve.
    solver : {"ipopt", "sqpmethod", "fatrop"}
        CasADi ``nlpsol`` plugin; ``sqpmethod`` solves its QPs with OSQP.
    options : mapping, optional
        CasADi solver options, merged over the defaults (section 9).
    plane_tol_mm : float, mm
        Half-thickness of the laser plane (equation 17).
    tol_viol : float
        Largest recomputed violation (mm or degrees) a solution may have and be
        called optimal.
    abs_form : {"epigraph", "smooth"}
        How ``|alpha|`` and ``|beta|`` enter the objective: exactly, through
        epigraph variables (equation 12b, default), or smoothed (equation 9).
    eps_deg : float, degrees
        Smoothing of ``|alpha|`` and ``|beta|`` for ``abs_form="smooth"``.
    cut_slots : int
        Fewest slots of each cut kind (section 7).
    cut_kinds : sequence of Cut classes
        Kinds that have slots from the first build on (both built-in kinds by
        default); a cut of another kind adds its kind and builds once more.
    sweep_weight : float, um^2
        Weight of the fan opening in the objective for a sensor with a
        controlled sweep (section 5).
    centre_weight : float, um^2
        Weight of the fan-centring term (equation 12c).

    Notes
    -----
    The built solvers are cached by shape: (targets, objective, cut slots per
    kind). A solve's cuts of a kind fill the least ``cut_slots * 2^k`` slots
    that hold them; a shape not met before is built once more. The shape
    depends on the solve's own cuts only, so a solve gives the same result
    whatever was solved before. ``n_builds`` counts the builds.
    """

    def __init__(
        self,
        sensor: Sensor,
        n_targets: int,
        objective: str = "sum",
        cuts: Sequence[Cut] = (),
        solver: str = "ipopt",
        options: Mapping[str, Any] | None = None,
        *,
        plane_tol_mm: float = PLANE_TOL_MM,
        tol_viol: float = 1e-5,
        abs_form: str = "epigraph",
        eps_deg: float = EPS_DEG,
        cut_slots: int = 4,
        cut_kinds: Sequence[type] = (HalfSpaceCut, PointClearanceCut),
        sweep_weight: float = 1e-3,
        centre_weight: float = 1.0,
    ) -> None:
        def check(ok: bool, what: str, expected: str, got: Any) -> None:
            if not ok:
                raise PlanningError(f"ViewpointNLP: {what}: expected {expected}, got {got!r}")

        def integer(x: Any) -> bool:
            return isinstance(x, (int, np.integer)) and not isinstance(x, bool)

        check(isinstance(sensor, Sensor), "sensor", "a Sensor", type(sensor).__name__)
        check(integer(n_targets) and n_targets >= 1, "n_targets", "an integer >= 1", n_targets)
        check(objective in ("sum", "worst"), "objective", "'sum' or 'worst'", objective)
        check(solver in _DEFAULT_OPTIONS, "solver", f"one of {sorted(_DEFAULT_OPTIONS)}", solver)
        check(abs_form in ("epigraph", "smooth"), "abs_form", "'epigraph' or 'smooth'", abs_form)
        check(integer(cut_slots) and cut_slots >= 1, "cut_slots", "an integer >= 1", cut_slots)
        self.plane_tol_mm = _positive("ViewpointNLP: plane_tol_mm", plane_tol_mm)
        self.tol_viol = _positive("ViewpointNLP: tol_viol", tol_viol)
        self.eps_deg = _positive("ViewpointNLP: eps_deg", eps_deg, zero=True)
        self.sweep_weight = _positive("ViewpointNLP: sweep_weight", sweep_weight, zero=True)
        self.centre_weight = _positive("ViewpointNLP: centre_weight", centre_weight, zero=True)
        self.sensor = sensor
        self.n_targets = int(n_targets)
        self.objective = objective
        self.cuts = tuple(self._check_cuts(cuts))
        self.solver = solver
        self.options = _merge(_DEFAULT_OPTIONS[solver], options or {})
        self.abs_form = abs_form
        self.scale_mm = 0.5 * (sensor.standoff_min_mm + sensor.standoff_max_mm)
        self._cut_slots = int(cut_slots)
        self._kinds: dict[str, type] = {}
        self._slots: dict[str, int] = {}
        self._cache: dict[tuple, _Built] = {}
        self._n_builds = 0
        for kind in cut_kinds:
            if not (isinstance(kind, type) and hasattr(kind, "kind") and hasattr(kind, "constraint")):
                raise PlanningError(f"ViewpointNLP: cut_kinds: expected Cut classes, got {kind!r}")
            self._kinds.setdefault(kind.kind, kind)
            self._slots.setdefault(kind.kind, self._cut_slots)
        self._register(self.cuts)

    def _eps(self) -> float:
        """Smoothing of |x| in the objective: none with the epigraph form."""
        return 0.0 if self.abs_form == "epigraph" else self.eps_deg

    # -- shape -------------------------------------------------------------------------

    @staticmethod
    def _check_cuts(cuts: Sequence[Cut]) -> list[Cut]:
        out = []
        for cut in cuts:
            if not isinstance(cut, Cut):
                raise PlanningError(f"ViewpointNLP: expected Cut objects, got {type(cut).__name__}")
            out.append(cut)
        return out

    def _register(self, cuts: Sequence[Cut]) -> None:
        counts: dict[str, int] = {}
        for cut in cuts:
            kind = cut.kind
            known = self._kinds.setdefault(kind, type(cut))
            if known.constraint is not type(cut).constraint:
                raise PlanningError(f"ViewpointNLP: two cut classes share the kind {kind!r}")
            counts[kind] = counts.get(kind, 0) + 1
        # the least cut_slots * 2^k slots that hold the cuts: the shape follows from these cuts alone,
        # not from earlier solves, so that a solve's result does not depend on what was solved before
        for kind in self._slots.keys() | counts.keys():
            slots = self._cut_slots
            while slots < counts.get(kind, 0):
                slots *= 2
            self._slots[kind] = slots

    @property
    def n_builds(self) -> int:
        """How many CasADi solvers this object has built."""
        return self._n_builds

    def _key(self) -> tuple[tuple[str, int], ...]:
        return tuple(sorted(self._slots.items()))

    def build(self) -> ViewpointNLP:
        """Build (or fetch from the cache) the solver for the current shape; returns self."""
        self._built()
        return self

    def _built(self) -> _Built:
        key = self._key()
        if key not in self._cache:
            self._cache[key] = self._build(key)
            self._n_builds += 1
        return self._cache[key]

    def _build(self, slots: tuple[tuple[str, int], ...]) -> _Built:
        ca = _casadi()
        xp = math_namespace("casadi")
        sensor, n, L = self.sensor, self.n_targets, self.scale_mm
        xi = ca.SX.sym("xi", 3)
        a = ca.SX.sym("a", 3)
        variables = [xi, a]
        if sensor.controlled_sweep:
            g_sweep = ca.SX.sym("g_sweep")
            variables.append(g_sweep)
            half_tan = ca.tan(g_sweep * (math.radians(sensor.fov_deg) / 2))
        else:
            half_tan = math.tan(math.radians(sensor.fov_deg) / 2)
        if self.objective == "worst":
            tau = ca.SX.sym("tau")
            variables.append(tau)
        epigraph = self.abs_form == "epigraph"
        if epigraph:  # (12b): |alpha_k| <= alpha_max s_k, |beta_k| <= beta_max u_k
            s_abs = ca.SX.sym("s_abs", n)
            u_abs = ca.SX.sym("u_abs", n)
            variables += [s_abs, u_abs]
        P = ca.SX.sym("P", n, 3)
        N = ca.SX.sym("N", n, 3)
        R_ref = ca.SX.sym("R_ref", 3, 3)
        reach = ca.SX.sym("reach", 4)
        slot_params = [ca.SX.sym(kind, count, self._kinds[kind].n_params) for kind, count in slots]

        center = tuple(L * xi[i] for i in range(3))
        rot = ca.mtimes(R_ref, ca.blockcat(_cayley_entries([a[0], a[1], a[2]])))  # equation 10
        frame = tuple(tuple(rot[i, j] for i in range(3)) for j in range(3))
        ray = ray_geometry(center, frame, (P[:, 0], P[:, 1], P[:, 2]), (N[:, 0], N[:, 1], N[:, 2]), xp)
        alpha, beta, _ = incidence_angles_deg(ray, xp)
        if epigraph:
            vd, va, vb = variance_terms(sensor, ray.d, sensor.alpha_max_deg * s_abs,
                                        sensor.beta_max_deg * u_abs, xp, absolute=False)
        else:
            vd, va, vb = variance_terms(sensor, ray.d, alpha, beta, xp, self.eps_deg)
        var_um2 = _UM2 * (vd + va + vb)

        d_mid = 0.5 * (sensor.standoff_min_mm + sensor.standoff_max_mm)
        d_half = 0.5 * (sensor.standoff_max_mm - sensor.standoff_min_mm)
        t_a = math.tan(math.radians(sensor.alpha_max_deg))
        t_b = math.tan(math.radians(sensor.beta_max_deg))
        rows, lbg, ubg = [], [], []

        def add(expr, lo, hi):
            rows.append(expr)
            size = expr.numel()
            lbg.append(np.full(size, lo))
            ubg.append(np.full(size, hi))

        add((ray.d - d_mid) / d_half, -1.0, 1.0)  # (14)
        add(ray.nu_alpha - t_a * ray.nu_rho, -np.inf, 0.0)  # (15)
        add(-ray.nu_alpha - t_a * ray.nu_rho, -np.inf, 0.0)
        add(ray.nu_beta - t_b * ray.nu_rho, -np.inf, 0.0)
        add(-ray.nu_beta - t_b * ray.nu_rho, -np.inf, 0.0)
        add((ray.r_s - half_tan * ray.r_b) / L, -np.inf, 0.0)  # (16)
        add((-ray.r_s - half_tan * ray.r_b) / L, -np.inf, 0.0)
        plane = self.plane_tol_mm / L
        add(ray.r_t / L, -plane, plane)  # (17)
        if epigraph:  # (12b)
            add(alpha / sensor.alpha_max_deg - s_abs, -np.inf, 0.0)
            add(-alpha / sensor.alpha_max_deg - s_abs, -np.inf, 0.0)
            add(beta / sensor.beta_max_deg - u_abs, -np.inf, 0.0)
            add(-beta / sensor.beta_max_deg - u_abs, -np.inf, 0.0)
        offset = [center[i] - reach[i] for i in range(3)]
        add((_dot(offset, offset) - reach[3] ** 2) / L**2, 0.0, np.inf)  # (18)
        for (kind, count), params in zip(slots, slot_params):
            cls = self._kinds[kind]
            for j in range(count):
                add(cls.constraint(center, frame, params[j, :], L), 0.0, np.inf)  # (20), (21)
        if self.objective == "sum":
            f = ca.sum1(var_um2) / n  # (12)
        else:
            f = tau  # (13)
            add(var_um2 - tau, -np.inf, 0.0)
        # (12c): centre the fan on the targets; exact, it vanishes at every optimum
        centring = ca.sum1(ray.r_s / ray.r_b) / (n * half_tan)
        f = f + self.centre_weight * centring**2
        if sensor.controlled_sweep:
            f = f + self.sweep_weight * g_sweep

        x = ca.vertcat(*variables)
        p = ca.vertcat(ca.vec(P), ca.vec(N), ca.vec(R_ref), reach, *[ca.vec(sp) for sp in slot_params])
        g = ca.vertcat(*rows)
        try:
            solver = ca.nlpsol("viewpoint", self.solver, {"x": x, "p": p, "f": f, "g": g}, self.options)
        except RuntimeError as exc:
            raise SolverError(
                f"CasADi could not build the {self.solver!r} solver: {exc}. "
                "Check the solver name and its options."
            ) from None
        return _Built(solver, slots, np.concatenate(lbg), np.concatenate(ubg))

    # -- solve -------------------------------------------------------------------------

    def _check_targets(self, targets, normals) -> tuple[np.ndarray, np.ndarray]:
        n = self.n_targets
        pts = np.asarray(targets, dtype=float)
        nrm = np.asarray(normals, dtype=float)
        for name, arr in (("targets", pts), ("normals", nrm)):
            if arr.shape != (n, 3):
                raise PlanningError(f"ViewpointNLP.solve: {name}: expected ({n}, 3), got {arr.shape}")
            if not np.all(np.isfinite(arr)):
                raise PlanningError(f"ViewpointNLP.solve: {name}: expected finite values")
        lengths = np.linalg.norm(nrm, axis=1)
        bad = np.abs(lengths - 1.0) > 1e-6
        if np.any(bad):
            k = int(np.argmax(bad))
            raise PlanningError(
                f"ViewpointNLP.solve: normals: expected unit vectors, got length {lengths[k]:.9g} at row {k}"
            )
        return pts, nrm

    def solve(
        self,
        targets: np.ndarray,
        normals: np.ndarray,
        reach: Reach | None = None,
        init: np.ndarray | None = None,
        cuts: Sequence[Cut] = (),
    ) -> Solution:
        """Solve the program for these targets.

        Parameters
        ----------
        targets : (n_targets, 3) float, mm
            Points the laser line must measure.
        normals : (n_targets, 3) float
            Their unit normals, pointing to the side the sensor must see.
        reach : Reach, optional
            Reach sphere and workspace box (equations 18, 19); none by default.
        init : (6|7,) float, optional
            Starting pose; the normal-offset pose (section 8) by default.
        cuts : sequence of Cut
            Cuts for this solve, in addition to the permanent ones.

        Returns
        -------
        Solution
            Its status says whether the pose is optimal; infeasible programs
            return a solution too.

        Raises
        ------
        PlanningError
            Inputs of the wrong shape or values.
        SolverError
            The CasADi backend failed (not: the program is infeasible).
        """
        pts, nrm = self._check_targets(targets, normals)
        reach = reach if reach is not None else Reach()
        if not isinstance(reach, Reach):
            raise PlanningError(f"ViewpointNLP.solve: reach: expected a Reach, got {type(reach).__name__}")
        extra = self._check_cuts(cuts)
        all_cuts = self.cuts + tuple(extra)
        self._register(all_cuts)
        built = self._built()
        sensor, L = self.sensor, self.scale_mm

        if init is None:
            start = normal_offset_pose(sensor, pts, nrm, reach)
        else:
            start = np.asarray(init, dtype=float)
            if start.shape not in ((6,), (7,)) or not np.all(np.isfinite(start)):
                raise PlanningError(f"ViewpointNLP.solve: init: expected a finite (6,) or (7,) pose, got {start.shape}")
            if start.shape == (6,):
                start = np.append(start, sensor.fov_deg)
        r_ref = viewpoint_frames(start[None, :6])[0]
        x0 = [start[:3] / L, np.zeros(3)]
        lbx = [reach.box_min_mm / L, np.full(3, -np.inf)]
        ubx = [reach.box_max_mm / L, np.full(3, np.inf)]
        if sensor.controlled_sweep:
            gmin = sensor.sweep_min_deg / sensor.fov_deg
            x0.append([float(np.clip(start[6] / sensor.fov_deg, gmin, 1.0))])
            lbx.append([gmin])
            ubx.append([1.0])
        m0 = measure(sensor, start, pts, nrm)
        if self.objective == "worst":
            vd, va, vb = variance_terms(sensor, m0.d_mm, m0.alpha_deg, m0.beta_deg,
                                        math_namespace("numpy"), self._eps())
            x0.append([_UM2 * float(np.max(vd + va + vb))])
            lbx.append([-np.inf])
            ubx.append([np.inf])
        if self.abs_form == "epigraph":
            for angle, limit in ((m0.alpha_deg, sensor.alpha_max_deg), (m0.beta_deg, sensor.beta_max_deg)):
                mag = np.nan_to_num(np.abs(angle) / limit, nan=1.0)
                x0.append(np.clip(mag + 1e-3, 1e-3, 1.0))
                lbx.append(np.zeros(self.n_targets))
                ubx.append(np.ones(self.n_targets))

        params = [pts.flatten("F"), nrm.flatten("F"), r_ref.flatten("F"),
                  np.append(reach.center_mm, reach.radius_mm)]
        by_kind: dict[str, list[Cut]] = {}
        for cut in all_cuts:
            by_kind.setdefault(cut.kind, []).append(cut)
        for kind, count in built.slots:
            cls = self._kinds[kind]
            block = np.tile(cls.neutral_params(L), (count, 1))
            for j, cut in enumerate(by_kind.get(kind, [])):
                block[j] = cut.params(pts)
            params.append(block.flatten("F"))

        x_start = np.concatenate([np.ravel(v) for v in x0])
        tic = time.perf_counter()
        try:
            res = built.solver(
                x0=x_start,
                p=np.concatenate(params),
                lbx=np.concatenate([np.ravel(v) for v in lbx]),
                ubx=np.concatenate([np.ravel(v) for v in ubx]),
                lbg=built.lbg,
                ubg=built.ubg,
            )
        except RuntimeError as exc:
            if "elastic mode" not in str(exc):
                raise SolverError(
                    f"the {self.solver!r} backend failed: {exc}. Try solver='ipopt', or check the options."
                ) from None
            # sqpmethod's elastic mode gives up by raising: report the start pose
            res = {"x": x_start}
            stats = {"return_status": "Elastic_Mode_Failed", "success": False}
        else:
            try:
                stats = built.solver.stats()
            except RuntimeError:  # sqpmethod cannot always report on a failed QP
                stats = {"return_status": "stats_unavailable", "success": False}
        elapsed = time.perf_counter() - tic
        x = np.asarray(res["x"], dtype=float).ravel()
        return self._solution(built, x, r_ref, pts, nrm, reach, all_cuts, stats, elapsed)

    def _solution(self, built, x, r_ref, pts, nrm, reach, cuts, stats, elapsed) -> Solution:
        sensor, L = self.sensor, self.scale_mm
        position = L * x[:3]
        frame = r_ref @ cayley_matrix(x[3:6])  # equation 10
        gamma = sensor.fov_deg * x[6] if sensor.controlled_sweep else sensor.fov_deg
        pose = np.array([*position, *euler_zyz(frame), gamma])
        pose.setflags(write=False)
        m = measure(sensor, pose, pts, nrm, plane_tol_mm=self.plane_tol_mm)
        vd, va, vb = variance_terms(sensor, m.d_mm, m.alpha_deg, m.beta_deg,
                                    math_namespace("numpy"), self._eps())
        var = vd + va + vb
        objective = float(np.sum(var) if self.objective == "sum" else np.max(var))
        reach_v, work_v = reach.violations(position)
        viol = {
            "standoff": float(np.max(np.maximum(sensor.standoff_min_mm - m.d_mm, m.d_mm - sensor.standoff_max_mm))),
            "incidence_alpha": float(np.max(np.abs(m.alpha_deg) - sensor.alpha_max_deg)),
            "incidence_beta": float(np.max(np.abs(m.beta_deg) - sensor.beta_max_deg)),
            "fov": float(np.max(np.abs(m.sweep_deg) - gamma / 2)),
            "plane": float(np.max(np.abs(m.offset_mm) - self.plane_tol_mm)),
            "reach": reach_v,
            "workspace": work_v,
            "cuts": max((cut.violation_mm(position, frame, pts) for cut in cuts), default=0.0),
        }
        viol = {key: (max(value, 0.0) if np.isfinite(value) else math.inf) for key, value in viol.items()}
        return_status = str(stats.get("return_status", "unknown"))
        unified = str(stats.get("unified_return_status", ""))
        if self.solver == "fatrop":  # fatrop reports an integer flag: 0 success, 1 iteration limit
            flag = int(stats.get("fatrop", {}).get("return_flag", -1))
            return_status = _FATROP_FLAGS.get(flag, f"fatrop_return_flag_{flag}")
        status = self._classify(return_status, unified, bool(stats.get("success", False)), max(viol.values()))
        return Solution(
            status=status,
            pose=pose,
            objective=objective,
            d_mm=m.d_mm,
            alpha_deg=m.alpha_deg,
            beta_deg=m.beta_deg,
            sigma_mm=m.sigma_mm,
            sweep_deg=m.sweep_deg,
            offset_mm=m.offset_mm,
            violations=MappingProxyType(viol),
            iterations=int(stats.get("iter_count", -1)),
            solve_time_s=elapsed,
            solver=self.solver,
            return_status=return_status,
        )

    def _classify(self, return_status: str, unified: str, success: bool, max_violation: float) -> str:
        """Status from the backend's report and the recomputed violation (section 9)."""
        violated = not max_violation <= self.tol_viol
        if return_status in _LIMIT or unified == "SOLVER_RET_LIMITED":
            return "iteration_limit"
        if success:
            return "infeasible" if violated else "optimal"
        if return_status in _INFEASIBLE or unified == "SOLVER_RET_INFEASIBLE":
            return "infeasible"
        if violated and (return_status in _INFEASIBLE_IF_VIOLATED or return_status.startswith("fatrop_return_flag")):
            return "infeasible"
        return "solver_error"
