"""Faces planned in worker processes: worker counts, and faces that cannot be planned.

That several workers give the plan of one process, byte for byte, is tested on
bundled parts in test_planning_parts.py (the library and the CLI).
"""

from __future__ import annotations

import os

import pytest

import scanplan.planning.surface as surface
from scanplan.cad.part import Part
from scanplan.errors import GeometryError, PlanningError
from scanplan.planning.options import PlanOptions
from scanplan.planning.part import plan_faces
from scanplan.planning.workers import worker_count
from scanplan.sensor import load_sensor

from analytic_faces import plane_face


def test_worker_count():
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    assert worker_count(1, 50) == 1
    assert worker_count(4, 3) == 3  # no more workers than faces
    assert worker_count(0, 1000) == cores
    assert worker_count(8, 0) == 1
    for bad in (-1, 1.5, True, "2"):
        with pytest.raises(PlanningError, match="jobs: expected a whole number"):
            worker_count(bad, 10)


def test_a_face_that_fails_is_reported_and_the_others_planned(monkeypatch):
    real = surface.plan_face

    def plan_face(face, *args, **kwargs):
        if face.id == 7:
            raise GeometryError("face bitmap: no grid cell lies inside the face's trims")
        if face.id == 8:
            raise PlanningError("region 0: the viewpoint program failed")
        return real(face, *args, **kwargs)

    monkeypatch.setattr(surface, "plan_face", plan_face)
    part = Part(tuple(plane_face(40.0, 30.0, fid=f, offset=(0.0, 50.0 * f, 0.0)) for f in (6, 7, 8, 9)), path="four.igs")
    done = []
    planned = plan_faces(part, load_sensor("nrcc"), PlanOptions(reach="none", occlusion=False),
                         progress=lambda k, n, fid: done.append((k, n, fid)))
    assert [fp.face_id for fp in planned.face_plans] == [6, 9]
    assert planned.warnings == (
        "face 7 not planned: face bitmap: no grid cell lies inside the face's trims",
        "face 8 not planned: region 0: the viewpoint program failed",
    )
    assert done == [(1, 4, 6), (2, 4, 7), (3, 4, 8), (4, 4, 9)]
    # anything else is a defect, not a face's property: it propagates
    monkeypatch.setattr(surface, "plan_face", lambda *a, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        plan_faces(part, load_sensor("nrcc"), PlanOptions(reach="none", occlusion=False))
