"""The comparison orders both plans before carrying them out; scan time is the ordered tour's."""

from __future__ import annotations

import warnings

import pytest

from scanplan.cad.part import load_part
from scanplan.comparison import carry_out, compare
from scanplan.model_distance import model_index
from scanplan.planning.options import PlanOptions
from scanplan.planning.part import plan_part
from scanplan.sensor import load_sensor
from scanplan.simulation import scan_time_s

SENSOR = load_sensor("nrcc")


@pytest.fixture(scope="module")
def part():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_part("data/parts/BoredCube.igs")


def test_compare_orders_both_plans(part):
    result = compare(part, SENSOR, seed=0)
    for outcome in (result.strategy, result.baseline):
        seq = outcome.plan.sequence
        assert seq is not None
        # the time of the viewpoints in the order carried out, recomputed by the simulation's estimate
        assert outcome.scan_time_s == pytest.approx(scan_time_s(outcome.plan, SENSOR), rel=1e-9)
        assert outcome.scan_time_s <= outcome.file_order_scan_time_s + 1e-9
        summary = outcome.summary()
        assert summary["scan_time_s"] == outcome.scan_time_s and summary["travel_mm"] == seq["travel_mm"]
    assert result.ratio == pytest.approx(result.strategy.evaluation.overall.mean_mm / result.baseline.evaluation.overall.mean_mm)


def test_carry_out_in_file_order(part):
    plan = plan_part(part, SENSOR, PlanOptions())
    mesh = part.tessellate(1e-3 * part.diagonal_mm)
    index = model_index(part.faces, mesh)
    kept_order = carry_out(plan, part, SENSOR, part_mesh=mesh, index=index, order=False)
    assert kept_order.plan is plan and kept_order.scan_time_s == scan_time_s(plan, SENSOR)
    ordered = carry_out(plan, part, SENSOR, part_mesh=mesh, index=index)
    assert len(ordered.plan.viewpoints) == len(plan.viewpoints)
    assert ordered.scan_time_s <= kept_order.scan_time_s
    # the same scans, so about the same points, and the same faces covered
    assert ordered.evaluation.overall.coverage == pytest.approx(kept_order.evaluation.overall.coverage, abs=0.02)


def test_common_area_restricts_both_plans_to_what_both_cover(part):
    import numpy as np

    result = compare(part, SENSOR, seed=0)
    common = result.to_json()["common_area"]
    w = result.weights
    # the shared area is the area of the samples both cover, at most either plan's coverage
    both = result.strategy.covered & result.baseline.covered
    assert common["area_share"] == pytest.approx(w[both].sum() / w.sum())
    for outcome in (result.strategy, result.baseline):
        assert common["area_share"] <= w[outcome.covered].sum() / w.sum() + 1e-12
    # the means there are those of the evaluated points nearest to the shared samples
    for name, outcome in (("strategy", result.strategy), ("baseline", result.baseline)):
        cloud = outcome.simulation.cloud.subset(outcome.kept).points_mm[outcome.evaluation.evaluated]
        assert cloud.shape[0] == outcome.sample.size
        d = outcome.evaluation.projection.distance_mm
        assert common[f"{name}_mean_mm"] == pytest.approx(float(d[both[outcome.sample]].mean()))
    # the plan against itself: the same points, ratio one
    same = compare(part, SENSOR, seed=0, strategy=result.strategy.plan, baseline=result.strategy.plan, best_views=False,
                   floor_samples=0)
    assert same.to_json()["common_area"]["ratio"] == pytest.approx(1.0)
    assert np.array_equal(same.strategy.covered, same.baseline.covered)


def test_the_floor_lies_under_both_plans(part):
    """The accuracy floor (an expectation, from ray casting alone) against both simulated plans per unit area."""
    import math

    result = compare(part, SENSOR, seed=0)
    f = result.to_json()["floor"]
    for name in ("strategy", "baseline"):
        # each covered sample's measured distance is one draw of |noise| cos(theta): its mean over thousands of
        # samples stays above the least expectation any pose gives them, up to the sampling noise
        assert f[name]["floor_mm"] <= f[name]["area_mean_mm"] * 1.01
    # the baseline sees the cube's flat faces, all open along their normals: the floor there is the sensor's
    # optimum, sqrt(2 / pi) sigma(d*, 0, 0)
    a2, a1, a0 = SENSOR.var_d
    d = SENSOR.best_standoff_mm
    best = math.sqrt(2 / math.pi) * math.sqrt((a2 * d + a1) * d + a0 + SENSOR.var_alpha[0] + SENSOR.var_beta[0])
    assert f["baseline"]["floor_mm"] == pytest.approx(best, rel=2e-3)
    # the bore walls are seen only obliquely: the strategy, which measures them, has a higher floor
    assert f["strategy"]["floor_mm"] > f["baseline"]["floor_mm"] * 1.02
    assert f["ratio_floor"] == pytest.approx(f["strategy"]["floor_mm"] / f["baseline"]["area_mean_mm"])
    # the baseline thinned to its best views is reported beside its own mean
    assert result.to_json()["baseline_best_views"]["points"] <= result.baseline.summary()["points_kept"]
