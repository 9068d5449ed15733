"""The ``scanplan`` command line: each subcommand calls one pipeline function.

Errors a user can cause print one line on stderr and exit with status 2.
"""

from __future__ import annotations

import contextlib
import json
import sys
import warnings
from pathlib import Path
from typing import Optional

import typer

from scanplan.errors import ScanplanError

app = typer.Typer(
    name="scanplan",
    help="Plan laser range sensor viewpoints for digitizing a part from its IGES model.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def _fail(message: str, code: int = 2) -> None:
    typer.echo(f"scanplan: error: {message}", err=True)
    raise typer.Exit(code)


def _load(path: Path):
    from scanplan.cad.part import load_part

    if not path.exists():
        _fail(f"{path}: no such file")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_part(path)


@app.command()
def inspect(
    part: Path = typer.Argument(..., help="IGES file (.igs, .iges)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Describe a CAD file: system, units, faces, area, bounding box, warnings."""
    p = _load(part)
    info = {
        "path": str(part),
        "system": p.system,
        "units": {"file_unit": p.unit_name, "factor_to_mm": p.unit_factor_mm},
        "faces": len(p.faces),
        "face_types": p.face_types(),
        "area_mm2": round(p.area_mm2, 6),
        "bbox_mm": [round(float(x), 6) for x in p.bbox_mm],
        "warnings": list(p.warnings),
        "sha256": p.sha256,
    }
    if as_json:
        typer.echo(json.dumps(info))
        return
    typer.echo(f"file      {info['path']}")
    typer.echo(f"system    {p.system}")
    typer.echo(f"units     {p.unit_name} (x {p.unit_factor_mm:g} to mm)")
    typer.echo(f"faces     {len(p.faces)}  " + ", ".join(f"{k}: {v}" for k, v in info["face_types"].items()))
    typer.echo(f"area      {p.area_mm2:.3f} mm^2")
    b = p.bbox_mm
    typer.echo(f"bbox      [{b[0]:.3f}, {b[1]:.3f}, {b[2]:.3f}] .. [{b[3]:.3f}, {b[4]:.3f}, {b[5]:.3f}] mm")
    typer.echo(f"warnings  {len(p.warnings)}")
    for w in p.warnings:
        typer.echo(f"  - {w}")


@app.command()
def mesh(
    part: Path = typer.Argument(..., help="IGES file"),
    output: Path = typer.Option(..., "-o", "--output", help="PLY file to write"),
    tolerance: Optional[float] = typer.Option(
        None, "--tolerance", help="chordal tolerance in mm (default 1e-3 of the part's diagonal)"
    ),
) -> None:
    """Tessellate the trimmed faces; the PLY carries the face id of every triangle."""
    p = _load(part)
    tol = tolerance if tolerance is not None else 1e-3 * p.diagonal_mm
    if not tol > 0:
        _fail(f"--tolerance must be > 0 mm, got {tol}")
    pm = p.tessellate(tol)
    pm.export_ply(output)
    typer.echo(f"wrote {output}: {len(pm.mesh.vertices)} vertices, {len(pm.mesh.faces)} triangles, tolerance {tol:g} mm")


DEMO_PART = "freeform_hood.igs"


def bundled_part(name: str) -> Path:
    """Path of a part bundled with scanplan (``scanplan/data/parts``)."""
    from importlib import resources

    path = Path(str(resources.files("scanplan").joinpath("data", "parts", name)))
    if not path.exists():
        _fail(f"bundled part {name!r} not found in {path.parent}")
    return path


def _parse_faces(text: str | None) -> list[int] | None:
    if not text:
        return None
    try:
        return [int(x) for x in text.replace(" ", "").split(",") if x]
    except ValueError:
        _fail(f"--faces: expected comma-separated face ids such as 3,17,21, got {text!r}")
    return None


@app.command()
def plan(
    part: Optional[Path] = typer.Argument(None, help="IGES file; a bundled demonstration part when omitted"),
    output: Path = typer.Option(Path("plan.json"), "-o", "--output", help="plan file to write (JSON)"),
    faces: Optional[str] = typer.Option(None, "--faces", help="comma-separated face ids to plan (default: all)"),
    sensor: str = typer.Option("nrcc", "--sensor", help="sensor TOML file or bundled sensor name"),
    accuracy: Optional[float] = typer.Option(None, "--accuracy", help="specified accuracy: largest sigma in mm"),
    pose: Optional[Path] = typer.Option(None, "--pose", help="JSON 4x4 part-to-machine transform"),
    csv: Optional[Path] = typer.Option(None, "--csv", help="also write the viewpoints as CSV"),
    reach: str = typer.Option("sphere", "--reach", help="reach constraint: sphere (around the part) or none"),
    scene: Optional[Path] = typer.Option(None, "--scene", help="scene TOML: table, fixture, clamps around the part (part frame)"),
    occlusion: bool = typer.Option(True, "--occlusion/--no-occlusion", help="plan around what hides the surface or stops the head"),
    order: bool = typer.Option(True, "--order/--no-order", help="order the trajectories to reduce travel (the ordering QP)"),
    polish: int = typer.Option(3, "--polish", help="rounds of polishing stations on cells well above their accuracy floor (0: none)"),
    polish_slack: float = typer.Option(0.05, "--polish-slack", help="share above its accuracy floor a cell may keep unpolished"),
    allow_large: bool = typer.Option(False, "--allow-large", help="plan parts far larger than the sensor's range"),
    jobs: int = typer.Option(1, "--jobs", "-j", help="worker processes planning faces side by side (0: one per core); "
                             "the plan is the same whatever their number"),
    quiet: bool = typer.Option(False, "--quiet", help="no progress bar"),
) -> None:
    """Plan viewpoints that digitize the part (or the chosen faces) with the best modelled accuracy."""
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from scanplan.planning.options import PlanOptions
    from scanplan.planning.part import plan_part, read_pose
    from scanplan.sensor import load_sensor

    source = part if part is not None else bundled_part(DEMO_PART)
    p = _load(source)
    sens = load_sensor(sensor)
    options = PlanOptions(accuracy_sigma_mm=accuracy, reach=reach, allow_large=allow_large, occlusion=occlusion,
                          polish_rounds=polish, polish_slack=polish_slack)
    matrix = read_pose(pose) if pose is not None else None
    scene_name, objects = "", ()
    if scene is not None:
        from scanplan.visibility.scene import read_scene_objects

        scene_name, objects = read_scene_objects(scene)
    face_ids = _parse_faces(faces)
    console = Console(stderr=True)
    total = len(face_ids) if face_ids else len(p.faces)
    with Progress(
        TextColumn("[bold]planning[/] {task.description}"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
        console=console, disable=quiet, transient=True,
    ) as bar:
        task = bar.add_task(source.name, total=total)

        def progress(done: int, n: int, face_id: int) -> None:
            bar.update(task, completed=done, description=f"{source.name}: face {face_id}")

        result = plan_part(p, sens, options, faces=face_ids, pose=matrix, scene_objects=objects, scene_name=scene_name,
                           progress=progress, jobs=jobs)
    note = None
    if order and result.viewpoints:
        from scanplan.ordering import order_plan
        from scanplan.planning.part import part_scene

        built = None
        if occlusion and matrix is None:
            _, built, _ = part_scene(p, options, objects, scene_name)  # the scene the plan was made in
        elif occlusion:
            note = ("the moves between scans are not checked for collisions in the machine frame: "
                    "run `scanplan order PLAN.json --scene SCENE.toml` with the scene in that frame")
        what = f"ordering {len(result.trajectories)} trajectories" + (" and the moves between them" if built else "")
        with console.status(what) if not quiet else contextlib.nullcontext():
            result = order_plan(result, sens, scene=built)
    result.write_json(output)
    if csv is not None:
        result.write_csv(csv)
    _print_summary(result, output, accuracy)
    if note:
        typer.echo(f"note: {note}")


def _print_summary(result, output: Path, accuracy: float | None) -> None:
    from rich.console import Console
    from rich.table import Table

    s = result.summary
    table = Table(title=f"plan written to {output}", show_header=True)
    table.add_column("quantity")
    table.add_column("value", justify="right")
    table.add_row("faces planned", str(s["faces"]))
    table.add_row("trajectories", str(s["trajectories"]))
    table.add_row("viewpoints", str(s["viewpoints"]))
    table.add_row("area (mm^2)", f"{s['area_mm2']:.1f}")
    spec = f" (sigma <= {accuracy:g} mm)" if accuracy is not None else " (measured)"
    table.add_row("area meeting the specification" + spec, f"{100 * s['share_meeting_spec']:.2f} %")
    fmt = lambda x: "-" if x is None else f"{1000 * x:.2f} um"  # noqa: E731
    table.add_row("predicted mean sigma", fmt(s["mean_sigma_mm"]))
    table.add_row("predicted worst sigma", fmt(s["max_sigma_mm"]))
    for reason, area in sorted(s["uncovered_mm2"].items()):
        table.add_row(f"uncovered: {reason.replace('_', ' ')} (mm^2)", f"{area:.1f}")
    console = Console()
    console.print(table)
    q = result.sequence
    if q:
        table_moves = f"{q['travel_mm'] / 1000:.2f} m travel, scan time {q['scan_time_s']:.0f} s"
        console.print(f"order: {table_moves} (file order {q['file_order_scan_time_s']:.0f} s)"
                      + ("" if q["bound_s"] is None else f", within {100 * q['gap']:.1f} % of the QP's bound"))
        if q.get("moves"):
            blocked = sum(not m["free"] for m in q["moves"])
            console.print(f"moves between scans: {len(q['moves']) - blocked} of {len(q['moves'])} collision-free")
    for w in result.warnings:
        console.print(f"warning: {w}")


def _register_scan_commands() -> None:
    from scanplan.cli_scan import register_commands

    register_commands(app)


_register_scan_commands()


def main(argv: list[str] | None = None) -> None:
    """Entry point of the ``scanplan`` command."""
    try:
        app(args=argv, standalone_mode=True)
    except ScanplanError as exc:
        typer.echo(f"scanplan: error: {exc}", err=True)
        sys.exit(2)
    except MemoryError:
        typer.echo("scanplan: error: out of memory", err=True)
        sys.exit(2)
