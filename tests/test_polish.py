"""Polishing stations: cells measured well above their accuracy floor get stations of their own."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from scanplan.cad.part import load_part
from scanplan.errors import PlanningError
from scanplan.planning.floor import accuracy_floor
from scanplan.planning.options import PlanOptions
from scanplan.planning.part import part_scene, plan_part
from scanplan.planning.predict import predict_faces, viewpoints_from_plan
from scanplan.sensor import load_sensor

SENSOR = load_sensor("nrcc")
BORE = 5  # a quarter of BoredCube's bore: a wall seen from outside only through the bore's ends


@pytest.fixture(scope="module")
def bore():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part("data/parts/BoredCube.igs")
    oriented, scene, _ = part_scene(part, PlanOptions())
    face = [f for f in oriented.faces if f.id == BORE]
    out = {}
    for name, options in (("plain", PlanOptions(polish_rounds=0)), ("polished", PlanOptions())):
        plan = plan_part(part, SENSOR, options, faces=[BORE])
        # predicted again from the plan file's viewpoints alone
        pred = predict_faces(face, SENSOR, viewpoints_from_plan(plan), PlanOptions(), scene=scene)[0]
        out[name] = (plan, pred)
    return out, scene


def mean_sigma(pred):
    w, v = pred.bitmap.weights, pred.best_variance_mm2
    ok = np.isfinite(v)
    return float(np.average(np.sqrt(v[ok]), weights=w[ok])), float(w[ok].sum() / w.sum())


def test_polish_lowers_the_bore_walls_sigma(bore):
    plans, _ = bore
    (p0, pred0), (p1, pred1) = plans["plain"], plans["polished"]
    s0, c0 = mean_sigma(pred0)
    s1, c1 = mean_sigma(pred1)
    assert len(p1.viewpoints) > len(p0.viewpoints)
    assert c1 >= c0 - 1e-9
    assert s1 < 0.85 * s0  # measured: 6.41 um -> 4.9 um


def test_no_cell_is_predicted_better_than_its_floor(bore):
    plans, scene = bore
    for _, pred in plans.values():
        floor = accuracy_floor(scene, SENSOR, pred.bitmap.points, pred.bitmap.normals)
        ok = np.isfinite(pred.best_variance_mm2)
        assert ok.any() and floor.reachable[ok].all()
        # the floor is estimated from above (formulations/accuracy_floor.md, section 5: 0.2 % on this bore's
        # worst cell), so a plan may come within that of it, never further below
        assert np.all(np.sqrt(pred.best_variance_mm2[ok]) >= floor.sigma_mm[ok] * (1 - 5e-3))


def test_polish_options_are_checked():
    with pytest.raises(PlanningError, match="polish_rounds"):
        PlanOptions(polish_rounds=-1)
    with pytest.raises(PlanningError, match="polish_slack"):
        PlanOptions(polish_slack=0.0)
