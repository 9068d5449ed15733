"""Solve time of the viewpoint program per viewpoint (build excluded).

Viewpoints: laser lines of 11 targets across analytic stripes (planes,
convex and concave cylinders, sphere caps, with random sizes and rigid
motions) and across faces of bundled parts (targets on the exact NURBS
surface: a tangent line through a random point of the trimmed face,
projected onto the surface). Each solver's program is built once; every
viewpoint is a re-solve with new parameters from the normal-offset warm start.

Run:  python benchmarks/bench_nlp.py [--n 1000] [--solvers ipopt fatrop sqpmethod]
Writes its section of benchmarks/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _results import machine_description, write_section  # noqa: E402

from scanplan.formulations import ViewpointNLP  # noqa: E402
from scanplan.sensor import load_sensor  # noqa: E402

N_TARGETS = 11
ROOT = Path(__file__).resolve().parents[1]
PARTS = ("example_45_faces.iges", "freeform_hood.igs", "pocket_rib.igs")


def analytic_stripes(count: int, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Target lines on planes, cylinders and sphere caps, moved rigidly at random."""
    out = []
    kinds = ("plane", "cylinder", "cylinder_in", "sphere", "sphere_in")
    for i in range(count):
        kind = kinds[i % len(kinds)]
        width = rng.uniform(10.0, 50.0)
        if kind == "plane":
            x = np.linspace(-width / 2, width / 2, N_TARGETS)
            pts = np.column_stack([x, np.zeros_like(x), np.zeros_like(x)])
            nrm = np.tile([0.0, 0.0, 1.0], (N_TARGETS, 1))
        else:
            radius = rng.uniform(40.0, 300.0) if not kind.endswith("_in") else rng.uniform(150.0, 400.0)
            half = min(width / 2 / radius, np.radians(25.0))
            ang = np.linspace(-half, half, N_TARGETS)
            az = rng.uniform(0, np.pi) if kind.startswith("sphere") else 0.0
            radial = np.column_stack([np.sin(ang) * np.cos(az), np.sin(ang) * np.sin(az), np.cos(ang)])
            if kind.endswith("_in"):
                pts = -radius * radial + [0.0, 0.0, radius]
            else:
                pts = radius * radial
            nrm = radial
        rot = Rotation.random(random_state=rng.integers(1 << 31)).as_matrix()
        shift = rng.normal(size=3) * 300.0
        out.append((pts @ rot.T + shift, nrm @ rot.T, kind))
    return out


def part_lines(count: int, rng: np.random.Generator) -> list[tuple[np.ndarray, np.ndarray, str]]:
    """Target lines across faces of bundled parts, on the exact surfaces."""
    try:
        import scanplan
        from scanplan.geometry.nurbs import surface_derivatives, surface_normals
        from scanplan.geometry.projection import closest_point_on_surface
    except ImportError as exc:
        print(f"part faces skipped: {exc}")
        return []
    faces = []
    for name in PARTS:
        path = ROOT / "data" / "parts" / name
        try:
            part = scanplan.load_part(path)
        except Exception as exc:  # a reader failure must not stop the analytic benchmark
            print(f"{name} skipped: {type(exc).__name__}: {exc}")
            continue
        faces += [(name, face) for face in part.faces]
    out = []
    attempts = 0
    while faces and len(out) < count and attempts < 50 * count:
        attempts += 1
        name, face = faces[rng.integers(len(faces))]
        u0, u1, v0, v1 = face.domain.bounds if hasattr(face.domain, "bounds") else face.surface.domain
        uv = np.array([[rng.uniform(u0, u1), rng.uniform(v0, v1)]])
        if not face.domain.contains(uv)[0]:
            continue
        ders = surface_derivatives(face.surface, uv[:, 0], uv[:, 1], 1)
        p0, su = ders[0, 0, 0], ders[0, 1, 0]
        n0 = surface_normals(face.surface, uv[:, 0], uv[:, 1])[0]
        if not np.all(np.isfinite(n0)) or np.linalg.norm(su) < 1e-9:
            continue
        tangent = su / np.linalg.norm(su)
        width = 20.0
        s = np.linspace(-width / 2, width / 2, N_TARGETS)
        line = p0 + s[:, None] * tangent
        seeds = np.column_stack([uv[0, 0] + s / np.linalg.norm(su), np.full(N_TARGETS, uv[0, 1])])
        uvs, pts, _ = closest_point_on_surface(face.surface, line, seeds)
        if not np.all(face.domain.contains(uvs)) or np.max(np.linalg.norm(pts - line, axis=1)) > 2.0:
            continue
        nrm = surface_normals(face.surface, uvs[:, 0], uvs[:, 1])
        if not np.all(np.isfinite(nrm)) or np.min(nrm @ n0) < np.cos(np.radians(30.0)):
            continue
        out.append((pts, nrm, f"part:{name}"))
    return out


