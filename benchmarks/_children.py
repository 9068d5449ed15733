"""Run a benchmark's per-part work in child processes (a part that hangs or crashes costs only its row).

A script calls :func:`per_part` from its ``main``: in the parent it runs the
script again once per part with ``--child NAME`` and gathers the JSON object each
child prints last; in a child it prints ``one(NAME)`` and returns ``None``.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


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
    rows = []
    for name in args.parts:
        row = run_child(script, name, args.timeout)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows
