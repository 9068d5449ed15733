"""Command-line subcommands around simulated scans: order, simulate, evaluate, register, baseline, compare.

Each command is a thin call to one pipeline function; errors a user can cause
are raised as :class:`scanplan.errors.ScanplanError` subclasses, which the
``scanplan`` entry point prints as one line (exit status 2). The commands are
added to the application by :func:`register_commands`.
"""

from __future__ import annotations

import json
import warnings
from pathlib import Path
from typing import Optional

import typer

from scanplan.errors import ScanplanError

__all__ = ["register_commands"]


def _part(path: Path):
    from scanplan.cad.part import load_part

    if not path.is_file():
        raise ScanplanError(f"{path}: no such file")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_part(path)


def _pose(path: Optional[Path]):
    if path is None:
        return None
    from scanplan.planning.part import read_pose

    return read_pose(path)


def _mm(x: float | None) -> str:
    return "-" if x is None else f"{1000 * x:.2f} um"


def simulate(
    plan: Path = typer.Argument(..., help="plan file (JSON)"),
    part: Path = typer.Argument(..., help="IGES file the plan was made for"),
    output: Path = typer.Option(..., "-o", "--output", help="point cloud to write (PLY)"),
    sensor: str = typer.Option("nrcc", "--sensor", help="sensor TOML file or bundled sensor name"),
    seed: int = typer.Option(0, "--seed", help="seed of the noise"),
    spacing: Optional[float] = typer.Option(None, "--spacing", help="profile spacing along a move, mm"),
    images: Optional[Path] = typer.Option(None, "--images", help="folder for per-trajectory range images (PNG, NPZ)"),
    exact: bool = typer.Option(False, "--exact", help="no noise: points on the exact surfaces"),
) -> None:
    """Simulate the plan's scans: range points with the sensor's noise, written as PLY."""
    from scanplan.cloud import write_cloud
    from scanplan.plan import read_plan
    from scanplan.sensor import load_sensor
    from scanplan.range_images import write_range_images
    from scanplan.simulation import SimulationOptions, simulate_plan

    sim = simulate_plan(read_plan(plan), _part(part), load_sensor(sensor), seed,
                        options=SimulationOptions(profile_spacing_mm=spacing, noise=not exact))
    write_cloud(output, sim.cloud, comment=f"simulated from {plan.name} and {part.name}, seed {seed}")
    typer.echo(f"wrote {output}: {len(sim.cloud)} points from {sim.rays_cast} rays "
               f"({sim.points_per_second:.0f} points/s)")
    if sim.empty_trajectories:
        ids = ", ".join(map(str, sim.empty_trajectories))
        planned = len(set(sim.viewpoint_trajectory.tolist()))
        typer.echo(f"{len(sim.empty_trajectories)} of {planned} trajectories measured "
                   f"no point (ids {ids}): every ray missed the part or met it outside the depth of field or the "
                   f"incidence limits")
    if images is not None:
        files = write_range_images(sim, images, stem=output.stem)
        typer.echo(f"wrote {len(files) // 2} range images to {images}")


