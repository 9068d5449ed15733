"""The viewpoint program on the programs planning meets, with and without IPOPT's infeasibility heuristics.

Planning among obstacles solves the viewpoint program again and again with
cuts (``formulations/occlusion_cuts.md`` section 7), and many of those programs
have no feasible pose: sight cuts that no pose satisfies together, a target
deep in a bore. ``formulations/viewpoint_nlp.md`` section 9 sets IPOPT's
``expect_infeasible_problem`` so that such programs are given up sooner. This
script checks that choice on the programs themselves:

1. it plans up to 12 faces of each part (drawn with a fixed seed) with
   ``scanplan.planning.part.plan_faces`` and the default options, recording
   every program solved (targets, normals, reach, start pose, cuts);
2. it solves every recorded program again twice, in the same order: with the
   default options, and with ``expect_infeasible_problem = no``;
3. it reports the solver's seconds both ways, and how the statuses and the
   objectives of the programs solved compare.

Run:  python benchmarks/bench_cut_rounds.py [--parts BoredCube.igs ...] [--faces 12] [--no-write]
Writes its section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from contextlib import contextmanager
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine_description, write_section  # noqa: E402

from scanplan.cad.part import load_part  # noqa: E402
from scanplan.formulations.viewpoint_nlp import ViewpointNLP  # noqa: E402
from scanplan.planning.part import plan_faces  # noqa: E402
from scanplan.sensor import load_sensor  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("BoredCube.igs", "cube_cylinder.igs", "pocket_rib.igs", "freeform_hood.igs", "bracket.iges", "impeller.igs")
WITHOUT = {"ipopt.expect_infeasible_problem": "no"}
SAME_REL = 1e-6


@contextmanager
def recording(programs: list):
    """Record every ``ViewpointNLP.solve`` made inside the block (its shape and inputs)."""
    solve = ViewpointNLP.solve

    def recorded(self, targets, normals, reach=None, init=None, cuts=()):
        programs.append({"n": self.n_targets, "objective": self.objective, "solver": self.solver,
                         "targets": np.array(targets), "normals": np.array(normals), "reach": reach,
                         "init": None if init is None else np.array(init), "cuts": tuple(cuts)})
        return solve(self, targets, normals, reach, init, cuts)

    ViewpointNLP.solve = recorded
    try:
        yield programs
    finally:
        ViewpointNLP.solve = solve


def replay(programs: list, sensor, options: dict | None) -> list:
    """Solve the recorded programs again with these solver options: (status, objective, seconds, with cuts)."""
    nlps: dict[tuple, ViewpointNLP] = {}
    out = []
    for p in programs:
        key = (p["n"], p["objective"], p["solver"])
        if key not in nlps:
            nlps[key] = ViewpointNLP(sensor, p["n"], objective=p["objective"], solver=p["solver"], options=options)
        sol = nlps[key].solve(p["targets"], p["normals"], reach=p["reach"], init=p["init"], cuts=p["cuts"])
        out.append((sol.status, sol.objective, sol.solve_time_s, bool(p["cuts"])))
    return out


def compare(default: list, without: list) -> dict:
    """Statuses and objectives of the two replays, program by program."""
    solved_without = [b[0] == "optimal" for b in without]
    both = [(a, b) for a, b in zip(default, without) if a[0] == b[0] == "optimal"]
    rel = [(a[1] - b[1]) / abs(b[1]) for a, b in both]
    return {
        "solves": len(default),
        "s_without": sum(b[2] for b in without), "s_with": sum(a[2] for a in default),
        "cut_s_without": sum(b[2] for b in without if b[3]), "cut_s_with": sum(a[2] for a in default if a[3]),
        "solved_without": int(sum(solved_without)),
        "same": sum(abs(r) <= SAME_REL for r in rel),
        "lower": sum(r < -SAME_REL for r in rel), "higher": sum(r > SAME_REL for r in rel),
        "largest_higher": max((r for r in rel if r > SAME_REL), default=0.0),
        "lost": sum(s and a[0] != "optimal" for s, a in zip(solved_without, default)),
        "gained": sum(not s and a[0] == "optimal" for s, a in zip(solved_without, default)),
        "statuses_without": Counter(b[0] for b in without), "statuses_with": Counter(a[0] for a in default),
    }


def _statuses(counter: Counter) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(counter.items()))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", default=list(PARTS))
    parser.add_argument("--faces", type=int, default=12, help="faces planned per part (drawn with seed 0)")
    parser.add_argument("--no-write", action="store_true", help="print only, leave RESULTS.md alone")
    args = parser.parse_args()
    sensor = load_sensor("nrcc")
    rows = ["| part | faces | solves | solver s, without / with | with cuts s, without / with "
            "| solved without | of them solved with: same, lower, higher | lost | gained "
            "| statuses without | statuses with | planning s |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for name in args.parts:
        part = load_part(ROOT / "data" / "parts" / name)
        ids = [f.id for f in part.faces]
        rng = np.random.default_rng(0)
        faces = sorted(int(i) for i in rng.choice(ids, min(args.faces, len(ids)), replace=False))
        programs: list = []
        tic = time.perf_counter()
        with recording(programs):
            plan_faces(part, sensor, faces=faces)
        planning_s = time.perf_counter() - tic
        default = replay(programs, sensor, None)
        without = replay(programs, sensor, WITHOUT)
        c = compare(default, without)
        higher = f"{c['higher']}" + (f" (at most +{100 * c['largest_higher']:.1f} %)" if c["higher"] else "")
        row = (f"| {name} | {len(faces)} | {c['solves']} | {c['s_without']:.2f} / {c['s_with']:.2f} | "
               f"{c['cut_s_without']:.2f} / {c['cut_s_with']:.2f} | {c['solved_without']} | "
               f"{c['same']}, {c['lower']}, {higher} | {c['lost']} | {c['gained']} | "
               f"{_statuses(c['statuses_without'])} | {_statuses(c['statuses_with'])} | {planning_s:.1f} |")
        rows.append(row)
        print(row, flush=True)
    notes = (
        "Every viewpoint program solved while planning the faces (`plan_faces`, default options, drawn "
        f"with seed 0, at most {args.faces} per part; the programs the planner meets with the option on, "
        "since a cut round's next program depends on the last one's outcome), solved again in the same order with IPOPT's "
        "`expect_infeasible_problem` on (the default, formulations/viewpoint_nlp.md section 9) and off. "
        "Solver s: the solver calls' wall time (`Solution.solve_time_s`), all programs and those with cuts "
        "(cut rounds and the fallback's tilts). Solved: status optimal; same: objective within "
        f"{SAME_REL:g} relative of the solve without; lost: solved without, not with; gained: the reverse. "
        "The programs are nonconvex, so an infeasible status is a local verdict either way. Planning s: "
        f"the recorded planning run. Machine: {machine_description()}; other jobs may share its cores."
    )
    if not args.no_write:
        write_section("bench_cut_rounds", "\n".join(rows), notes)


if __name__ == "__main__":
    main()
