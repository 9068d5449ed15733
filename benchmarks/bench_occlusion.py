"""Occlusion and collision: sight-line checks per second, cut rounds per viewpoint, planning time.

For each part (the bored and bossed Inventor cubes, the impeller, pocket_rib),
standing on a table (pocket_rib with the table and clamp of
``data/scenes/pocket_rib_table_clamp.toml``; the others on a table whose top is
their lowest point):

1. sight-line checks per second, FCL (sliver BVHs) and Embree (rays): segments
   from points sampled on the exact faces to sensor positions 170 to 240 mm off
   along directions within 35 degrees of the normal;
2. the planner (``scanplan.planning.part.plan_faces``) on the part's largest
   faces, with occlusion handling off and on: planning time of both, cut rounds
   per viewpoint, tilts, stations dropped, area reported occluded;
3. checks of both plans: every measured bitmap cell cast again with Embree from
   its viewpoint's pose slid along the travel axis into the cell's laser plane,
   the head box in FCL along every scanning move, and the moves between
   consecutive scans sampled at 1 mm (freed by the transit QP).

Run:  python benchmarks/bench_occlusion.py [--parts pocket_rib.igs ...] [--max-faces 16] [--no-write]
Writes its section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import write_section  # noqa: E402

from scanplan.cad.part import load_part  # noqa: E402
from scanplan.frames import viewpoint_frames  # noqa: E402
from scanplan.planning.moves import plan_move  # noqa: E402
from scanplan.planning.options import PlanOptions  # noqa: E402
from scanplan.planning.part import part_scene, plan_faces  # noqa: E402
from scanplan.sensor import load_sensor  # noqa: E402
from scanplan.visibility import BoxObject, Scene, blocked_points, read_scene_objects, sightlines  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("BoredCube.igs", "cube_cylinder.igs", "impeller.igs", "pocket_rib.igs")
SCENES = {"pocket_rib.igs": ROOT / "data" / "scenes" / "pocket_rib_table_clamp.toml"}


def _scene_objects(name: str, part) -> tuple[str, tuple]:
    """The part's scene: its TOML where bundled, else a table whose top is the part's lowest point."""
    if name in SCENES:
        return read_scene_objects(SCENES[name])
    lo, hi = part.bbox_mm[:3], part.bbox_mm[3:]
    size = hi - lo
    table = BoxObject("table", [4 * size[0] + 200, 4 * size[1] + 200, 200.0],
                      [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] - 100.0])
    return f"{name} on a table", (table,)


def sight_rates(scene: Scene, part, n: int, rng) -> tuple[float, float, float, float]:
    """Checks per second of FCL and Embree, the blocked share, and their agreement."""
    faces = part.faces
    per = max(1, n // len(faces))
    pts, nrm = [], []
    from scanplan.geometry.nurbs import surface_normals

    for face in faces:
        uv, xyz = face.sample(per, seed=int(rng.integers(1 << 30)))
        pts.append(xyz)
        nrm.append(surface_normals(face.surface, uv[:, 0], uv[:, 1]))
    pts, nrm = np.vstack(pts), np.vstack(nrm)
    tilt = np.radians(rng.uniform(0, 35, pts.shape[0]))
    helper = np.where(np.abs(nrm[:, :1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
    a1 = np.cross(nrm, helper)
    a1 /= np.linalg.norm(a1, axis=1, keepdims=True)
    a2 = np.cross(nrm, a1)
    phi = rng.uniform(0, 2 * np.pi, pts.shape[0])
    dirs = np.cos(tilt)[:, None] * nrm + np.sin(tilt)[:, None] * (np.cos(phi)[:, None] * a1 + np.sin(phi)[:, None] * a2)
    sensors = pts + rng.uniform(170, 240, pts.shape[0])[:, None] * dirs
    u = dirs
    starts = pts + scene.exclude_tol_mm * u
    fcl, emb = sightlines(scene, "fcl"), sightlines(scene, "embree")
    tic = time.perf_counter()
    bf = fcl.blocked(starts, sensors)
    t_fcl = time.perf_counter() - tic
    tic = time.perf_counter()
    be = emb.blocked(starts, sensors)
    t_emb = time.perf_counter() - tic
    return pts.shape[0] / t_fcl, pts.shape[0] / t_emb, float(bf.mean()), float(np.mean(bf == be))


def _scan_poses(vp, step_mm: float = 1.0) -> np.ndarray:
    """Head poses along a viewpoint's scanning move, at most ``step_mm`` apart."""
    t = viewpoint_frames(vp.pose[None, :])[0][:, 0]
    s0, s1 = vp.scan_offsets_mm
    s = np.linspace(s0, s1, max(2, int(np.ceil((s1 - s0) / step_mm)) + 1))
    out = np.tile(vp.pose, (s.size, 1))
    out[:, :3] += s[:, None] * t
    return out


