"""Planning time, viewpoints, coverage and predicted accuracy per bundled part, against the naive plan.

Both plans are evaluated by the same prediction (every face rasterized, every cell
measured by every viewpoint's scanning move, `scanplan.planning.predict`), and the
mean predicted sigma is compared on the cells that both plans cover.

    python benchmarks/bench_plan.py [--parts NAME ...] [--timeout S]

Each part runs in its own process; with ``--parts`` the other parts' rows are
the stored ones (``benchmarks/rows/bench_plan``).
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path

import numpy as np

from _children import per_part, stored_note
from _results import write_section

from scanplan import load_part
from scanplan.errors import PlanningError
from scanplan.planning.baseline import naive_plan
from scanplan.planning.floor import accuracy_floor
from scanplan.planning.options import PlanOptions
from scanplan.planning.part import part_scene, plan_part
from scanplan.planning.predict import predict_faces, viewpoints_from_plan
from scanplan.sensor import load_sensor
from scanplan.visibility.scene import Scene

ROOT = Path(__file__).resolve().parents[1]
PARTS = ROOT / "data" / "parts"
DEFAULT = ["freeform_hood.igs", "pocket_rib.igs", "bracket.iges", "impeller.igs", "example_45_faces.iges",
           "BoredCube.igs", "cube_cylinder.igs", "sunglasses_lens.igs", "aube_pleine.iges", "hammer.iges", "twoCars.igs"]
# The turbine blade is not bundled (its licence is GPL-2.0): read from the shared data when it is there.
EXTERNAL = {"aube_pleine.iges": ROOT.parent / "shared" / "data" / "iges" / "catia-aoc-xchange" / "aube_pleine.iges"}
FREEFORM = {"freeform_hood.igs", "bracket.iges", "impeller.igs", "aube_pleine.iges"}
RATIO_GOAL = 0.6


def one(name: str) -> dict:
    sensor = load_sensor("nrcc")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = EXTERNAL.get(name, PARTS / name)
        if not path.exists():
            return {"part": name, "refused": f"{path} not found"}
        part = load_part(path)
    options = PlanOptions()
    t0 = time.perf_counter()
    try:
        plan = plan_part(part, sensor, options)
    except PlanningError as exc:
        return {"part": name, "refused": str(exc).split(": ", 1)[-1]}
    t_plan = time.perf_counter() - t0
    base = naive_plan(part, sensor, PlanOptions(reach="none"))
    # both predicted alike: faces turned outward as the planner turned them, sight lines through the part
    oriented, scene, turned = part_scene(part, options)
    faces = oriented.faces
    ours = predict_faces(faces, sensor, viewpoints_from_plan(plan), options, scene=scene)
    naive = predict_faces(faces, sensor, viewpoints_from_plan(base), options, scene=scene)
    w_all = np.concatenate([r.bitmap.weights for r in ours])
    v_ours = np.concatenate([r.best_variance_mm2 for r in ours])
    v_naive = np.concatenate([r.best_variance_mm2 for r in naive])
    cov_ours = float(w_all[np.isfinite(v_ours)].sum() / w_all.sum())
    cov_naive = float(w_all[np.isfinite(v_naive)].sum() / w_all.sum())
    both = np.isfinite(v_ours) & np.isfinite(v_naive)
    s_ours = float(np.average(np.sqrt(v_ours[both]), weights=w_all[both])) if both.any() else float("nan")
    s_naive = float(np.average(np.sqrt(v_naive[both]), weights=w_all[both])) if both.any() else float("nan")
    # the accuracy floor on the same cells: the least sigma any free sight line gives each
    points = np.concatenate([r.bitmap.points for r in ours])
    normals = np.concatenate([r.bitmap.normals for r in ours])
    floor_scene = scene if scene is not None else Scene.from_part(oriented)
    floor = accuracy_floor(floor_scene, sensor, points[both], normals[both])
    reach = floor.reachable
    s_floor = float(np.average(floor.sigma_mm[reach], weights=w_all[both][reach])) if reach.any() else float("nan")
    return {
        "part": name,
        "faces": len(faces),
        "time_s": t_plan,
        "viewpoints": len(plan.viewpoints),
        "trajectories": len(plan.trajectories),
        "coverage": cov_ours,
        "coverage_naive": cov_naive,
        "sigma_um": 1000 * s_ours,
        "sigma_naive_um": 1000 * s_naive,
        "ratio": s_ours / s_naive,
        "sigma_floor_um": 1000 * s_floor,
        "least_ratio": s_floor / s_naive,
        "predicted_share": plan.summary["share_meeting_spec"],
        "naive_viewpoints": len(base.viewpoints),
        "turned": len(turned),
        "occluded": float(sum(u.area_mm2 for u in plan.uncovered if u.reason == "occluded") / part.area_mm2),
    }


def _num(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def goals(r: dict) -> str:
    """Issue 4's goals: never worse than naive with at least its coverage; <= 0.6 on inclined or freeform parts."""
    text = "met" if r["ratio"] <= 1 and r["coverage"] >= r["coverage_naive"] else "not met"
    if r["part"] in FREEFORM:
        text += f"; ratio <= {RATIO_GOAL}: " + ("met" if r["ratio"] <= RATIO_GOAL else "not met")
        if r.get("least_ratio") is not None and r["least_ratio"] > RATIO_GOAL:
            text += " (out of reach: least ratio above it)"
    return text


