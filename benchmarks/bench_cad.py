"""CAD input benchmark: IGES loading and tessellation against Open CASCADE, NURBS evaluation against geomdl.

Per IGES file (the twelve real parts of ``../shared/data/iges``, or the bundled
``data/parts`` where that folder is absent):

* our load time (``scanplan.load_part``) and Open CASCADE's read-and-transfer
  time (``IGESControl_Reader``: ReadFile + TransferRoots + OneShape);
* our tessellation time (``Part.tessellate``) and Open CASCADE's
  (``BRepMesh_IncrementalMesh``, with ``ForceFaceDeflection`` so that it meets
  the deflection on IGES faces whose edges carry large tolerances), both at a
  chordal tolerance of ``1e-3`` of the bounding-box diagonal.

Then NURBS evaluation speed: points and first partial derivatives at 10 000
scattered (u, v) with ``scanplan.geometry.nurbs.surface_derivatives`` and with
geomdl (``NURBS.Surface.derivatives``, one call per point), on the face with
the most control points of a bundled part and on a random bicubic rational
surface.

Goals: loading within 3x of Open CASCADE's read-and-transfer time on every
file; NURBS evaluation at least 100x faster than geomdl.

Run ``python benchmarks/bench_cad.py [--repeat N] [--files NAME ...]``; it
prints the tables and writes the ``bench_cad`` section of ``benchmarks/RESULTS.md``.
Times are the best of ``--repeat`` runs, in seconds of wall time.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
import warnings
from pathlib import Path

import numpy as np

from _results import write_section

ROOT = Path(__file__).resolve().parents[1]
SHARED = ROOT.parent / "shared" / "data" / "iges"
BUNDLED = ROOT / "data" / "parts"
NURBS_PART = "sunglasses_lens.igs"
LOAD_GOAL = 3.0
NURBS_GOAL = 100.0
TESSELLATION_REL = 1e-3


def _occt_reference():
    """The Open CASCADE helper of the test suite, loaded from its file."""
    spec = importlib.util.spec_from_file_location("occt_reference", ROOT / "tests" / "occt_reference.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


def _best(function, repeat: int) -> tuple[float, object]:
    """Best wall time of ``repeat`` calls and the last result."""
    times, result = [], None
    for _ in range(repeat):
        start = time.perf_counter()
        result = function()
        times.append(time.perf_counter() - start)
    return min(times), result


def _load(path: Path):
    import scanplan

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return scanplan.load_part(path)


def bench_file(path: Path, repeat: int, occt) -> dict:
    """Times of one file, s; ``None`` where a step failed (with the reason in ``error``).

    Open CASCADE's read and ours alternate, run by run, so that the best of each
    comes from the same stretch of machine load (other processes share the cores).
    """
    row = {"file": path.name, "error": ""}
    occt_read, load, shape, part = [], [], None, None
    for _ in range(repeat):
        shape = occt.read_occt(path)
        occt_read.append(shape.read_s)
        if row["error"]:
            continue
        try:
            start = time.perf_counter()
            part = _load(path)
            load.append(time.perf_counter() - start)
        except Exception as error:  # a benchmark records a failing step and goes on
            row["error"] = f"{type(error).__name__}: {error}"[:120]
    row["occt_read_s"] = min(occt_read)
    row["faces_occt"] = shape.n_faces
    tolerance = TESSELLATION_REL * shape.diagonal_mm
    row["occt_mesh_s"] = min(shape.tessellate(tolerance).mesh_s for _ in range(repeat))
    row["load_s"] = min(load) if load and not row["error"] else None
    row["faces"] = len(part.faces) if row["load_s"] is not None else None
    row["mesh_s"] = None
    if row["load_s"] is not None:
        try:
            row["mesh_s"], _ = _best(lambda: part.tessellate(tolerance), repeat)
        except Exception as error:  # a benchmark records a failing step and goes on
            row["error"] = f"{type(error).__name__}: {error}"[:120]
    return row


def _to_geomdl(surface):
    from geomdl import NURBS

    g = NURBS.Surface()
    g.degree_u, g.degree_v = surface.degree_u, surface.degree_v
    n_u, n_v = surface.weights.shape
    # geomdl takes weighted points (xw, yw, zw, w), v running fastest
    g.set_ctrlpts(surface.homogeneous.reshape(-1, 4).tolist(), n_u, n_v)
    g.knotvector_u, g.knotvector_v = surface.knots_u.tolist(), surface.knots_v.tolist()
    return g


def bench_nurbs(label: str, surface, repeat: int, n: int = 10_000) -> dict:
    """Time S, S_u, S_v at n scattered (u, v) with scanplan and with geomdl."""
    from scanplan.geometry.nurbs import surface_derivatives

    rng = np.random.default_rng(0)
    u0, u1, v0, v1 = surface.domain
    u, v = rng.uniform(u0, u1, n), rng.uniform(v0, v1, n)
    ours_s, ours = _best(lambda: surface_derivatives(surface, u, v, 1), max(repeat, 5))
    g = _to_geomdl(surface)
    geomdl_s, ref = _best(
        lambda: np.array([g.derivatives(float(a), float(b), order=1) for a, b in zip(u, v)]), 1
    )
    scale = np.abs(ref[:, 0, 0]).max()
    error = max(np.abs(ours[:, k, l] - ref[:, k, l]).max() / max(np.abs(ref[:, k, l]).max(), scale)
                for k, l in ((0, 0), (1, 0), (0, 1)))
    return {
        "surface": label,
        "ours_ms": 1e3 * ours_s,
        "geomdl_ms": 1e3 * geomdl_s,
        "speedup": geomdl_s / ours_s,
        "error": error,
    }


def _random_bicubic():
    from scanplan.geometry.nurbs import NurbsSurface

    rng = np.random.default_rng(1)
    knots = np.r_[np.zeros(4), np.sort(rng.uniform(0, 1, 6)), np.ones(4)]
    return NurbsSurface(3, 3, knots, knots, rng.normal(scale=50.0, size=(10, 10, 3)), rng.uniform(0.5, 2.0, (10, 10)))


def _fmt(value, digits: int = 3) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def file_table(rows: list[dict]) -> str:
    lines = [
        "| file | faces (ours / OCC) | load s | OCC read s | load / OCC | tessellate s | OCC mesh s | load goal |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        ratio = r["load_s"] / r["occt_read_s"] if r.get("load_s") is not None else None
        goal = "-" if ratio is None else ("met" if ratio <= LOAD_GOAL else "missed")
        lines.append(
            f"| {r['file']} | {_fmt(r.get('faces'))} / {r['faces_occt']} | {_fmt(r.get('load_s'))} | "
            f"{_fmt(r['occt_read_s'])} | {_fmt(ratio, 1)} | {_fmt(r.get('mesh_s'))} | {_fmt(r['occt_mesh_s'])} | {goal} |"
        )
    return "\n".join(lines)


def nurbs_table(rows: list[dict]) -> str:
    lines = [
        "| surface (10k scattered S, S_u, S_v) | scanplan ms | geomdl ms | speedup | max rel. difference | goal |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        goal = "met" if r["speedup"] >= NURBS_GOAL else "missed"
        lines.append(
            f"| {r['surface']} | {r['ours_ms']:.2f} | {r['geomdl_ms']:.0f} | {r['speedup']:.0f}x | "
            f"{r['error']:.1e} | {goal} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per timing; the best is kept")
    parser.add_argument("--files", nargs="*", default=None, help="file names to run (default: all)")
    parser.add_argument("--no-write", action="store_true", help="print only, leave RESULTS.md alone")
    args = parser.parse_args(argv)

    source = SHARED if SHARED.is_dir() else BUNDLED
    paths = sorted(source.glob("**/*.ig*s"))
    if args.files:
        paths = [p for p in paths if p.name in set(args.files)]
    occt = _occt_reference()

    rows = []
    for path in paths:
        rows.append(bench_file(path, args.repeat, occt))
        print(file_table(rows[-1:]).splitlines()[-1], flush=True)
    files_md = file_table(rows)

    part = _load(BUNDLED / NURBS_PART)
    face = max(part.faces, key=lambda f: f.surface.weights.size)
    s = face.surface
    label = (f"{NURBS_PART} face {face.id} (degree {s.degree_u}x{s.degree_v}, "
             f"{s.weights.shape[0]}x{s.weights.shape[1]} control points)")
    nurbs_rows = [
        bench_nurbs(label, s, args.repeat),
        bench_nurbs("random rational bicubic, 10x10 control points", _random_bicubic(), args.repeat),
    ]
    nurbs_md = nurbs_table(nurbs_rows)

    print()
    print(files_md)
    print()
    print(nurbs_md)
    errors = [f"- {r['file']}: {r['error']}" for r in rows if r["error"]]
    met = [r for r in rows if r.get("load_s") is not None and r["load_s"] <= LOAD_GOAL * r["occt_read_s"]]
    notes = (
        f"Files from `{source.relative_to(ROOT.parent) if source == SHARED else source.relative_to(ROOT)}`; "
        f"best of {args.repeat} runs, wall time (Open CASCADE's read and ours alternating run by run). "
        f"Tessellation at a chordal tolerance of "
        f"{TESSELLATION_REL:g} x bounding-box diagonal for both; Open CASCADE's BRepMesh with "
        "ForceFaceDeflection (without it BRepMesh discretizes edges no finer than their tolerance, "
        "up to 55 deflections on these files). OCC read = ReadFile + TransferRoots + OneShape.\n\n"
        f"Goals: loading within {LOAD_GOAL:g}x of Open CASCADE's read-and-transfer time on every file "
        f"(met on {len(met)} of {len(rows)}); NURBS evaluation at least {NURBS_GOAL:g}x faster than "
        f"geomdl (met on {sum(r['speedup'] >= NURBS_GOAL for r in nurbs_rows)} of {len(nurbs_rows)})."
    )
    if errors:
        notes += "\n\nSteps that failed:\n" + "\n".join(errors)
    if not args.no_write:
        path = write_section("bench_cad", files_md + "\n\n" + nurbs_md, notes)
        print(f"\nwrote section bench_cad of {path}")


if __name__ == "__main__":
    main()