def check_plans(scene: Scene, sensor, plans, with_moves: bool) -> dict:
    """Embree check of every measured cell; FCL check of every pose, scanning move and move between scans at 1 mm."""
    measured_area = blocked_area = 0.0
    scans = []
    for fp in plans:
        vps = fp.viewpoints
        scans.extend(_scan_poses(vp) for vp in vps)
        cells = np.flatnonzero(fp.best_viewpoint >= 0)
        if cells.size == 0:
            continue
        vp_pose = np.array([vps[i].pose for i in fp.best_viewpoint[cells]])
        ranges = np.array([vps[i].scan_offsets_mm for i in fp.best_viewpoint[cells]])
        p = fp.bitmap.points[cells]
        t = viewpoint_frames(vp_pose)[:, :, 0]
        slide = np.clip(np.einsum("ij,ij->i", p - vp_pose[:, :3], t), ranges[:, 0], ranges[:, 1])
        slid = vp_pose.copy()
        slid[:, :3] += slide[:, None] * t
        blocked = blocked_points(scene, slid, p, face_ids=np.full(cells.size, fp.face_id), sensor=sensor)
        w = fp.bitmap.weights[cells]
        measured_area += float(w.sum())
        blocked_area += float(w[blocked].sum())
    poses = np.vstack(scans) if scans else np.zeros((0, 7))
    heads = int(scene.head_collisions(sensor, poses).sum()) if poses.size else 0
    out = {"viewpoints": len(scans), "measured_mm2": measured_area, "blocked_mm2": blocked_area,
           "head_collisions": heads, "head_samples": poses.shape[0]}
    if with_moves and len(scans) > 1:
        tic = time.perf_counter()
        moves = [plan_move(scene, sensor, a[-1], b[0], step_mm=1.0) for a, b in zip(scans[:-1], scans[1:])]
        out["moves"] = len(moves)
        out["moves_rerouted"] = sum(m.waypoints.shape[0] > 2 for m in moves)
        out["moves_free"] = sum(m.free for m in moves)
        out["moves_s"] = time.perf_counter() - tic
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--parts", nargs="+", default=list(PARTS))
    parser.add_argument("--max-faces", type=int, default=16, help="faces planned per part (the first ones)")
    parser.add_argument("--rays", type=int, default=20000)
    parser.add_argument("--no-write", action="store_true")
    parser.add_argument("--results", default=None, help="file to write the section into (benchmarks/RESULTS.md)")
    args = parser.parse_args(argv)
    sensor = load_sensor("nrcc")
    options = PlanOptions()
    rng = np.random.default_rng(0)
    rate_rows, plan_rows, check_rows, turned = [], [], [], []
    for name in args.parts:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            part = load_part(ROOT / "data" / "parts" / name)
        scene_name, objects = _scene_objects(name, part)
        oriented, scene, flipped = part_scene(part, options, objects, scene_name)
        if flipped:
            turned.append(f"{name}: {len(flipped)} of {len(part.faces)}")
        r_fcl, r_emb, share, agree = sight_rates(scene, oriented, args.rays, rng)
        rate_rows.append(f"| {name} | {scene.faces.shape[0]} | {r_fcl:,.0f} | {r_emb:,.0f} | {share:.3f} | {agree:.4f} |")
        print(rate_rows[-1], flush=True)

        faces = [f.id for f in sorted(part.faces, key=lambda f: -f.area_mm2)[: args.max_faces]]
        timed = {}
        for label, opts in (("plain", replace(options, occlusion=False)), ("occlusion", options)):
            tic = time.perf_counter()
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                timed[label] = (plan_faces(part, sensor, opts, faces=faces, scene_objects=objects, scene_name=scene_name),
                                time.perf_counter() - tic)
        freed = timed["occlusion"][0].face_plans
        vps = [vp for fp in freed for vp in fp.viewpoints]
        rounds = np.array([vp.cut_rounds for vp in vps])
        cut = rounds > 0
        tilted = sum(vp.tilt_deg > 0 for vp in vps)
        dropped = sum(fp.dropped_stations for fp in freed)
        lost = [(vp.objective_mm2 - vp.objective_free_mm2) / vp.objective_free_mm2 for vp in vps
                if vp.objective_free_mm2 > 0 and (vp.cut_rounds or vp.tilt_deg)]
        occluded = sum(r.area_mm2 for fp in freed for r in fp.uncovered if r.reason == "occluded")
        area = sum(fp.area_mm2 for fp in freed)
        plan_rows.append(
            f"| {name} | {len(faces)} | {timed['plain'][1]:.1f} | {timed['occlusion'][1]:.1f} | {len(vps)} | "
            f"{cut.mean() if vps else 0:.3f} | {rounds[cut].mean() if cut.any() else 0:.2f} | "
            f"{rounds.max() if rounds.size else 0} | {tilted} | {dropped} | {100 * occluded / area:.1f} | "
            f"{100 * np.median(lost) if lost else 0:.1f} |")
        print(plan_rows[-1], flush=True)
        for label in ("plain", "occlusion"):
            c = check_plans(scene, sensor, timed[label][0].face_plans, with_moves=(label == "occlusion"))
            moves = (f"{c['moves_free']}/{c['moves']} ({c['moves_rerouted']} rerouted, {c['moves_s']:.1f} s)"
                     if "moves" in c else "")
            check_rows.append(
                f"| {name} | {label} | {c['viewpoints']} | {c['measured_mm2']:.0f} | "
                f"{100 * c['blocked_mm2'] / max(c['measured_mm2'], 1e-9):.2f} | "
                f"{c['head_collisions']} of {c['head_samples']} | {moves} |")
            print(check_rows[-1], flush=True)

    table = "\n".join([
        "Sight-line checks per second (segments from sampled face points to sensor positions):",
        "",
        "| part | triangles | FCL checks/s | Embree checks/s | blocked share | FCL = Embree |",
        "|---|---|---|---|---|---|",
        *rate_rows,
        "",
        f"Face planning with and without occlusion handling (the {args.max_faces} largest faces of each part):",
        "",
        "| part | faces | plain s | with occlusion s | viewpoints | share cut | rounds (cut ones) | "
        "max rounds | tilted | stations dropped | occluded area % | median objective lost % |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
        *plan_rows,
        "",
        "Checks of the resulting plans (Embree for measured cells, FCL for the head along every scanning move and "
        "the moves between scans, at 1 mm):",
        "",
        "| part | plan | viewpoints | measured area mm^2 | of it blocked % | head collisions (samples) | moves free |",
        "|---|---|---|---|---|---|---|",
        *check_rows,
    ])
    notes = (
        "Rates are single-threaded on the segments of part 1 (the Embree figure includes numpy's set-up). "
        "Planning: `plan_faces` with occlusion off ('plain': every sight line free, the head may pass through "
        "the part) and on (the default: stations cut free with `free_viewpoint`, scanning moves kept free, "
        "cells counted only where the laser reaches them). 'share cut': viewpoints needing at least one cut "
        "round; 'rounds (cut ones)': their mean; 'tilted': viewpoints freed by the tilt fallback; 'stations "
        "dropped': program infeasible, head still colliding or every target hidden; 'occluded area': the share "
        "of the planned faces reported occluded. The objective lost is relative to each station's "
        "unconstrained solve. Checks: 'of it blocked' is the measured area (cells the accuracy estimate counts) "
        "whose laser from the slid pose Embree finds blocked."
    )
    if turned:
        notes += (" Faces whose normals pointed into the material were turned round first (the file does not "
                  "say which side is outside): " + "; ".join(turned) + ".")
    print(table)
    if not args.no_write:
        write_section("bench_occlusion", table, notes, path=args.results)


if __name__ == "__main__":
    main()
