"""The order in which a plan's trajectories are scanned: transition costs, the tour, the ordered plan.

A plan's trajectories are the units to order; each is scanned with its
viewpoints consecutive, forwards or reversed (``formulations/ordering_qp.md``
section 1). The transition cost between the end of one scan and the start of
the next is the travel time of equation (1): the straight distance over the
sensor's ``travel_speed_mm_s``, or the turn of the head over a turn rate when
one is given and takes longer. The tour is an open path from a free start
(or a home position) and is found by :func:`scanplan.formulations.ordering_qp.order_nodes`:
the ordering QP, rounding and local search.

:func:`order_plan` returns a new :class:`~scanplan.plan.Plan` in execution
order: viewpoint indices, trajectory ids and stations renumbered, a reversed
trajectory with its viewpoints reversed and each scanning move run backwards
(``scan_start_mm`` and ``scan_end_mm`` swapped, so the plan file still means
"move from start to end"), and a ``sequence`` record (plan schema 1.2) with
the tour's cost, the QP's solver, the relaxation's bound, the gap, the travel and the
estimated scan time. Given a scene, every move between consecutive scans is
made collision-free (:func:`scanplan.planning.moves.plan_move`) and its
waypoints are stored in the sequence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from scanplan.errors import PlanningError
from scanplan.formulations.ordering_qp import QP_SOLVERS, Tour, order_nodes
from scanplan.frames import viewpoint_frames
from scanplan.plan import SCHEMA_VERSION, Plan, Trajectory, _r

__all__ = ["OrderOptions", "scan_segments", "node_geometry", "transition_costs", "move_times_s", "plan_tour", "order_plan"]


@dataclass(frozen=True)
class OrderOptions:
    """How a plan is ordered.

    Parameters
    ----------
    home_mm : (3,) float, mm, optional
        The head's position before the first scan, in the plan's frame; a free
        start (the first transition costs nothing) by default.
    turn_speed_deg_s : float, deg/s, optional
        Turn rate of the head between scans (equation 1); turns are not timed by default.
    step_mm, margin_mm : float, mm
        Sampling step and clearance of the collision-free moves (with a scene only).
    max_iter : int
        Transit QP solves per move, at most (with a scene only).
    qp_solver : {"clarabel", "osqp"}
        Solver of the ordering QP (``formulations/ordering_qp.md`` section 5).
    """

    home_mm: tuple[float, float, float] | None = None
    turn_speed_deg_s: float | None = None
    step_mm: float = 1.0
    margin_mm: float = 2.0
    max_iter: int = 25
    qp_solver: str = "clarabel"

    def __post_init__(self) -> None:
        if self.home_mm is not None:
            h = np.asarray(self.home_mm, dtype=float)
            if h.shape != (3,) or not np.all(np.isfinite(h)):
                raise PlanningError(f"OrderOptions.home_mm: expected a finite (3,) position, got {self.home_mm!r}")
            object.__setattr__(self, "home_mm", tuple(float(x) for x in h))
        if self.turn_speed_deg_s is not None and not (math.isfinite(self.turn_speed_deg_s) and self.turn_speed_deg_s > 0):
            raise PlanningError(f"OrderOptions.turn_speed_deg_s: expected a finite value > 0, got {self.turn_speed_deg_s!r}")
        for name in ("step_mm", "margin_mm"):
            if not getattr(self, name) > 0:
                raise PlanningError(f"OrderOptions.{name}: expected a value > 0, got {getattr(self, name)!r}")
        if isinstance(self.max_iter, bool) or not isinstance(self.max_iter, int) or self.max_iter < 1:
            raise PlanningError(f"OrderOptions.max_iter: expected an integer >= 1, got {self.max_iter!r}")
        if self.qp_solver not in QP_SOLVERS:
            raise PlanningError(f"OrderOptions.qp_solver: expected one of {', '.join(QP_SOLVERS)}, got {self.qp_solver!r}")


def scan_segments(plan: Plan) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ends of every viewpoint's scanning move, in the plan's frame.

    Returns
    -------
    a, b : (v, 3) float, mm
        ``position + scan_start_mm * travel_axis`` and ``position + scan_end_mm * travel_axis``.
    frames : (v, 3, 3) float
        The viewpoints' sensor frames (held during the move).
    """
    if not plan.viewpoints:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3, 3))
    pos = np.array([vp.position_mm for vp in plan.viewpoints], dtype=float)
    axis = np.array([vp.travel_axis for vp in plan.viewpoints], dtype=float)
    s0 = np.array([vp.scan_start_mm for vp in plan.viewpoints], dtype=float)
    s1 = np.array([vp.scan_end_mm for vp in plan.viewpoints], dtype=float)
    return pos + s0[:, None] * axis, pos + s1[:, None] * axis, viewpoint_frames(plan.poses)


