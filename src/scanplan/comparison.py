"""The strategy against the naive baseline: plan, order, simulate and evaluate both (the paper's table).

Each plan is put in execution order first (:func:`scanplan.ordering.order_plan`:
the ordering QP, rounding and local search over its trajectories), then
simulated with the sensor's noise (:func:`scanplan.simulation.simulate_plan`),
each trajectory's points are kept on the face it was planned for
(:func:`scanplan.evaluation.select_points`, the paper's Figure 13), and the kept
points are evaluated against the exact model (:func:`scanplan.evaluation.evaluate`).
The estimated scan time is the ordered tour's: scanning moves at
``scan_speed_mm_s`` plus the moves between scans at ``travel_speed_mm_s``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from scipy.spatial import cKDTree

from scanplan.errors import ScanplanError
from scanplan.evaluation import Evaluation, EvaluationOptions, ModelIndex, coverage, evaluate, model_index, select_points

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

    def to_json(self) -> dict:
        out = {"strategy": self.strategy.summary(), "baseline": self.baseline.summary(), "ratio": self.ratio}
        if self.weights is not None:
            out["common_area"] = self.common(self.weights)
        return out


def carry_out(plan, part, sensor, *, part_mesh, index: ModelIndex, seed: int = 0, order: bool = True,
              simulation_options=None, evaluation_options: EvaluationOptions | None = None) -> PlanOutcome:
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
    progress=None,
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
    progress : callable, optional
        Called with a short description of each stage.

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
        strategy = plan_part(part, sensor, options)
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
                                  simulation_options=simulation_options, evaluation_options=eopts))
    return Comparison(*outcomes, weights=np.asarray(index.weight_mm2, dtype=float))
