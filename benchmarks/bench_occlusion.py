"""Occlusion and collision: sight-line checks per second, cut rounds per viewpoint, planning time.

For each part (the bored and bossed Inventor cubes, the impeller, pocket_rib),
standing on a table (pocket_rib with the table and clamp of
``data/scenes/pocket_rib_table_clamp.toml``; the others on a table whose top is
their lowest point):

1. sight-line checks per second, FCL (sliver BVHs) and Embree (rays): segments
   from points sampled on the exact faces to sensor positions 170 to 240 mm off
   along directions within 35 degrees of the normal;
2. the face planner (``scanplan.planning.surface.plan_face``) run on the part's
   largest faces twice (faces whose normals point into the material turned round first): with the plain viewpoint program, and with every station's
   viewpoint placed by ``free_viewpoint`` (a station whose view cannot be freed
   is dropped, as an infeasible one is); planning time of both, cut rounds per
   viewpoint, fallbacks, viewpoints dropped;
3. checks of both plans: every measured bitmap cell cast again with Embree from
   its viewpoint's pose slid along the travel axis into the cell's laser plane
   (the accuracy estimate's geometry), every pose's head box in FCL, and the
   moves between consecutive viewpoints sampled at 1 mm (free after the transit QP).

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
from scanplan.formulations.occlusion_cuts import free_viewpoint  # noqa: E402
from scanplan.formulations.viewpoint_data import Reach  # noqa: E402
from scanplan.formulations.viewpoint_nlp import ViewpointNLP  # noqa: E402
from scanplan.frames import viewpoint_frames  # noqa: E402
from scanplan.planning.moves import plan_moves  # noqa: E402
from scanplan.planning.options import PlanOptions  # noqa: E402
from scanplan.planning.part import part_voxels  # noqa: E402
from scanplan.planning.surface import plan_face  # noqa: E402
from scanplan.sensor import load_sensor  # noqa: E402
from scanplan.visibility import BoxObject, Scene, blocked_points, read_scene_objects, sightlines  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("BoredCube.igs", "cube_cylinder.igs", "impeller.igs", "pocket_rib.igs")
SCENES = {"pocket_rib.igs": ROOT / "data" / "scenes" / "pocket_rib_table_clamp.toml"}


class _Plain:
    """What plan_face asks of its program cache: ``.nlp.solve(targets, normals, reach=...)``."""

    def __init__(self, nlp: ViewpointNLP) -> None:
        self.nlp = nlp


class _FreeingProgram:
    """A viewpoint program whose solve is :func:`free_viewpoint`; keeps every report."""

    def __init__(self, nlp: ViewpointNLP, sensor, scene: Scene) -> None:
        self._nlp, self._sensor, self._scene = nlp, sensor, scene
        self.reports = []

    def solve(self, targets, normals, reach=None, init=None, cuts=()):
        sol, report = free_viewpoint(self._nlp, self._sensor, self._scene, targets, normals, reach, init=init)
        self.reports.append(report)
        blind = report.hidden.size == len(targets)
        if sol.optimal and (not report.settled or blind):
            return replace(sol, status="infeasible")  # the station is dropped
        return sol


def _scene(name: str, part, tol: float) -> Scene:
    if name in SCENES:
        _, objects = read_scene_objects(SCENES[name])
    else:
        lo, hi = part.bbox_mm[:3], part.bbox_mm[3:]
        size = hi - lo
        top = lo[2]
        objects = (BoxObject("table", [4 * size[0] + 200, 4 * size[1] + 200, 200.0],
                             [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, top - 100.0]),)
    return Scene.from_part_mesh(part.tessellate(tol), objects, tessellation_tol_mm=tol, name=name)


def orient_outward(part, scene: Scene):
    """The part with faces whose normals point into the material turned round.

    Files that are not B-rep solids do not say which side of a face is outside
    (the impeller's faces are mostly inward). A face is turned when Embree finds
    the short rays from its sample points blocked along the normal clearly more
    often than against it.
    """
    from scanplan.cad.part import Face, Part, _flip_u
    from scanplan.geometry.nurbs import surface_normals

    emb = sightlines(scene, "embree")
    faces, flipped = [], 0
    for face in part.faces:
        uv, xyz = face.sample(40, seed=1)
        n = surface_normals(face.surface, uv[:, 0], uv[:, 1])
        step = 4 * scene.exclude_tol_mm
        out = emb.blocked(xyz + step * n, xyz + 100 * n).mean()
        back = emb.blocked(xyz - step * n, xyz - 100 * n).mean()
        if out > back + 0.3:
            surface, domain = _flip_u(face.surface, face.domain)
            face = Face(face.id, surface, domain, face.entity_type, face.surface_type, face.entity, face.instance)
            flipped += 1
        faces.append(face)
    return Part(tuple(faces), part.path, part.system, part.unit_name, part.unit_factor_mm, part.warnings,
                part.sha256, part.source_counts), flipped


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


def plan_faces(part, faces, sensor, options, reach, cache) -> tuple[list, float]:
    tic = time.perf_counter()
    plans = []
    for face in faces:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            plans.append(plan_face(face, sensor, options, reach=reach, nlp_cache=cache))
    return plans, time.perf_counter() - tic


def _slid(poses: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Poses slid along their travel axes into the laser planes of the points (the scanning move)."""
    t = viewpoint_frames(poses)[:, :, 0]
    out = poses.copy()
    out[:, :3] += np.einsum("ij,ij->i", points - poses[:, :3], t)[:, None] * t
    return out


def seen_area(scene: Scene, sensor, fp) -> float:
    """Area of a face plan's cells that some viewpoint measures with its laser free (Embree).

    Each viewpoint measures the cells of its travel range (in its region's frame)
    that are in view and within the incidence limits from its slid pose.
    """
    from scanplan.sensor import measure

    seen = np.zeros(fp.bitmap.points.shape[0], dtype=bool)
    ids = np.full(seen.size, fp.face_id)
    for vp in fp.viewpoints:
        frame = fp.region_frames[vp.pass_key[0]]
        tau = fp.bitmap.points @ frame.t
        sel = np.flatnonzero((tau >= vp.travel_range_mm[0]) & (tau <= vp.travel_range_mm[1]) & ~seen)
        if sel.size == 0:
            continue
        p = fp.bitmap.points[sel]
        slid = _slid(np.tile(vp.pose, (sel.size, 1)), p)
        t = viewpoint_frames(vp.pose[None, :])[0][:, 0]
        meas = measure(sensor, vp.pose, p - np.outer((p - vp.pose[:3]) @ t, t), fp.bitmap.normals[sel])
        ok = meas.in_view & (np.abs(meas.alpha_deg) <= sensor.alpha_max_deg) & (np.abs(meas.beta_deg) <= sensor.beta_max_deg)
        if np.any(ok):
            free = ~blocked_points(scene, slid[ok], p[ok], face_ids=ids[sel[ok]], sensor=sensor)
            seen[sel[np.flatnonzero(ok)[free]]] = True
    return float(fp.bitmap.weights[seen].sum())


def check_plans(scene: Scene, sensor, plans, with_moves: bool) -> dict:
    """Embree check of every measured cell, FCL check of every pose and of the moves at 1 mm."""
    measured_area = blocked_area = 0.0
    seen = sum(seen_area(scene, sensor, fp) for fp in plans)
    poses = []
    for fp in plans:
        vps = fp.viewpoints
        poses.extend(vp.pose for vp in vps)
        cells = np.flatnonzero(fp.best_viewpoint >= 0)
        if cells.size == 0:
            continue
        vp_pose = np.array([vps[i].pose for i in fp.best_viewpoint[cells]])
        p = fp.bitmap.points[cells]
        slid = _slid(vp_pose, p)
        blocked = blocked_points(scene, slid, p, face_ids=np.full(cells.size, fp.face_id), sensor=sensor)
        w = fp.bitmap.weights[cells]
        measured_area += float(w.sum())
        blocked_area += float(w[blocked].sum())
    poses = np.array(poses).reshape(-1, 7)
    heads = int(scene.head_collisions(sensor, poses).sum()) if poses.size else 0
    out = {"viewpoints": poses.shape[0], "measured_mm2": measured_area, "blocked_mm2": blocked_area,
           "seen_mm2": seen, "head_collisions": heads}
    if with_moves and poses.shape[0] > 1:
        tic = time.perf_counter()
        moves = plan_moves(scene, sensor, poses, step_mm=1.0)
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
        tol = float(np.clip(1e-3 * part.diagonal_mm, 0.005, 0.1))
        scene = _scene(name, part, tol)
        part, flipped = orient_outward(part, scene)
        if flipped:
            print(f"{name}: {flipped} faces turned to face outwards", flush=True)
            turned.append(f"{name}: {flipped} of {len(part.faces)}")
        r_fcl, r_emb, share, agree = sight_rates(scene, part, args.rays, rng)
        rate_rows.append(f"| {name} | {scene.faces.shape[0]} | {r_fcl:,.0f} | {r_emb:,.0f} | {share:.3f} | {agree:.4f} |")
        print(rate_rows[-1], flush=True)

        voxels = part_voxels(part, options.voxel_mm)
        center, radius = voxels.bounding_sphere
        reach = Reach(center_mm=center, radius_mm=radius)
        faces = sorted(part.faces, key=lambda f: -f.area_mm2)[: args.max_faces]
        nlp = ViewpointNLP(sensor, options.n_targets, objective=options.objective, solver=options.solver)
        plain, t_plain = plan_faces(part, faces, sensor, options, reach, _Plain(nlp))
        freeing = _FreeingProgram(nlp, sensor, scene)
        freed, t_free = plan_faces(part, faces, sensor, options, reach, _Plain(freeing))
        reps = freeing.reports
        rounds = np.array([r.rounds for r in reps])
        cut = rounds > 0
        fallback = sum(r.fallback for r in reps)
        still = sum((not r.settled) or r.hidden.size == options.n_targets for r in reps)
        hidden = sum(r.hidden.size for r in reps) / max(1, options.n_targets * len(reps))
        lost = [r.objective_lost_mm2 / r.objective_first_mm2 for r in reps if r.free and r.objective_first_mm2 > 0
                and (r.rounds or r.fallback)]
        plan_rows.append(
            f"| {name} | {len(faces)} | {t_plain:.1f} | {t_free:.1f} | {len(reps)} | {cut.mean():.3f} | "
            f"{rounds[cut].mean() if cut.any() else 0:.2f} | {rounds.max() if rounds.size else 0} | {fallback} | "
            f"{still} | {100 * hidden:.1f} | {100 * np.median(lost) if lost else 0:.1f} |")
        print(plan_rows[-1], flush=True)
        for label, plans in (("plain", plain), ("occlusion", freed)):
            c = check_plans(scene, sensor, plans, with_moves=(label == "occlusion"))
            moves = (f"{c['moves_free']}/{c['moves']} ({c['moves_rerouted']} rerouted, {c['moves_s']:.1f} s)"
                     if "moves" in c else "")
            check_rows.append(
                f"| {name} | {label} | {c['viewpoints']} | {c['measured_mm2']:.0f} | "
                f"{100 * c['blocked_mm2'] / max(c['measured_mm2'], 1e-9):.2f} | {c['seen_mm2']:.0f} | "
                f"{c['head_collisions']} | {moves} |")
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
        "| part | faces | plain s | with occlusion s | stations | share cut | rounds (cut ones) | "
        "max rounds | fallbacks | dropped | hidden targets % | median objective lost % |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
        *plan_rows,
        "",
        "Checks of the resulting plans (Embree for measured cells, FCL for poses, moves at 1 mm):",
        "",
        "| part | plan | viewpoints | measured area mm^2 | of it blocked % | seen area mm^2 | head collisions | "
        "moves free |",
        "|---|---|---|---|---|---|---|---|",
        *check_rows,
    ])
    notes = (
        "Rates are single-threaded on the segments of part 1 (the Embree figure includes numpy's set-up). "
        "'share cut': viewpoints needing at least one cut round; 'rounds (cut ones)': their mean; "
        "'dropped': stations left out because neither cuts nor tilts settled them, or all their targets are "
        "hidden (faces on the table); 'hidden targets': targets no sight line within the incidence limits "
        "reaches (reported blocked, the rest of the line is kept). 'of it blocked': bitmap area the "
        "accuracy estimate counts as measured whose laser (slid along the travel axis into the cell's plane) Embree finds blocked: the stations' "
        "targets are freed, the cells between stations are not yet checked by the planner. 'seen area': "
        "cells that some viewpoint of the plan measures (in view, within the incidence limits, from the "
        "slid pose of a viewpoint whose travel range holds them) with its laser free, cast with Embree: "
        "what the accuracy estimate gives once it counts occlusion. "
        "The objective lost is relative to each station's unconstrained solve."
    )
    if turned:
        notes += (" Faces whose normals pointed into the material were turned round first (the file does not "
                  "say which side is outside): " + "; ".join(turned) + ".")
    print(table)
    if not args.no_write:
        write_section("bench_occlusion", table, notes, path=args.results)


if __name__ == "__main__":
    main()
