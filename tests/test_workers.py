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


_SCRIPT = """
import sys
sys.path.insert(0, {tests!r})
from analytic_faces import plane_face
from scanplan.cad.part import Part
from scanplan.errors import PlanningError
from scanplan.planning.options import PlanOptions
from scanplan.planning.part import plan_part
from scanplan.sensor import load_sensor

def main():
    part = Part((plane_face(40.0, 30.0, fid=1), plane_face(40.0, 30.0, fid=2, offset=(0.0, 60.0, 0.0))), path="two.igs")
    try:
        plan = plan_part(part, load_sensor("nrcc"), PlanOptions(reach="none", occlusion=False), jobs=2)
        print("planned", len(plan.viewpoints))
    except PlanningError as exc:
        print("PlanningError:", exc)
"""


@pytest.mark.parametrize("how", ["guarded file", "unguarded file", "standard input"])
def test_scripts_that_plan_with_workers(tmp_path, how):
    import subprocess
    import sys
    from pathlib import Path

    body = _SCRIPT.format(tests=str(Path(__file__).parent))
    body += "\nif __name__ == '__main__':\n    main()\n" if how == "guarded file" else "\nmain()\n"
    script = tmp_path / "plan_two.py"
    script.write_text(body)
    if how == "standard input":
        res = subprocess.run([sys.executable, "-"], input=body, capture_output=True, text=True, timeout=300, cwd=tmp_path)
    else:
        res = subprocess.run([sys.executable, str(script)], capture_output=True, text=True, timeout=300, cwd=tmp_path)
    lines = res.stdout.strip().splitlines()
    if how == "guarded file":
        assert lines and lines[-1].startswith("planned") and int(lines[-1].split()[1]) >= 2, res.stderr
    elif how == "unguarded file":
        assert lines and lines[-1].startswith("PlanningError: two.igs: a planning worker process stopped"), res.stderr
        assert "if __name__ == '__main__'" in lines[-1]
    else:
        assert lines == ["PlanningError: jobs: worker processes start by importing the calling script, and '<stdin>' "
                         "is not a file; run the script from a file (under if __name__ == '__main__':) or plan with "
                         "jobs=1"], res.stderr