def evaluate(
    cloud: Path = typer.Argument(..., help="point cloud (PLY)"),
    part: Path = typer.Argument(..., help="IGES file"),
    pose: Optional[Path] = typer.Option(None, "--pose", help="JSON 4x4 part-to-cloud transform (default: the plan's)"),
    plan: Optional[Path] = typer.Option(None, "--plan", help="keep only each trajectory's surface of interest"),
    max_points: int = typer.Option(200_000, "--max-points", help="points whose distances are computed"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Distances of the cloud's points to the exact trimmed NURBS model, per face and overall."""
    import numpy as np

    from scanplan.cloud import read_cloud
    from scanplan.evaluation import EvaluationOptions, evaluate as run, select_points
    from scanplan.plan import read_plan

    pc = read_cloud(cloud)
    p = _part(part)
    matrix = _pose(pose)
    mesh = None
    if plan is not None:
        pl = read_plan(plan)
        if matrix is None and pl.frame_name != "part":
            matrix = np.asarray(pl.part_to_frame, dtype=float)  # the cloud is in the plan's frame
        placed = p.transformed(matrix) if matrix is not None else p
        mesh = placed.tessellate(1e-3 * placed.diagonal_mm)
        pc = pc.subset(select_points(pc, pl, mesh))
    result = run(pc, p, pose=matrix, part_mesh=mesh, options=EvaluationOptions(max_points=max_points))
    if as_json:
        typer.echo(json.dumps(result.to_json()))
        return
    o = result.overall
    typer.echo(f"points {result.n_points} ({o.points} evaluated), coverage {100 * o.coverage:.2f} %")
    typer.echo(f"mean {_mm(o.mean_mm)}  rms {_mm(o.rms_mm)}  p95 {_mm(o.p95_mm)}  max {_mm(o.max_mm)}")
    for f in result.faces:
        typer.echo(f"  face {f.face_id:>8}: {f.points:>8} points  mean {_mm(f.mean_mm):>10}  "
                   f"max {_mm(f.max_mm):>10}  coverage {100 * f.coverage:6.2f} %")


def register(
    cloud: Path = typer.Argument(..., help="point cloud (PLY)"),
    part: Path = typer.Argument(..., help="IGES file"),
    initial: Optional[Path] = typer.Option(None, "--initial", help="JSON 4x4 rough part-to-cloud pose"),
    output: Optional[Path] = typer.Option(None, "-o", "--output", help="pose file to write (JSON)"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
) -> None:
    """Register the cloud to the CAD model (point-to-plane ICP); prints the part's pose and the residual."""
    from scanplan.cloud import read_cloud
    from scanplan.files import write_atomic
    from scanplan.registration import register as run

    result = run(read_cloud(cloud), _part(part), initial=_pose(initial))
    text = json.dumps(result.to_json())
    if output is not None:
        write_atomic(output, text + "\n")
    if as_json:
        typer.echo(text)
        return
    typer.echo("part-to-cloud pose:")
    for row in result.matrix:
        typer.echo("  " + "  ".join(f"{x:12.6f}" for x in row))
    typer.echo(f"rms {_mm(result.rms_mm)} over {result.inliers} of {result.points} points, "
               f"{result.iterations} iterations, {'converged' if result.converged else 'NOT converged'}")


def baseline(
    part: Path = typer.Argument(..., help="IGES file"),
    output: Path = typer.Option(..., "-o", "--output", help="plan file to write (JSON)"),
    sensor: str = typer.Option("nrcc", "--sensor", help="sensor TOML file or bundled sensor name"),
    pose: Optional[Path] = typer.Option(None, "--pose", help="JSON 4x4 part-to-machine transform"),
) -> None:
    """The plan an operator makes without the strategy: axis views, mid stand-off, raster passes."""
    from scanplan.planning.baseline import naive_plan
    from scanplan.sensor import load_sensor

    result = naive_plan(_part(part), load_sensor(sensor), pose=_pose(pose))
    result.write_json(output)
    s = result.summary
    typer.echo(f"wrote {output}: {s['viewpoints']} viewpoints, {s['trajectories']} passes")


def compare(
    part: Path = typer.Argument(..., help="IGES file"),
    sensor: str = typer.Option("nrcc", "--sensor", help="sensor TOML file or bundled sensor name"),
    plan: Optional[Path] = typer.Option(None, "--plan", help="use this plan instead of planning"),
    naive: Optional[Path] = typer.Option(None, "--baseline", help="use this baseline plan instead of making it"),
    seed: int = typer.Option(0, "--seed", help="seed of the noise"),
    as_json: bool = typer.Option(False, "--json", help="print one JSON object"),
    jobs: int = typer.Option(1, "--jobs", "-j", help="worker processes planning faces side by side (0: one per core)"),
) -> None:
    """Plan, simulate and evaluate with and without the strategy; print the paper's table."""
    from scanplan.comparison import compare as run
    from scanplan.plan import read_plan
    from scanplan.sensor import load_sensor

    result = run(_part(part), load_sensor(sensor), strategy=read_plan(plan) if plan else None,
                 baseline=read_plan(naive) if naive else None, seed=seed,
                 progress=None if as_json else (lambda text: typer.echo(text, err=True)), jobs=jobs)
    if as_json:
        typer.echo(json.dumps(result.to_json()))
        return
    from rich.console import Console
    from rich.table import Table

    a, b = result.strategy.summary(), result.baseline.summary()
    table = Table(title=f"{part.name}: with and without the strategy")
    for col in ("quantity", "without (baseline)", "with (strategy)"):
        table.add_column(col, justify="right" if col != "quantity" else "left")
    table.add_row("mean distance to CAD", _mm(b["mean_mm"]), _mm(a["mean_mm"]))
    table.add_row("RMS distance", _mm(b["rms_mm"]), _mm(a["rms_mm"]))
    table.add_row("95th percentile", _mm(b["p95_mm"]), _mm(a["p95_mm"]))
    table.add_row("coverage of the area", f"{100 * b['coverage']:.2f} %", f"{100 * a['coverage']:.2f} %")
    table.add_row("viewpoints", str(b["viewpoints"]), str(a["viewpoints"]))
    table.add_row("estimated scan time (ordered)", f"{b['scan_time_s']:.0f} s", f"{a['scan_time_s']:.0f} s")
    table.add_row("points (kept)", f"{b['points_kept']}", f"{a['points_kept']}")
    Console().print(table)
    ratio = result.ratio
    typer.echo("ratio of mean distances (with / without): " + ("-" if ratio is None else f"{ratio:.3f}"))
    common = result.to_json().get("common_area")
    if common and common["ratio"] is not None:
        typer.echo(f"on the {100 * common['area_share']:.1f} % of the area both plans cover: mean "
                   f"{_mm(common['baseline_mean_mm'])} without, {_mm(common['strategy_mean_mm'])} with, "
                   f"ratio {common['ratio']:.3f}")
    floor = result.against_floor()
    if floor is not None and floor["ratio_floor"] is not None:
        a_f, b_f = floor["strategy"], floor["baseline"]
        typer.echo(f"per unit area: mean {_mm(b_f['area_mean_mm'])} without, {_mm(a_f['area_mean_mm'])} with; "
                   f"the best any pose could give the same areas (accuracy floor): {_mm(b_f['floor_mm'])}, "
                   f"{_mm(a_f['floor_mm'])}; no plan measuring the strategy's area gets a ratio below "
                   f"{floor['ratio_floor']:.3f}")


def _home(text: Optional[str]):
    if text is None:
        return None
    try:
        values = tuple(float(x) for x in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3:
        raise ScanplanError(f"--home: expected three numbers X,Y,Z in mm, got {text!r}")
    return values


def order(
    plan: Path = typer.Argument(..., help="plan file (JSON)"),
    output: Path = typer.Option(..., "-o", "--output", help="ordered plan file to write (JSON)"),
    sensor: str = typer.Option("nrcc", "--sensor", help="sensor TOML file or bundled sensor name"),
    scene: Optional[Path] = typer.Option(None, "--scene", help="scene TOML (objects in the plan's frame): collision-free moves"),
    part: Optional[Path] = typer.Option(None, "--part", help="IGES file of the scene's part (default: the plan's part path)"),
    home: Optional[str] = typer.Option(None, "--home", help="head position before the first scan, X,Y,Z in mm (default: free start)"),
    turn_speed: Optional[float] = typer.Option(None, "--turn-speed", help="turn rate of the head, deg/s (default: turns not timed)"),
    qp_solver: str = typer.Option("clarabel", "--qp-solver", help="solver of the ordering QP: clarabel (interior point) or osqp (ADMM)"),
) -> None:
    """Order the plan's trajectories to reduce travel (the ordering QP); writes the plan in execution order."""
    import numpy as np

    from scanplan.ordering import OrderOptions, order_plan
    from scanplan.plan import read_plan
    from scanplan.sensor import load_sensor

    pl = read_plan(plan)
    options = OrderOptions(home_mm=_home(home), turn_speed_deg_s=turn_speed, qp_solver=qp_solver)
    built = None
    if scene is not None:
        from scanplan.visibility.scene import Scene, read_scene_objects

        placed = _part(part if part is not None else Path(pl.part["path"]))
        matrix = np.asarray(pl.part_to_frame, dtype=float)
        if not np.allclose(matrix, np.eye(4)):
            placed = placed.transformed(matrix)
        name, objects = read_scene_objects(scene)
        built = Scene.from_part(placed, objects, name=name)
    result = order_plan(pl, load_sensor(sensor), scene=built, options=options)
    result.write_json(output)
    q = result.sequence
    bound = "-" if q["bound_s"] is None else f"{q['bound_s']:.1f} s (gap {100 * q['gap']:.1f} %)"
    typer.echo(f"wrote {output}: {len(result.trajectories)} trajectories, {sum(t['reversed'] for t in q['trajectories'])} "
               f"reversed; moves between scans {q['tour_cost_s']:.1f} s (file order {q['file_order_tour_cost_s']:.1f} s), "
               f"bound {bound}; travel {q['travel_mm']:.0f} mm (file order {q['file_order_travel_mm']:.0f} mm), "
               f"scan time {q['scan_time_s']:.0f} s (file order {q['file_order_scan_time_s']:.0f} s)")
    if scene is not None:
        blocked = sum(not m["free"] for m in q["moves"])
        typer.echo(f"collision-free moves: {len(q['moves']) - blocked} of {len(q['moves'])}")


def register_commands(app: typer.Typer) -> None:
    """Add the ``order``, ``simulate``, ``evaluate``, ``register``, ``baseline`` and ``compare`` subcommands to ``app``."""
    for command in (order, simulate, evaluate, register, baseline, compare):
        app.command(name=command.__name__)(command)
