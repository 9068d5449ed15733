"""The paper's table for every bundled part: with and without the strategy, in simulation.

For each part (``data/parts``) :func:`scanplan.comparison.compare` plans it with
the strategy (:func:`scanplan.planning.part.plan_part`, default options) and with
the naive baseline (:func:`scanplan.planning.baseline.naive_plan`), simulates
both plans' scanning moves with the sensor's noise (seed 0), keeps each
trajectory's surface of interest, and evaluates the kept points against the
exact trimmed NURBS model (distances on a random subset of 200 000 points,
coverage from all points within 0.5 mm).

Goals (issue 6): ratio (mean distance with / without) below 1 on every part with
coverage at least the baseline's; at most 0.65 on the parts with inclined or
freeform faces (the turbine blade, the impeller, the bracket, the freeform hood),
0.6 the aim. Both plans are also read against the accuracy floor
(:meth:`scanplan.comparison.Comparison.against_floor`).

Each part runs in its own process (``--timeout`` seconds); run
``python benchmarks/bench_compare.py [--parts NAME ...]``. It prints the table
and writes the ``bench_compare`` section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import time
from pathlib import Path

from _children import per_part, refusal, stored_note
from _results import write_section

ROOT = Path(__file__).resolve().parents[1]
PARTS = ["BoredCube.igs", "cube_cylinder.igs", "pocket_rib.igs", "freeform_hood.igs", "sunglasses_lens.igs",
         "example_45_faces.iges", "twoCars.igs", "bracket.iges", "hammer.iges", "impeller.igs", "aube_pleine.iges"]
# The turbine blade is not bundled (its licence is GPL-2.0): read from the shared data when it is there.
EXTERNAL = {"aube_pleine.iges": ROOT.parent / "shared" / "data" / "iges" / "catia-aoc-xchange" / "aube_pleine.iges"}
FREEFORM = {"freeform_hood.igs", "bracket.iges", "impeller.igs", "aube_pleine.iges"}
RATIO_GOAL = 0.65


def part_path(name: str) -> Path:
    """A bundled part, or the turbine blade from the shared data."""
    return EXTERNAL.get(name, ROOT / "data" / "parts" / name)


def one(name: str) -> dict:
    """Compare the plans of one part (runs in the child process)."""
    import warnings

    from scanplan.cad.part import load_part
    from scanplan.errors import ScanplanError
    from scanplan.comparison import compare
    from scanplan.sensor import load_sensor

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = part_path(name)
        if not path.exists():
            return {"part": name, "refused": f"{path} not found"}
        part = load_part(path)
    tic = time.perf_counter()
    try:
        result = compare(part, load_sensor("nrcc"), seed=0)
    except ScanplanError as exc:
        return {"part": name, "faces": len(part.faces), "refused": refusal(exc)}
    out = {"part": name, "faces": len(part.faces), "seconds": time.perf_counter() - tic, **result.to_json()}
    return out


def _um(x) -> str:
    return "-" if x is None else f"{1000 * x:.3f}"


def table(rows: list[dict]) -> str:
    head = ("| part | faces | viewpoints (with / without) | mean um (with / without) | ratio | RMS um (with / without) | "
            "p95 um (with / without) | coverage (with / without) | both cover: share, mean um (with / without), ratio "
            "| without, thinned alike um | per area um (with / without) | floor um (with / without) | least ratio | "
            "scan time s (with / without) | points kept (with / without) | wall s | goals |")
    lines = [head, "|" + "---|" * 17]
    for r in rows:
        if "refused" in r:
            lines.append(f"| {r['part']} | {r.get('faces', '-')} |" + " - |" * 14 + f" not run: {r['refused']} |")
            continue
        a, b, q = r["strategy"], r["baseline"], r["ratio"]
        c = r.get("common_area") or {}
        shared = ("-" if c.get("ratio") is None else
                  f"{100 * c['area_share']:.1f} %, {_um(c['strategy_mean_mm'])} / {_um(c['baseline_mean_mm'])}, {c['ratio']:.3f}")
        f = r.get("floor") or {}
        fa, fb = f.get("strategy") or {}, f.get("baseline") or {}
        per_area = f"{_um(fa.get('area_mean_mm'))} / {_um(fb.get('area_mean_mm'))}"
        floors = f"{_um(fa.get('floor_mm'))} / {_um(fb.get('floor_mm'))}"
        least = "-" if f.get("ratio_floor") is None else f"{f['ratio_floor']:.3f}"
        thinned = _um((r.get("baseline_best_views") or {}).get("mean_mm"))
        ok = q is not None and q < 1 and a["coverage"] >= b["coverage"]
        goal = "met" if ok else "not met"
        if r["part"] in FREEFORM:
            goal += f"; ratio <= {RATIO_GOAL}: " + ("met" if q is not None and q <= RATIO_GOAL else "not met")
        lines.append(
            f"| {r['part']} | {r['faces']} | {a['viewpoints']} / {b['viewpoints']} | {_um(a['mean_mm'])} / {_um(b['mean_mm'])} | "
            f"{'-' if q is None else f'{q:.3f}'} | {_um(a['rms_mm'])} / {_um(b['rms_mm'])} | {_um(a['p95_mm'])} / {_um(b['p95_mm'])} | "
            f"{100 * a['coverage']:.2f} % / {100 * b['coverage']:.2f} % | {shared} | {thinned} | {per_area} | {floors} | {least} | "
            f"{a['scan_time_s']:.0f} / {b['scan_time_s']:.0f} | "
            f"{a['points_kept']} / {b['points_kept']} | {r['seconds']:.0f} | {goal} |"
        )
    return "\n".join(lines)


def main() -> None:
    rows = per_part(__file__, __doc__.splitlines()[0], PARTS, 3600.0, one)
    if rows is None:
        return
    md = table(rows)
    notes = (
        "Both plans simulated with the sensor model's noise only (Gaussian along the beam, variance "
        "Var(d) + Var(alpha) + Var(beta) of Prieto et al. 1999 at each point's geometry, points kept within the "
        "depth of field and +-35 degrees of incidence), seed 0, 0.25 mm profile spacing, 512 rays per profile. "
        "With: each trajectory's points on the face it was planned for (selection by beam, the paper's Figure 13), "
        "and where trajectories overlap, in each 0.5 mm cell only the points of the trajectory whose predicted sigma "
        "there is least (scanplan.evaluation.best_view_points: from the poses and the CAD, not from the noise drawn); "
        "without: every point of the axis-aligned raster passes, as an operator keeps them ('thinned alike': the "
        "baseline's mean had its points been chosen the same way, for the record). The strategy plans with the "
        "default options, polishing stations included. "
        "Each row's measurement time is in benchmarks/rows/bench_compare/<part>.json. Distances to the exact trimmed NURBS faces on a "
        "random 200 000 of the kept points; coverage: share of the part's area with a kept point within 0.5 mm. "
        "Both cover: the model samples that both plans cover, and the mean distance of each plan's evaluated points "
        "nearest to them (the same surface measured both ways; the goals are judged on the overall ratio). "
        "Per area: each model sample a plan covers takes the distance of its evaluated point nearest to it, samples "
        "weighted by their area. Floor: the accuracy floor (scanplan.planning.floor, formulations/accuracy_floor.md) "
        "over the same samples, on a random 50 000 of them: the least expected distance any sight line free of the "
        "part gives each sample, whatever the pose (head collisions and one pose per laser line left out, so "
        "no plan does better). Least ratio: the strategy's floor over the baseline's per-area mean, the smallest "
        "per-area ratio any plan measuring the strategy's area could show against this baseline; above 1, the goal "
        "'ratio below 1 with at least the baseline's coverage' is out of reach of every plan that measures that area "
        "under the sensor model. The turbine blade (aube_pleine.iges, GPL-2.0, not bundled) is read from "
        "shared/data/iges. "
        "Scan time: scanning moves at scan_speed_mm_s plus straight moves between them at travel_speed_mm_s, "
        "both plans ordered first (scanplan.ordering.order_plan: the ordering QP, rounding, 2-opt and Or-opt with "
        "direction flips, free start). "
        "Reading the ratio: with noise only, a point's distance to the surface is about its sigma times the cosine "
        "of its incidence, and sigma ranges from 3.2 um (d = 185 mm, normal incidence) to 7.6 um at the worst "
        "admissible geometry (d = 240 mm, alpha = beta = 35 degrees), about 5.3 um once projected on the normal: "
        "even a baseline measuring everything at the worst admissible geometry would give a ratio near 0.6. The "
        "paper's 0.65 comes from measured distances of 50 to 150 um, which hold errors the variance model does not "
        "(calibration, registration, edges)."
    )
    print(md)
    write_section("bench_compare", md, notes + stored_note(rows))


if __name__ == "__main__":
    main()
