"""The strategy against the naive baseline: plan, order, simulate and evaluate both (the paper's table).

Each plan is put in execution order first (:func:`scanplan.ordering.order_plan`:
the ordering QP, rounding and local search over its trajectories), then
simulated with the sensor's noise (:func:`scanplan.simulation.simulate_plan`),
each trajectory's points are kept on the face it was planned for
(:func:`scanplan.evaluation.select_points`, the paper's Figure 13) and, where the
strategy's trajectories overlap, only those of the trajectory predicted to
measure each cell best (:func:`scanplan.evaluation.best_view_points`); the kept
points are evaluated against the exact model (:func:`scanplan.evaluation.evaluate`).
The baseline keeps every point, as an operator would; its mean thinned the same
way is reported beside it (``baseline_best_views``).
The estimated scan time is the ordered tour's: scanning moves at
``scan_speed_mm_s`` plus the moves between scans at ``travel_speed_mm_s``.

Both plans are also read against the accuracy floor (:mod:`scanplan.planning.floor`,
``formulations/accuracy_floor.md``): the least expected distance any free sight
line gives each model sample. Means are then taken per unit area (each covered
sample takes the distance of the plan's evaluated point nearest to it, and the
samples are weighted by the area they stand for), so that the
floor over the area a plan measures bounds that plan's mean from below, and
the floor over the strategy's area divided by the baseline's mean bounds the
ratio any plan measuring that area could reach.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from scanplan.errors import ScanplanError
from scanplan.evaluation import Evaluation, EvaluationOptions, best_view_points, coverage, evaluate, select_points
from scanplan.model_distance import ModelIndex, model_index

__all__ = ["PlanOutcome", "Comparison", "carry_out", "compare"]


@dataclass(frozen=True, eq=False)
class PlanOutcome:
    """A plan carried out in simulation and evaluated.

    Attributes
    ----------
    plan : scanplan.plan.Plan
        As carried out (in execution order, with its ``sequence`` when ordered).
    simulation : scanplan.simulation.ScanSimulation
    kept : (n,) bool
        Points kept by the per-surface selection (:func:`scanplan.evaluation.select_points`).
    evaluation : Evaluation
        Of the kept points.
    scan_time_s : float, s
        Of the plan in its execution order.
    file_order_scan_time_s : float, s
        Of the same viewpoints in the order the plan was given.
    covered : (N,) bool
        Model samples (of the comparison's :class:`ModelIndex`) with a kept point
        of their face within the coverage radius.
    sample : (e,) int
        The model sample nearest to each evaluated point.
    """

    plan: Any
    simulation: Any
    kept: np.ndarray
    evaluation: Evaluation
    scan_time_s: float
    file_order_scan_time_s: float
    covered: np.ndarray
    sample: np.ndarray

    def sample_distances(self, index: ModelIndex) -> np.ndarray:
        """Distance of the evaluated point nearest to each covered model sample (NaN elsewhere), mm.

        The plan's distances spread over the area it measured, for means per unit area.
        """
        out = np.full(self.covered.shape, np.nan)
        pts = self.simulation.cloud.points_mm[np.flatnonzero(self.kept)[self.evaluation.evaluated]]
        if pts.shape[0] and self.covered.any():
            _, k = cKDTree(pts).query(index.points_mm[self.covered], k=1)
            out[self.covered] = self.evaluation.projection.distance_mm[np.asarray(k, dtype=int)]
        return out

    def mean_on(self, samples: np.ndarray) -> float | None:
        """Mean distance of the evaluated points nearest to the flagged model samples, mm."""
        d = self.evaluation.projection.distance_mm[samples[self.sample]]
        return float(d.mean()) if d.size else None

    def summary(self) -> dict:
        o = self.evaluation.overall
        seq = self.plan.sequence or {}
        return {
            "mean_mm": o.mean_mm, "rms_mm": o.rms_mm, "p95_mm": o.p95_mm, "max_mm": o.max_mm,
            "coverage": o.coverage, "viewpoints": len(self.plan.viewpoints),
            "trajectories": len(self.plan.trajectories), "scan_time_s": self.scan_time_s,
            "file_order_scan_time_s": self.file_order_scan_time_s,
            "travel_mm": seq.get("travel_mm"), "tour_gap": seq.get("gap"),
            "points": len(self.simulation.cloud), "points_kept": int(np.count_nonzero(self.kept)),
            "points_evaluated": int(self.evaluation.evaluated.size),
        }


@dataclass(frozen=True, eq=False)
class Comparison:
    """The plan with the strategy against the naive baseline (the paper's table)."""

    strategy: PlanOutcome
    baseline: PlanOutcome
    weights: np.ndarray | None = None
    floor: Any = None
    floor_samples: np.ndarray | None = None
    index: ModelIndex | None = None
    baseline_thinned: dict | None = None

    @property
    def ratio(self) -> float | None:
        """Mean distance with the strategy over the mean distance without it."""
        a, b = self.strategy.evaluation.overall.mean_mm, self.baseline.evaluation.overall.mean_mm
        return a / b if a is not None and b else None

    def common(self, weights: np.ndarray) -> dict:
        """The two plans on the area both cover: its share and the mean distances there.

        Parameters
        ----------
        weights : (N,) float, mm^2
            Area of each model sample.
        """
        both = self.strategy.covered & self.baseline.covered
        a, b = self.strategy.mean_on(both), self.baseline.mean_on(both)
        return {"area_share": float(weights[both].sum() / weights.sum()), "strategy_mean_mm": a, "baseline_mean_mm": b,
                "ratio": a / b if a is not None and b else None}

    def against_floor(self) -> dict | None:
        """Area-weighted means of both plans and the accuracy floor under them (module docstring).

        Returns
        -------
        dict or None
            ``None`` without a floor. Otherwise: ``samples`` (model samples the
            floor was computed on), ``spacing_deg``, ``reachable_share`` (share of
            the area some free sight line reaches); per plan (``strategy``,
            ``baseline``) its ``area_mean_mm`` over the samples it measured and the
            ``floor_mm`` over the same samples; ``ratio_area`` (strategy over
            baseline, area-weighted); ``ratio_floor``: the strategy's floor over the
            baseline's mean, the least area-weighted ratio any plan measuring the
            strategy's area could show; and ``common``, the same on the samples both
            plans measured.
        """
        if self.floor is None or self.weights is None or self.index is None:
            return None
        w = self.weights
        pick = self.floor_samples
        reach = np.zeros(w.size, dtype=bool)
        reach[pick] = self.floor.reachable
        fdist = np.full(w.size, np.nan)
        fdist[pick] = self.floor.distance_mm
        in_pick = np.zeros(w.size, dtype=bool)
        in_pick[pick] = True

        def weighted(values, mask):
            return float(np.average(values[mask], weights=w[mask])) if mask.any() and w[mask].sum() > 0 else None

        field = {"strategy": self.strategy.sample_distances(self.index), "baseline": self.baseline.sample_distances(self.index)}
        out = {"samples": int(pick.size), "spacing_deg": self.floor.spacing_deg,
               "reachable_share": float(w[pick][self.floor.reachable].sum() / w[pick].sum())}
        for name, o in (("strategy", self.strategy), ("baseline", self.baseline)):
            out[name] = {"area_mean_mm": weighted(field[name], o.covered),
                         "floor_mm": weighted(fdist, o.covered & in_pick & reach),
                         "measured_unreachable_share": float(w[o.covered & in_pick & ~reach].sum() / w[pick].sum())}
        both = self.strategy.covered & self.baseline.covered
        s_mean, b_mean = out["strategy"]["area_mean_mm"], out["baseline"]["area_mean_mm"]
        s_floor = out["strategy"]["floor_mm"]
        out["ratio_area"] = s_mean / b_mean if s_mean is not None and b_mean else None
        out["ratio_floor"] = s_floor / b_mean if s_floor is not None and b_mean else None
        c_floor = weighted(fdist, both & in_pick & reach)
        c_s, c_b = weighted(field["strategy"], both), weighted(field["baseline"], both)
        out["common"] = {"area_share": float(w[both].sum() / w.sum()), "floor_mm": c_floor,
                         "strategy_area_mean_mm": c_s, "baseline_area_mean_mm": c_b,
                         "ratio_area": c_s / c_b if c_s is not None and c_b else None,
                         "ratio_floor": c_floor / c_b if c_floor is not None and c_b else None}
        return out

    def to_json(self) -> dict:
        out = {"strategy": self.strategy.summary(), "baseline": self.baseline.summary(), "ratio": self.ratio}
        if self.weights is not None:
            out["common_area"] = self.common(self.weights)
        floor = self.against_floor()
        if floor is not None:
            out["floor"] = floor
        if self.baseline_thinned is not None:
            out["baseline_best_views"] = self.baseline_thinned
        return out


def carry_out(plan, part, sensor, *, part_mesh, index: ModelIndex, seed: int = 0, order: bool = True,
              best_views: bool = False, simulation_options=None,
              evaluation_options: EvaluationOptions | None = None) -> PlanOutcome:
    """Order a plan, simulate it, keep each trajectory's surface of interest, evaluate and time it.

    Parameters
    ----------
    plan : scanplan.plan.Plan
    part : scanplan.cad.part.Part
    sensor : Sensor
    part_mesh, index
        Of the part in the plan's frame.
    seed : int
        Noise seed of the simulation.
    order : bool
        Put the plan in execution order first (:func:`scanplan.ordering.order_plan`);
        a plan that already carries a sequence is kept as it is. Without, the
        viewpoints are carried out in the order the plan gives.
    best_views : bool
        Where the plan's trajectories overlap, keep in each cell only the points of
        the one predicted to measure it best (:func:`scanplan.evaluation.best_view_points`).
    simulation_options, evaluation_options
        As for :func:`scanplan.simulation.simulate_plan` and :func:`scanplan.evaluation.evaluate`.

    Returns
    -------
    PlanOutcome
    """
    from scanplan.ordering import order_plan
    from scanplan.simulation import scan_time_s, simulate_plan

    before = scan_time_s(plan, sensor)
    if order and plan.sequence is None:
        plan = order_plan(plan, sensor)
    sim = simulate_plan(plan, part, sensor, seed, options=simulation_options, part_mesh=part_mesh)
    kept = select_points(sim.cloud, plan, part_mesh)
    if best_views:
        kept = best_view_points(sim.cloud, kept)
    cloud = sim.cloud.subset(kept)
    ev = evaluate(cloud, part, index=index, options=evaluation_options)
    seconds = float(plan.sequence["scan_time_s"]) if plan.sequence is not None else scan_time_s(plan, sensor)
    radius = (evaluation_options or EvaluationOptions()).coverage_radius_mm
    covered = coverage(index, cloud.points_mm, radius)
    _, sample = cKDTree(index.points_mm).query(cloud.points_mm[ev.evaluated], k=1)
    return PlanOutcome(plan, sim, kept, ev, seconds, before, covered, np.asarray(sample, dtype=int).reshape(-1))


def compare(
    part,
    sensor,
    *,
    plan_options=None,
    strategy=None,
    baseline=None,
    seed: int = 0,
    order: bool = True,
    simulation_options=None,
    evaluation_options: EvaluationOptions | None = None,
    floor_samples: int = 50_000,
    best_views: bool = True,
    progress=None,
    jobs: int = 1,
) -> Comparison:
    """Plan, order, simulate and evaluate a part with the strategy and with the naive baseline.

    Parameters
    ----------
    part : scanplan.cad.part.Part
    sensor : Sensor
    plan_options : PlanOptions, optional
        For the strategy's plan and both plans' predictions.
    strategy, baseline : Plan, optional
        Plans to use instead of making them (:func:`scanplan.planning.part.plan_part`,
        :func:`scanplan.planning.baseline.naive_plan`); both must be in the part's frame.
    seed : int
        Noise seed of the simulations.
    order : bool
        Order both plans before simulating them (:func:`carry_out`).
    simulation_options : SimulationOptions, optional
    evaluation_options : EvaluationOptions, optional
    floor_samples : int
        Model samples (drawn at random with ``seed``) on which the accuracy floor
        is computed (:meth:`Comparison.against_floor`); 0 for none.
    best_views : bool
        Keep, where the strategy's trajectories overlap, the points of the one
        predicted to measure each cell best (:func:`scanplan.evaluation.best_view_points`).
    progress : callable, optional
        Called with a short description of each stage.
    jobs : int
        Worker processes planning the strategy's faces (0: one per core; the
        plan is the same whatever their number).

    Returns
    -------
    Comparison
        Both plans in execution order, scan times of the ordered tours.
    """
    from scanplan.planning.baseline import naive_plan
    from scanplan.planning.options import PlanOptions
    from scanplan.planning.part import plan_part

    note = progress or (lambda text: None)
    options = plan_options or PlanOptions()
    for name, plan in (("strategy", strategy), ("baseline", baseline)):
        if plan is not None and not np.allclose(np.asarray(plan.part_to_frame, float), np.eye(4)):
            raise ScanplanError(f"compare: the {name} plan is in the {plan.frame_name} frame; expected the part's own frame")
    if strategy is None:
        note("planning with the strategy")
        strategy = plan_part(part, sensor, options, jobs=jobs)
    if baseline is None:
        note("planning the naive baseline")
        baseline = naive_plan(part, sensor, replace(options, reach="none"))
    note("tessellating and sampling the part")
    tol = (simulation_options.mesh_tolerance_mm if simulation_options else None) or 1e-3 * part.diagonal_mm
    mesh = part.tessellate(tol)
    eopts = evaluation_options or EvaluationOptions()
    index = model_index(part.faces, mesh, eopts.sample_spacing_mm)
    outcomes = []
    for name, plan in (("strategy", strategy), ("baseline", baseline)):
        note(f"ordering, simulating and evaluating the {name}")
        outcomes.append(carry_out(plan, part, sensor, part_mesh=mesh, index=index, seed=seed, order=order,
                                  best_views=best_views and name == "strategy", simulation_options=simulation_options,
                                  evaluation_options=eopts))
    # the operator keeps every point; for the record, the baseline thinned the way the strategy's points are
    base = outcomes[1]
    thin = best_view_points(base.simulation.cloud, base.kept)
    thin_ev = evaluate(base.simulation.cloud.subset(thin), part, index=index, options=eopts)
    thinned = {"mean_mm": thin_ev.overall.mean_mm, "points": int(np.count_nonzero(thin))}
    weights = np.asarray(index.weight_mm2, dtype=float)
    if floor_samples <= 0:
        return Comparison(*outcomes, weights=weights, baseline_thinned=thinned)
    note("computing the accuracy floor")
    pick, floor = _floor(part, sensor, mesh, tol, index, floor_samples, seed)
    return Comparison(*outcomes, weights=weights, floor=floor, floor_samples=pick, index=index, baseline_thinned=thinned)


def _floor(part, sensor, mesh, tol: float, index: ModelIndex, count: int, seed: int):
    """The accuracy floor on ``count`` random model samples, normals turned outward as the planner turns them."""
    from scanplan.geometry.nurbs import surface_normals
    from scanplan.planning.floor import accuracy_floor
    from scanplan.visibility.orientation import orient_outward
    from scanplan.visibility.scene import Scene

    scene = Scene.from_part_mesh(mesh, tessellation_tol_mm=tol)
    oriented, _ = orient_outward(part, scene)
    n = index.points_mm.shape[0]
    pick = np.sort(np.random.default_rng(seed).choice(n, size=min(n, int(count)), replace=False))
    normals = np.empty((pick.size, 3))
    fi = index.face_index[pick]
    for k in np.unique(fi):
        sel = fi == k
        uv = index.uv[pick[sel]]
        normals[sel] = surface_normals(oriented.faces[k].surface, uv[:, 0], uv[:, 1])
    return pick, accuracy_floor(scene, sensor, index.points_mm[pick], normals)
