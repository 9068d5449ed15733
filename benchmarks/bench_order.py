"""Ordering the scans: travel and scan time before and after, the ordering QP's bound, on every bundled part.

For each part (``data/parts``) the strategy's plan (:func:`scanplan.planning.part.plan_part`,
default options) and the naive baseline (:func:`scanplan.planning.baseline.naive_plan`)
are ordered by :func:`scanplan.ordering.order_plan` (free start, turns not
timed, no scene): the ordering QP's relaxation and bound, rounding, 2-opt and
Or-opt with direction flips. Reported: travel between scans and the estimated
scan time in file order and ordered, the tour's transition time, the QP's lower
bound on it and the gap, and the time the ordering took.

Each part runs in its own process (``--timeout`` seconds); run
``python benchmarks/bench_order.py [--parts NAME ...]``. It prints the table and
writes the ``bench_order`` section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import time
from pathlib import Path

from _children import per_part, refusal
from _results import write_section

ROOT = Path(__file__).resolve().parents[1]
PARTS = ["BoredCube.igs", "cube_cylinder.igs", "pocket_rib.igs", "freeform_hood.igs", "sunglasses_lens.igs",
         "example_45_faces.iges", "twoCars.igs", "bracket.iges", "hammer.iges", "impeller.igs"]


def one(name: str) -> dict:
    """Plan and order one part (runs in the child process)."""
    import warnings

    from scanplan.cad.part import load_part
    from scanplan.errors import ScanplanError
    from scanplan.ordering import order_plan
    from scanplan.planning.baseline import naive_plan
    from scanplan.planning.options import PlanOptions
    from scanplan.planning.part import plan_part
    from scanplan.sensor import load_sensor

    sensor = load_sensor("nrcc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part(ROOT / "data" / "parts" / name)
    out = {"part": name, "faces": len(part.faces)}
    try:
        plans = {"strategy": plan_part(part, sensor, PlanOptions()),
                 "baseline": naive_plan(part, sensor, PlanOptions(reach="none"))}
    except ScanplanError as exc:
        return {**out, "refused": refusal(exc)}
    for key, plan in plans.items():
        tic = time.perf_counter()
        ordered = order_plan(plan, sensor)
        seconds = time.perf_counter() - tic
        row = {k: v for k, v in ordered.sequence.items() if k not in ("moves", "trajectories")}
        out[key] = {**row, "trajectories": len(plan.trajectories), "viewpoints": len(plan.viewpoints), "order_s": seconds,
                    "reversed": sum(t["reversed"] for t in ordered.sequence["trajectories"])}
    return out


def table(rows: list[dict]) -> str:
    head = ("| part | plan | trajectories (reversed) | travel m, file order / ordered | scan time s, file order / ordered | "
            "tour s (moves between scans) | bound s | gap | QP status | ordering s |")
    lines = [head, "|" + "---|" * 10]
    for r in rows:
        if "refused" in r:
            lines.append(f"| {r['part']} | - | - | - | - | - | - | - | - | not run: {r['refused']} |")
            continue
        for key in ("strategy", "baseline"):
            q = r[key]
            bound = "-" if q["bound_s"] is None else f"{q['bound_s']:.1f}"
            gap = "-" if q["gap"] is None else f"{100 * q['gap']:.1f} %"
            lines.append(
                f"| {r['part']} | {key} | {q['trajectories']} ({q['reversed']}) | "
                f"{q['file_order_travel_mm'] / 1000:.2f} / {q['travel_mm'] / 1000:.2f} | "
                f"{q['file_order_scan_time_s']:.0f} / {q['scan_time_s']:.0f} | "
                f"{q['tour_cost_s']:.1f} (file order {q['file_order_tour_cost_s']:.1f}) | {bound} | {gap} | "
                f"{q['qp_status']} | {q['order_s']:.2f} |"
            )
    return "\n".join(lines)


def main() -> None:
    rows = per_part(__file__, __doc__.splitlines()[0], PARTS, 1800.0, one)
    if rows is None:
        return
    md = table(rows)
    notes = (
        "Travel: straight moves of the projection centre from the end of each scanning move to the start of the "
        "next, over all consecutive viewpoints (within and between trajectories), free start, no return. Scan time: "
        "scanning moves at scan_speed_mm_s (5 mm/s) plus that travel at travel_speed_mm_s (50 mm/s). Tour: the "
        "moves between trajectories, the part ordering changes (a trajectory's own moves do not depend on its "
        "direction). Bound: the Lagrangian lower bound of the ordering QP (formulations/ordering_qp.md, equation 12) "
        "on the shortest tour, valid whatever the solver's accuracy; gap = (tour - bound) / tour. The relaxation "
        "(assignment with direction choice, two-cycle rows, subtour rows from connected components, arcs priced in "
        "by rounds) misses connected fractional subtours, so the gap is an upper limit on the tour's excess over the "
        "optimum, not its measure. Ordering: wall time of order_plan with its default QP solver (Clarabel; "
        "formulations/ordering_qp.md section 5), planning excluded."
    )
    print(md)
    write_section("bench_order", md, notes)


if __name__ == "__main__":
    main()