def run(solver: str, cases, sensor) -> dict:
    abs_form = "smooth" if solver == "sqpmethod" else "epigraph"
    nlp = ViewpointNLP(sensor, N_TARGETS, solver=solver, abs_form=abs_form, plane_tol_mm=1.0)
    tic = time.perf_counter()
    nlp.build()
    build_s = time.perf_counter() - tic
    times, cpu, iters, statuses = [], [], [], Counter()
    for pts, nrm, _ in cases:
        tic = time.process_time()
        sol = nlp.solve(pts, nrm)
        cpu.append(time.process_time() - tic)
        times.append(sol.solve_time_s)
        iters.append(sol.iterations)
        statuses[sol.status] += 1
    times = np.array(times) * 1e3
    cpu = np.array(cpu) * 1e3
    return {
        "cpu_median_ms": float(np.median(cpu)), "cpu_p95_ms": float(np.percentile(cpu, 95)),
        "solver": solver, "build_s": build_s, "median_ms": float(np.median(times)),
        "p95_ms": float(np.percentile(times, 95)), "iters": float(np.median(iters)), "statuses": statuses,
        "n": len(cases),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=1000, help="viewpoints per case family")
    parser.add_argument("--solvers", nargs="+", default=["ipopt", "fatrop", "sqpmethod"])
    parser.add_argument("--no-write", action="store_true", help="print only, leave RESULTS.md alone")
    args = parser.parse_args()
    sensor = load_sensor("nrcc")
    rng = np.random.default_rng(2024)
    families = {"analytic stripes": analytic_stripes(args.n, rng), "part faces": part_lines(args.n, rng)}
    rows = ["| viewpoints | solver | n | median (ms) | p95 (ms) | CPU median (ms) | CPU p95 (ms) "
            "| median iterations | statuses | build (s) |",
            "|---|---|---|---|---|---|---|---|---|---|"]
    for family, cases in families.items():
        if not cases:
            continue
        for solver in args.solvers:
            r = run(solver, cases, sensor)
            status = ", ".join(f"{k} {v}" for k, v in sorted(r["statuses"].items()))
            row = (f"| {family} | {solver} | {r['n']} | {r['median_ms']:.2f} | {r['p95_ms']:.2f} | "
                   f"{r['cpu_median_ms']:.2f} | {r['cpu_p95_ms']:.2f} | {r['iters']:.0f} | {status} | "
                   f"{r['build_s']:.2f} |")
            rows.append(row)
            print(row, flush=True)
    table = "\n".join(rows)
    notes = (
        f"{N_TARGETS} targets per viewpoint. median/p95: wall time of the solver call inside "
        "`ViewpointNLP.solve` (build excluded); CPU: process time of the whole `solve()` (warm "
        "start, parameters, recomputed violations included), less sensitive to other jobs on the "
        "machine. From the normal-offset warm start. ipopt and fatrop solve the exact "
        "epigraph form, sqpmethod (OSQP QPs) the smoothed form. Goal: median under 10 ms. "
        f"Machine: {machine_description()}; other jobs may share its cores."
    )
    if not args.no_write:
        write_section("bench_nlp", table, notes)


if __name__ == "__main__":
    main()
