"""Planning a part's faces in worker processes: wall time against one process, and the same plan.

For each part, :func:`scanplan.planning.part.plan_part` (default options) runs
with one process and then with ``--jobs`` worker processes
(:mod:`scanplan.planning.workers`); reported are both wall times, the speed-up,
and whether the two plan files are the same byte for byte.

    python benchmarks/bench_jobs.py [--parts NAME ...] [--jobs N]

It prints the table and writes the ``bench_jobs`` section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

from _results import write_section

ROOT = Path(__file__).resolve().parents[1]
PARTS = ["BoredCube.igs", "freeform_hood.igs", "example_45_faces.iges", "bracket.iges"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="*", default=PARTS)
    parser.add_argument("--jobs", type=int, default=0, help="worker processes (default 0: one per core)")
    args = parser.parse_args()

    from scanplan.cad.part import load_part
    from scanplan.planning.options import PlanOptions
    from scanplan.planning.part import plan_part
    from scanplan.planning.workers import worker_count
    from scanplan.sensor import load_sensor

    args.jobs = worker_count(args.jobs, 1 << 30)

    sensor = load_sensor("nrcc")
    rows = []
    for name in args.parts:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            part = load_part(ROOT / "data" / "parts" / name)
        seconds, files = [], []
        for jobs in (1, args.jobs):
            tic = time.perf_counter()
            plan = plan_part(part, sensor, PlanOptions(), jobs=jobs)
            seconds.append(time.perf_counter() - tic)
            files.append(plan.to_json())
        rows.append((name, len(part.faces), len(plan.viewpoints), seconds[0], seconds[1], files[0] == files[1]))
        print(f"{name}: {seconds[0]:.1f} s with 1 process, {seconds[1]:.1f} s with {args.jobs}; "
              f"same plan: {files[0] == files[1]}", flush=True)
    table = ["| part | faces | viewpoints | 1 process (s) | " + f"{args.jobs} workers (s) | speed-up | same plan file |",
             "|---|---|---|---|---|---|---|"]
    for name, n_faces, n_vp, t1, tn, same in rows:
        table.append(f"| {name} | {n_faces} | {n_vp} | {t1:.1f} | {tn:.1f} | {t1 / tn:.2f} | {'yes' if same else 'NO'} |")
    notes = (
        f"`plan_part` with default options, first in one process, then with {args.jobs} worker processes "
        "(`jobs`, `scanplan plan --jobs`; spawned, each makes the part's scene once, faces handed out largest "
        "first). Wall times include starting the workers (a fresh interpreter each, importing scanplan and "
        "making the scene). Same plan file: the two plans' JSON compared byte for byte. The speed-up is bounded "
        "by the largest face's planning time, and on a machine with other jobs by the free cores."
    )
    print("\n".join(table))
    write_section("bench_jobs", "\n".join(table), notes)


if __name__ == "__main__":
    main()