def main() -> None:
    rows = per_part(__file__, __doc__.splitlines()[0], DEFAULT, 7200.0, one)
    if rows is None:
        return
    head = ("| part | faces (turned) | planning time (s) | viewpoints | trajectories | occluded | coverage | naive coverage "
            "| mean sigma (um) | naive mean sigma (um) | ratio | floor sigma (um) | least ratio | goals |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [head]
    for r in rows:
        if "refused" in r:
            lines.append(f"| {r['part']} | refused: {r['refused']} |" + " |" * 12)
            continue
        lines.append(
            f"| {r['part']} | {r['faces']} ({r['turned']}) | {r['time_s']:.1f} | {r['viewpoints']} | {r['trajectories']} | "
            f"{100 * r['occluded']:.2f} % | {100 * r['coverage']:.2f} % | {100 * r['coverage_naive']:.2f} % | {r['sigma_um']:.3f} | "
            f"{r['sigma_naive_um']:.3f} | {r['ratio']:.3f} | {_num(r.get('sigma_floor_um'))} | {_num(r.get('least_ratio'))} | "
            f"{goals(r)} |"
        )
    table = "\n".join(lines)
    print(table)
    notes = (
        "Coverage: share of the part's area measured by some viewpoint within the sensor's depth of field, fan "
        "and incidence limits, with the laser's sight line free of the part (both plans predicted alike, "
        "`predict_faces` with the part's scene; faces whose normals pointed into the material turned outward "
        "first, their count in brackets). Occluded: share of the area the plan reports occluded (blocked from "
        "the plan's poses, or no free sight line within the incidence limits found, by the accuracy floor's search "
        "over the 44.7 degree cone nor by the normal and eight lines tilted by 35 degrees; "
        "formulations/occlusion_cuts.md section 8). Mean sigma: area-weighted over the cells "
        "both plans measure. The naive plan: axis-aligned boresights, stand-off 205 mm from the bounding box, "
        "raster passes with 10 % overlap. On faces square to an axis the model's floor "
        "(Var(d = 185) + Var(alpha = 0) + Var(beta = 0), sigma 3.24 um) leaves little to gain: the naive plan "
        "is then within a few percent of the optimum. Floor sigma: the accuracy floor on the same cells "
        "(scanplan.planning.floor, formulations/accuracy_floor.md): the least modelled sigma any sight line free of "
        "the part's scene gives each cell, whatever the pose (head collisions and one pose per laser line left out, "
        "so no plan does better), area-weighted. Least ratio: floor sigma over the naive plan's mean sigma, the "
        "smallest ratio any plan could show on these cells. The plans are made with the default options, "
        "polishing stations included (cells more than 5 % above their floor get stations of their own). Each row's "
        "measurement time is in benchmarks/rows/bench_plan/<part>.json. The turbine blade (aube_pleine.iges, GPL-2.0, not "
        "bundled) is read from shared/data/iges."
    )
    write_section("bench_plan", table, notes + stored_note(rows))


if __name__ == "__main__":
    main()
