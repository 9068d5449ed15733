"""Run a benchmark's per-part work in child processes (a part that hangs or crashes costs only its row).

A script calls :func:`per_part` from its ``main``: in the parent it runs the
script again once per part with ``--child NAME`` and gathers the JSON object each
child prints last; in a child it prints ``one(NAME)`` and returns ``None``.

Each row is also stored, with the time it was measured, in
``benchmarks/rows/<script>/<part>.json``. Run with ``--parts`` on some parts,
the table still lists every part: the others' rows are the stored ones (their
``measured`` time says when), so that a long part can run on its own.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def refusal(exc: Exception) -> str:
    """An error's message for a table row, with the checkout's paths relative to it."""
    return str(exc).replace(f"{ROOT}{os.sep}", "")


def run_child(script: str, name: str, timeout: float) -> dict:
    """The JSON row of one part, or ``{"part": name, "refused": why}``."""
    cmd = [sys.executable, script, "--child", name]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    except subprocess.TimeoutExpired:
        return {"part": name, "refused": f"did not finish in {timeout:.0f} s"}
    lines = [line for line in done.stdout.splitlines() if line.startswith("{")]
    if done.returncode != 0 or not lines:
        tail = (done.stderr.strip().splitlines() or ["no output"])[-1]
        return {"part": name, "refused": f"failed: {tail[:160]}"}
    return json.loads(lines[-1])


def per_part(script: str, description: str, parts: Sequence[str], timeout_s: float,
             one: Callable[[str], dict]) -> list[dict] | None:
    """Parse ``--parts``, ``--timeout`` and ``--child``; the rows of the parts (parent) or None (child)."""
    parser = argparse.ArgumentParser(description=description)
    parser.add_argument("--parts", nargs="*", default=list(parts))
    parser.add_argument("--timeout", type=float, default=timeout_s, help="seconds per part")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        print(json.dumps(one(args.child)), flush=True)
        return None
    store = ROOT / "benchmarks" / "rows" / Path(script).stem
    store.mkdir(parents=True, exist_ok=True)
    fresh = {}
    for name in args.parts:
        row = run_child(script, name, args.timeout)
        row["measured"] = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
        fresh[name] = row
        tmp = store / f".{name}.json.tmp"
        tmp.write_text(json.dumps(row, indent=1) + "\n")
        tmp.replace(store / f"{name}.json")
        print(json.dumps(row), flush=True)
    rows = []
    for name in dict.fromkeys(list(parts) + list(args.parts)):
        if name in fresh:
            rows.append(fresh[name])
        elif (store / f"{name}.json").exists():
            rows.append({**json.loads((store / f"{name}.json").read_text()), "stored": True})
    return rows


def stored_note(rows: Sequence[dict]) -> str:
    """A sentence naming the rows taken from the store (not measured by this run), with when they were."""
    old = [f"{r['part']} ({r.get('measured', 'time unknown')})" for r in rows if r.get("stored")]
    return (" Rows not measured by this run, taken from benchmarks/rows: " + "; ".join(old) + ".") if old else ""
