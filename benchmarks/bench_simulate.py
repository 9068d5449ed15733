"""Scan simulation throughput: measured points per second end to end, beside Embree's raw ray rate.

For each part (bundled ``data/parts``), the naive baseline plan
(:func:`scanplan.planning.baseline.naive_plan`: real scanning moves over the
part) is simulated with :func:`scanplan.simulation.simulate_plan` at the
sensor's profile spacing and 512 rays per profile. Reported:

* end to end: measured points per second of wall time (casting, refinement on
  the exact NURBS, measurement geometry, noise), the faster of two runs;
* the share of that time spent in Embree's first-hit queries;
* raw Embree rate on the same scene: ``RayMeshIntersector.intersects_first``
  on the same mesh, with the rays of the plan's first 2^19 rays (best of 3);
* the bound: points per second over the raw rate if every stage but Embree's
  queries took no time (points over the simulation's own Embree seconds);
* the wall time of each stage (``ScanSimulation.stage_seconds``).

Goal: end-to-end points per second at least half of the raw ray rate.

Run ``python benchmarks/bench_simulate.py [--parts NAME ...]``; it prints the
table and writes the ``bench_simulate`` section of ``benchmarks/RESULTS.md``.
"""

from __future__ import annotations

import argparse
import time
import warnings
from pathlib import Path

import numpy as np

from _results import write_section

ROOT = Path(__file__).resolve().parents[1]
PARTS = ["freeform_hood.igs", "pocket_rib.igs", "bracket.iges"]
GOAL = 0.5


def raw_rate(part_mesh, sim_plan, sensor, n_rays: int = 1 << 19, repeat: int = 3) -> float:
    """Embree first-hit rays per second on the mesh, for rays of the plan's first moves."""
    from scanplan.accuracy import laser_rays
    from scanplan.frames import viewpoint_frames
    from scanplan.simulation import profile_offsets
    from trimesh.ray.ray_pyembree import RayMeshIntersector

    origins, dirs = [], []
    total = 0
    for vp in sim_plan.viewpoints:
        pose = vp.pose
        origin, fan, _ = laser_rays(sensor, pose)
        t = viewpoint_frames(pose[None])[0][:, 0]
        for s in profile_offsets(vp.scan_start_mm, vp.scan_end_mm, sensor.scan_speed_mm_s / sensor.profile_rate_hz):
            origins.append(np.broadcast_to(origin + s * t, fan.shape))
            dirs.append(fan)
            total += fan.shape[0]
            if total >= n_rays:
                break
        if total >= n_rays:
            break
    o, d = np.concatenate(origins), np.concatenate(dirs)
    caster = RayMeshIntersector(part_mesh.mesh)
    caster.intersects_first(o[:1024], d[:1024])  # build the scene outside the timing
    best = np.inf
    for _ in range(repeat):
        tic = time.perf_counter()
        caster.intersects_first(o, d)
        best = min(best, time.perf_counter() - tic)
    return o.shape[0] / best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="*", default=PARTS)
    args = parser.parse_args()

    from scanplan.cad.part import load_part
    from scanplan.planning.baseline import naive_plan
    from scanplan.sensor import load_sensor
    from scanplan.simulation import simulate_plan

    sensor = load_sensor("nrcc")
    rows, stage_rows = [], []
    for name in args.parts:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            part = load_part(ROOT / "data" / "parts" / name)
        mesh = part.tessellate(1e-3 * part.diagonal_mm)
        plan = naive_plan(part, sensor)
        sim = min((simulate_plan(plan, part, sensor, 0, part_mesh=mesh) for _ in range(2)), key=lambda r: r.seconds)
        raw = raw_rate(mesh, plan, sensor)
        pps = sim.points_per_second
        bound = len(sim.cloud) / sim.cast_seconds / raw
        rows.append((name, len(mesh.mesh.faces), sim.rays_cast, len(sim.cloud), sim.seconds, pps,
                     sim.rays_cast / sim.seconds, sim.cast_seconds / sim.seconds, raw, pps / raw, bound))
        stage_rows.append((name, sim.stage_seconds, sim.seconds))
        print(f"{name}: {len(sim.cloud)} points in {sim.seconds:.1f} s = {pps:.0f} points/s; raw Embree {raw:.0f} rays/s",
              flush=True)
    table = ["| part | triangles | rays cast | points | time (s) | points/s | rays/s | Embree share | raw Embree rays/s "
             "| points/s over raw | bound (Embree alone) |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        table.append(f"| {r[0]} | {r[1]} | {r[2]} | {r[3]} | {r[4]:.2f} | {r[5]:,.0f} | {r[6]:,.0f} | {100 * r[7]:.0f} % | "
                     f"{r[8]:,.0f} | {r[9]:.2f} | {r[10]:.2f} |")
    names = list(stage_rows[0][1]) if stage_rows else []
    table += ["", "| part | " + " | ".join(f"{n} (s)" for n in names) + " | total (s) |",
              "|---|" + "---|" * (len(names) + 1)]
    for name, stages, total in stage_rows:
        table.append(f"| {name} | " + " | ".join(f"{stages[n]:.2f}" for n in names) + f" | {total:.2f} |")
    notes = (
        "The naive baseline plan of each part, simulated at 0.25 mm profile spacing and 512 rays per profile "
        "(`simulate_plan`, one thread, the faster of two runs). points/s: measured points per second of wall time, "
        "end to end; rays/s: rays cast per second; Embree share: the share of the time in Embree's first-hit queries "
        "(float32 rays converted once per profile, the `embree` stage). Raw Embree: `intersects_first` alone on the "
        f"same mesh and the plan's first 2^19 rays (best of 3). Goal: points/s at least {GOAL:g} of the raw ray rate. "
        "Bound: points/s over raw if every other stage took no time (points over the `embree` seconds): a simulation "
        "that must cast every ray cannot pass it, and where it is under the goal the goal cannot be met. Stages "
        "(`ScanSimulation.stage_seconds`): setup, rays (float32 rays for Embree), embree, mesh (hits grouped by face "
        "and located on their triangles in float64), refine (Newton on the exact NURBS, `scanplan.accuracy.ray_newton`: "
        "no evaluation on a plane patch with an affine parametrization (solved in closed form), 1 to 3 evaluations of "
        "S, S_u, S_v per hit on other bilinear patches, about 3 on a bicubic one; trims, "
        "neighbouring faces and the normals from the last evaluation's tangents), measure (equations 3 to 8), output "
        "(noise, the cloud). On a machine shared with other jobs the times and the raw rate vary between runs "
        "(the raw rate by up to a factor 2): compare the columns of one run."
    )
    print("\n".join(table))
    write_section("bench_simulate", "\n".join(table), notes)


if __name__ == "__main__":
    main()