def _members(plan: Plan) -> list[tuple[int, ...]]:
    """Viewpoints of each trajectory; every viewpoint must belong to exactly one."""
    count = np.zeros(len(plan.viewpoints), dtype=int)
    out = []
    for t in plan.trajectories:
        if not t.viewpoints:
            raise PlanningError(f"order_plan: trajectory {t.id} has no viewpoints")
        count[list(t.viewpoints)] += 1
        out.append(tuple(t.viewpoints))
    bad = np.flatnonzero(count != 1)
    if bad.size:
        raise PlanningError(f"order_plan: viewpoint {int(bad[0])} belongs to {int(count[bad[0]])} trajectories; expected exactly one")
    return out


def node_geometry(plan: Plan) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Start and end of every node (``formulations/ordering_qp.md`` section 1).

    Node 0 is the depot (zeros here), node ``1 + 2 i`` trajectory ``i`` (in the
    plan's order) forwards, ``2 + 2 i`` reversed.

    Returns
    -------
    starts, ends : (2 n + 1, 3) float, mm
    start_frames, end_frames : (2 n + 1, 3, 3) float
    """
    a, b, frames = scan_segments(plan)
    members = _members(plan)
    n = len(members)
    starts, ends = np.zeros((2 * n + 1, 3)), np.zeros((2 * n + 1, 3))
    fs, fe = np.tile(np.eye(3), (2 * n + 1, 1, 1)), np.tile(np.eye(3), (2 * n + 1, 1, 1))
    first = np.array([m[0] for m in members], dtype=int)
    last = np.array([m[-1] for m in members], dtype=int)
    fwd, rev = 1 + 2 * np.arange(n), 2 + 2 * np.arange(n)
    starts[fwd], ends[fwd], fs[fwd], fe[fwd] = a[first], b[last], frames[first], frames[last]
    starts[rev], ends[rev], fs[rev], fe[rev] = b[last], a[first], frames[last], frames[first]
    return starts, ends, fs, fe


def _turn_deg(frames_a: np.ndarray, frames_b: np.ndarray) -> np.ndarray:
    """Rotation angle between frames, degrees (``frames_a`` (m, 3, 3) against ``frames_b`` (k, 3, 3): (m, k))."""
    trace = np.einsum("uij,vij->uv", frames_a, frames_b)
    return np.degrees(np.arccos(np.clip((trace - 1.0) / 2.0, -1.0, 1.0)))


def transition_costs(starts: np.ndarray, ends: np.ndarray, start_frames: np.ndarray | None = None,
                     end_frames: np.ndarray | None = None, *, travel_speed_mm_s: float,
                     turn_speed_deg_s: float | None = None, home_mm=None) -> np.ndarray:
    """The transition cost matrix over nodes (``formulations/ordering_qp.md`` equation 1).

    Parameters
    ----------
    starts, ends : (N, 3) float, mm
        Start and end of every node (row 0, the depot, is ignored).
    start_frames, end_frames : (N, 3, 3) float, optional
        Their orientations; needed with ``turn_speed_deg_s``.
    travel_speed_mm_s : float, mm/s
    turn_speed_deg_s : float, deg/s, optional
    home_mm : (3,) float, mm, optional
        The depot's position; a free start by default.

    Returns
    -------
    (N, N) float, s
        ``cost[u, v]``: from the end of ``u`` to the start of ``v``; ``cost[u, 0] = 0`` (open path).
    """
    starts, ends = np.asarray(starts, dtype=float), np.asarray(ends, dtype=float)
    cost = np.linalg.norm(starts[None, :, :] - ends[:, None, :], axis=2) / float(travel_speed_mm_s)
    if turn_speed_deg_s is not None:
        if start_frames is None or end_frames is None:
            raise PlanningError("transition_costs: a turn speed needs start_frames and end_frames")
        cost = np.maximum(cost, _turn_deg(np.asarray(end_frames, float), np.asarray(start_frames, float)) / turn_speed_deg_s)
    cost[:, 0] = 0.0
    if home_mm is None:
        cost[0, :] = 0.0
    else:
        cost[0, :] = np.linalg.norm(starts - np.asarray(home_mm, dtype=float)[None, :], axis=1) / float(travel_speed_mm_s)
        cost[0, 0] = 0.0
    return cost


def move_times_s(lengths_mm: np.ndarray, turns_deg: np.ndarray, travel_speed_mm_s: float,
                 turn_speed_deg_s: float | None) -> np.ndarray:
    """Times of moves of given lengths and turns (equation 1), s."""
    t = np.asarray(lengths_mm, dtype=float) / float(travel_speed_mm_s)
    if turn_speed_deg_s is not None:
        t = np.maximum(t, np.asarray(turns_deg, dtype=float) / turn_speed_deg_s)
    return t


def plan_tour(plan: Plan, sensor, options: OrderOptions | None = None) -> Tour:
    """The tour of a plan's trajectories (the QP, rounding, local search); see :func:`order_plan`."""
    opts = options or OrderOptions()
    starts, ends, fs, fe = node_geometry(plan)
    cost = transition_costs(starts, ends, fs, fe, travel_speed_mm_s=sensor.travel_speed_mm_s,
                            turn_speed_deg_s=opts.turn_speed_deg_s, home_mm=opts.home_mm)
    return order_nodes(cost, solver=opts.qp_solver)


def _travel(plan: Plan, sensor, opts: OrderOptions) -> tuple[float, float]:
    """Straight travel of a plan in its own viewpoint order: length (mm) and time (s), from home when given."""
    a, b, frames = scan_segments(plan)
    if a.shape[0] == 0:
        return 0.0, 0.0
    lengths = np.linalg.norm(a[1:] - b[:-1], axis=1)
    turns = np.degrees(np.arccos(np.clip((np.einsum("kij,kij->k", frames[:-1], frames[1:]) - 1.0) / 2.0, -1.0, 1.0)))
    if opts.home_mm is not None:
        lengths = np.r_[np.linalg.norm(a[0] - np.asarray(opts.home_mm)), lengths]
        turns = np.r_[0.0, turns]
    return float(lengths.sum()), float(move_times_s(lengths, turns, sensor.travel_speed_mm_s, opts.turn_speed_deg_s).sum())


def _reordered(plan: Plan, path: np.ndarray) -> tuple[Plan, list[dict]]:
    """The plan with its trajectories in the order and directions of ``path``."""
    members = _members(plan)
    by_id = list(plan.trajectories)
    viewpoints, trajectories, record = [], [], []
    for new_id, node in enumerate(path[1:]):
        i, reverse = (int(node) - 1) // 2, int(node) % 2 == 0
        seq = members[i][::-1] if reverse else members[i]
        new_idx = []
        for station, old in enumerate(seq):
            vp = plan.viewpoints[old]
            s0, s1 = (vp.scan_end_mm, vp.scan_start_mm) if reverse else (vp.scan_start_mm, vp.scan_end_mm)
            new_idx.append(len(viewpoints))
            viewpoints.append(replace(vp, index=len(viewpoints), trajectory_id=new_id, station=station,
                                      scan_start_mm=s0, scan_end_mm=s1))
        t = by_id[i]
        trajectories.append(Trajectory(new_id, t.face_id, t.region, t.band, tuple(new_idx)))
        record.append({"source_id": t.id, "reversed": bool(reverse)})
    return replace(plan, viewpoints=tuple(viewpoints), trajectories=tuple(trajectories)), record


def _pose_at(vp, offset_mm: float) -> np.ndarray:
    """(7,) pose of a viewpoint moved ``offset_mm`` along its travel axis."""
    c = np.asarray(vp.position_mm, float) + offset_mm * np.asarray(vp.travel_axis, float)
    return np.array([*c, vp.phi_deg, vp.theta_deg, vp.psi_deg, vp.gamma_deg])


def _scene_moves(plan: Plan, sensor, scene, opts: OrderOptions) -> tuple[list[dict], np.ndarray]:
    """Collision-free moves between consecutive scans (section 8): records and lengths, mm."""
    from scanplan.planning.moves import plan_move

    vps = plan.viewpoints
    records, lengths = [], []
    for k in range(len(vps) - 1):
        move = plan_move(scene, sensor, _pose_at(vps[k], vps[k].scan_end_mm), _pose_at(vps[k + 1], vps[k + 1].scan_start_mm),
                         step_mm=opts.step_mm, margin_mm=opts.margin_mm, max_iter=opts.max_iter)
        lengths.append(move.length_mm)
        records.append({"after_viewpoint": k, "free": bool(move.free), "length_mm": _r(move.length_mm),
                        "waypoints": [[_r(x) for x in row] for row in np.asarray(move.waypoints)[1:-1]]})
    return records, np.asarray(lengths, dtype=float)


def order_plan(plan: Plan, sensor, *, scene=None, options: OrderOptions | None = None) -> Plan:
    """The plan in execution order, with its ``sequence`` (module docstring).

    Parameters
    ----------
    plan : Plan
        Every viewpoint must belong to exactly one trajectory.
    sensor : Sensor
        Its ``travel_speed_mm_s`` and ``scan_speed_mm_s`` time the moves.
    scene : scanplan.visibility.scene.Scene, optional
        In the plan's frame; when given, the moves between consecutive scans are
        made collision-free and their waypoints stored.
    options : OrderOptions, optional

    Returns
    -------
    Plan
        Schema 1.2, with ``sequence``: ``qp_solver``, ``tour_cost_s`` (transition time, equation 2),
        ``bound_s`` and ``gap`` (equation 12; ``None`` where the QP gave no bound),
        ``file_order_tour_cost_s``, ``travel_mm`` and ``scan_time_s`` of the ordered
        plan and ``file_order_travel_mm``, ``file_order_scan_time_s`` of the input's
        viewpoint order, and per trajectory its ``source_id`` and ``reversed``.

    Raises
    ------
    PlanningError
        A viewpoint in no trajectory or in several.
    """
    opts = options or OrderOptions()
    tour = plan_tour(plan, sensor, opts)
    ordered, record = _reordered(plan, tour.path)
    a, b, frames = scan_segments(ordered)
    scanning_s = float(np.abs(np.linalg.norm(b - a, axis=1)).sum() / sensor.scan_speed_mm_s) if a.size else 0.0
    before_mm, before_s = _travel(plan, sensor, opts)
    travel_mm, travel_s = _travel(ordered, sensor, opts)
    moves: list[dict] = []
    if scene is not None and len(ordered.viewpoints) > 1:
        moves, lengths = _scene_moves(ordered, sensor, scene, opts)
        turns = np.degrees(np.arccos(np.clip((np.einsum("kij,kij->k", frames[:-1], frames[1:]) - 1.0) / 2.0, -1.0, 1.0)))
        home_mm = float(np.linalg.norm(a[0] - np.asarray(opts.home_mm))) if opts.home_mm is not None else 0.0
        travel_mm = home_mm + float(lengths.sum())
        travel_s = home_mm / sensor.travel_speed_mm_s + float(
            move_times_s(lengths, turns, sensor.travel_speed_mm_s, opts.turn_speed_deg_s).sum())
    gap = tour.gap
    sequence = {
        "method": "ordering_qp",
        "start": "free" if opts.home_mm is None else "home",
        "home_mm": None if opts.home_mm is None else [_r(x) for x in opts.home_mm],
        "travel_speed_mm_s": _r(sensor.travel_speed_mm_s),
        "scan_speed_mm_s": _r(sensor.scan_speed_mm_s),
        "turn_speed_deg_s": None if opts.turn_speed_deg_s is None else _r(opts.turn_speed_deg_s),
        "qp_status": tour.status,
        "qp_rounds": tour.rounds,
        "qp_solver": opts.qp_solver,
        "tour_cost_s": _r(tour.cost_s),
        "bound_s": _r(tour.bound_s) if math.isfinite(tour.bound_s) else None,
        "gap": None if gap is None else _r(gap),
        "file_order_tour_cost_s": _r(tour.file_order_cost_s),
        "travel_mm": _r(travel_mm),
        "scan_time_s": _r(scanning_s + travel_s),
        "file_order_travel_mm": _r(before_mm),
        "file_order_scan_time_s": _r(scanning_s + before_s),
        "collision_checked": scene is not None,
        "moves": moves,
        "trajectories": record,
    }
    return replace(ordered, sequence=sequence, schema_version=SCHEMA_VERSION)
