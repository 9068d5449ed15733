"""Sensing plans: frozen dataclasses, JSON with a schema version, CSV of viewpoints.

The JSON layout is described by ``scanplan/data/plan.schema.json`` (JSON Schema
2020-12). Every viewpoint carries its pose both as Euler angles (intrinsic z-y-z,
``R = Rz(phi) Ry(theta) Rz(psi)``) and as explicit unit vectors (``boresight``,
``sweep_axis``, ``travel_axis``, the columns of ``R`` in the order travel, sweep,
boresight), so a consumer needs no knowledge of the Euler convention. The scanning
move of a viewpoint runs from ``position + scan_start_mm * travel_axis`` to
``position + scan_end_mm * travel_axis`` with the orientation held.

Schema versions: 1.0; 1.1, which adds an optional top-level ``sequence``
(the execution order found by :func:`scanplan.ordering.order_plan`: tour cost,
the ordering QP's bound and gap, travel, scan time, and the collision-free
moves between scans where a scene was given); and 1.2, whose sequence also
records the ordering QP's solver (``qp_solver``). The planner's plans carry
no sequence and are written as 1.0, so they stay readable by 1.0 readers; a
plan with a sequence is written as the version its content needs (1.2 with
``qp_solver``, 1.1 without); all three versions are read.
"""

from __future__ import annotations

import csv
import io
import json
import os
from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from scanplan.errors import PlanFileError
from scanplan.files import write_atomic

__all__ = ["SCHEMA_VERSION", "SCHEMA_VERSIONS", "Viewpoint", "Trajectory", "Uncovered", "FaceSummary", "Plan", "read_plan"]

#: The newest schema version this module writes (with a sequence); every version it reads.
SCHEMA_VERSION = "1.2"
SCHEMA_VERSIONS = ("1.0", "1.1", "1.2")


def _r(x: float, nd: int = 9) -> float:
    """Round for the plan file (nanometre and nano-degree resolution)."""
    v = round(float(x), nd)
    return 0.0 if v == 0 else v


def _opt(x) -> float | None:
    return None if x is None or not np.isfinite(x) else _r(x)


@dataclass(frozen=True)
class Viewpoint:
    """One viewpoint of a plan (units: mm, degrees)."""

    index: int
    face_id: int
    trajectory_id: int
    station: int
    position_mm: tuple[float, float, float]
    phi_deg: float
    theta_deg: float
    psi_deg: float
    gamma_deg: float
    boresight: tuple[float, float, float]
    sweep_axis: tuple[float, float, float]
    travel_axis: tuple[float, float, float]
    scan_start_mm: float
    scan_end_mm: float
    mean_sigma_mm: float | None
    max_sigma_mm: float | None
    area_mm2: float

    @property
    def pose(self) -> np.ndarray:
        """``(7,)``: x, y, z, phi, theta, psi, gamma."""
        return np.array([*self.position_mm, self.phi_deg, self.theta_deg, self.psi_deg, self.gamma_deg])

    def to_json(self) -> dict:
        return {
            "index": self.index,
            "face_id": self.face_id,
            "trajectory_id": self.trajectory_id,
            "station": self.station,
            "position_mm": list(self.position_mm),
            "phi_deg": self.phi_deg,
            "theta_deg": self.theta_deg,
            "psi_deg": self.psi_deg,
            "gamma_deg": self.gamma_deg,
            "boresight": list(self.boresight),
            "sweep_axis": list(self.sweep_axis),
            "travel_axis": list(self.travel_axis),
            "scan_start_mm": self.scan_start_mm,
            "scan_end_mm": self.scan_end_mm,
            "predicted": {"mean_sigma_mm": self.mean_sigma_mm, "max_sigma_mm": self.max_sigma_mm, "area_mm2": self.area_mm2},
        }

    @classmethod
    def from_json(cls, d: dict) -> "Viewpoint":
        p = d["predicted"]
        return cls(
            d["index"], d["face_id"], d["trajectory_id"], d["station"], tuple(d["position_mm"]),
            d["phi_deg"], d["theta_deg"], d["psi_deg"], d["gamma_deg"], tuple(d["boresight"]),
            tuple(d["sweep_axis"]), tuple(d["travel_axis"]), d["scan_start_mm"], d["scan_end_mm"],
            p["mean_sigma_mm"], p["max_sigma_mm"], p["area_mm2"],
        )


@dataclass(frozen=True)
class Trajectory:
    """A pass: consecutive viewpoints along one scan line of a face region."""

    id: int
    face_id: int
    region: int
    band: int
    viewpoints: tuple[int, ...]

    def to_json(self) -> dict:
        return {"id": self.id, "face_id": self.face_id, "region": self.region, "band": self.band, "viewpoints": list(self.viewpoints)}

    @classmethod
    def from_json(cls, d: dict) -> "Trajectory":
        return cls(d["id"], d["face_id"], d["region"], d["band"], tuple(d["viewpoints"]))


@dataclass(frozen=True)
class Uncovered:
    """A region of a face that is not digitized to specification, with its reason."""

    face_id: int
    reason: str
    area_mm2: float
    share: float
    loops_uv: tuple[tuple[tuple[float, float], ...], ...]

    def to_json(self) -> dict:
        return {"face_id": self.face_id, "reason": self.reason, "area_mm2": self.area_mm2, "share": self.share,
                "loops_uv": [[list(p) for p in loop] for loop in self.loops_uv]}

    @classmethod
    def from_json(cls, d: dict) -> "Uncovered":
        return cls(d["face_id"], d["reason"], d["area_mm2"], d["share"], tuple(tuple(tuple(p) for p in lp) for lp in d["loops_uv"]))


@dataclass(frozen=True)
class FaceSummary:
    """Predicted accuracy of one face."""

    face_id: int
    area_mm2: float
    share_meeting_spec: float
    digitizable_share_meeting_spec: float
    mean_sigma_mm: float | None
    max_sigma_mm: float | None
    regions: int
    viewpoints: int

    def to_json(self) -> dict:
        return dict(self.__dict__)

    @classmethod
    def from_json(cls, d: dict) -> "FaceSummary":
        return cls(**d)


@dataclass(frozen=True)
class Plan:
    """A sensing plan (see the module docstring and the JSON schema).

    ``viewpoints`` are in execution order once the plan is ordered; ``sequence``
    then holds the ordering's record (JSON-like dict, schema ``$defs/sequence``).
    """

    frame_name: str
    part_to_frame: tuple[tuple[float, ...], ...]
    part: dict
    sensor: dict
    options: dict
    viewpoints: tuple[Viewpoint, ...]
    trajectories: tuple[Trajectory, ...]
    uncovered: tuple[Uncovered, ...]
    faces: tuple[FaceSummary, ...]
    summary: dict
    warnings: tuple[str, ...] = ()
    schema_version: str = "1.0"
    sequence: dict | None = None

    @property
    def poses(self) -> np.ndarray:
        """``(n, 7)`` poses of the viewpoints."""
        return np.array([vp.pose for vp in self.viewpoints]).reshape(-1, 7)

    def _written_version(self) -> str:
        """The schema version the plan's content needs: 1.2 records the QP's solver, 1.1 a sequence without it."""
        if self.sequence is None:
            return self.schema_version
        return "1.2" if "qp_solver" in self.sequence else "1.1"

    def to_json_dict(self) -> dict:
        d = {
            "schema_version": self._written_version(),
            "units": {"length": "mm", "angle": "deg"},
            "frame": {"name": self.frame_name, "part_to_frame": [list(r) for r in self.part_to_frame]},
            "part": self.part,
            "sensor": self.sensor,
            "options": self.options,
            "viewpoints": [vp.to_json() for vp in self.viewpoints],
            "trajectories": [t.to_json() for t in self.trajectories],
            "uncovered": [u.to_json() for u in self.uncovered],
            "faces": [f.to_json() for f in self.faces],
            "summary": self.summary,
            "warnings": list(self.warnings),
        }
        if self.sequence is not None:
            d["sequence"] = self.sequence
        return d

    def to_json(self) -> str:
        """The plan as JSON text (deterministic: sorted keys, fixed float rounding)."""
        return json.dumps(self.to_json_dict(), indent=1, sort_keys=True, allow_nan=False) + "\n"

    @classmethod
    def from_json_dict(cls, d: dict, source: str = "plan") -> "Plan":
        validate_plan_dict(d, source)
        return cls(
            frame_name=d["frame"]["name"],
            part_to_frame=tuple(tuple(r) for r in d["frame"]["part_to_frame"]),
            part=d["part"],
            sensor=d["sensor"],
            options=d["options"],
            viewpoints=tuple(Viewpoint.from_json(v) for v in d["viewpoints"]),
            trajectories=tuple(Trajectory.from_json(t) for t in d["trajectories"]),
            uncovered=tuple(Uncovered.from_json(u) for u in d["uncovered"]),
            faces=tuple(FaceSummary.from_json(f) for f in d["faces"]),
            summary=d["summary"],
            warnings=tuple(d["warnings"]),
            schema_version=d["schema_version"],
            sequence=d.get("sequence"),
        )

    def write_json(self, path: str | os.PathLike) -> None:
        """Write the plan as JSON, atomically."""
        write_atomic(path, self.to_json())

    def to_csv(self) -> str:
        """One row per viewpoint."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["index", "face_id", "trajectory_id", "station", "x_mm", "y_mm", "z_mm", "phi_deg", "theta_deg", "psi_deg",
                    "gamma_deg", "bx", "by", "bz", "sx", "sy", "sz", "tx", "ty", "tz", "scan_start_mm", "scan_end_mm",
                    "mean_sigma_mm", "max_sigma_mm", "area_mm2"])
        for vp in self.viewpoints:
            w.writerow([vp.index, vp.face_id, vp.trajectory_id, vp.station, *vp.position_mm, vp.phi_deg, vp.theta_deg, vp.psi_deg,
                        vp.gamma_deg, *vp.boresight, *vp.sweep_axis, *vp.travel_axis, vp.scan_start_mm, vp.scan_end_mm,
                        "" if vp.mean_sigma_mm is None else vp.mean_sigma_mm, "" if vp.max_sigma_mm is None else vp.max_sigma_mm,
                        vp.area_mm2])
        return buf.getvalue()

    def write_csv(self, path: str | os.PathLike) -> None:
        """Write the viewpoints as CSV, atomically."""
        write_atomic(path, self.to_csv())


@lru_cache(maxsize=1)
def plan_schema() -> dict:
    """The plan file's JSON Schema."""
    text = resources.files("scanplan").joinpath("data/plan.schema.json").read_text(encoding="utf-8")
    return json.loads(text)


def validate_plan_dict(d: Any, source: str = "plan") -> None:
    """Check a decoded plan file against the schema.

    Raises
    ------
    PlanFileError
        Naming the path of the first failing field, e.g. ``viewpoints/3/theta_deg``.
    """
    try:
        import jsonschema
    except ImportError as exc:  # pragma: no cover - jsonschema is a core dependency
        raise PlanFileError("validating a plan needs the package 'jsonschema'") from exc
    validator = jsonschema.Draft202012Validator(plan_schema())
    errors = sorted(validator.iter_errors(d), key=lambda e: (list(map(str, e.absolute_path)), e.message))
    if errors:
        err = errors[0]
        where = "/".join(str(p) for p in err.absolute_path) or "(top level)"
        raise PlanFileError(f"{source}: field {where}: {err.message}")
    if d["schema_version"] not in SCHEMA_VERSIONS:  # also fixed by the schema's enum
        raise PlanFileError(f"{source}: schema_version {d['schema_version']!r}, expected one of {SCHEMA_VERSIONS}")
    if "sequence" in d and d["schema_version"] == "1.0":
        raise PlanFileError(f"{source}: field sequence: needs schema_version '1.1', got '1.0'")
    if "sequence" in d and "qp_solver" in d["sequence"] and d["schema_version"] != "1.2":
        raise PlanFileError(f"{source}: field sequence/qp_solver: needs schema_version '1.2', got {d['schema_version']!r}")
    if "sequence" in d and "qp_solver" not in d["sequence"] and d["schema_version"] == "1.2":
        raise PlanFileError(f"{source}: field sequence/qp_solver: required by schema_version '1.2'")
    n = len(d["viewpoints"])
    for k, vp in enumerate(d["viewpoints"]):
        if vp["index"] != k:
            raise PlanFileError(f"{source}: field viewpoints/{k}/index: expected {k}, got {vp['index']}")
    for k, t in enumerate(d["trajectories"]):
        for j, i in enumerate(t["viewpoints"]):
            if i >= n:
                raise PlanFileError(f"{source}: field trajectories/{k}/viewpoints/{j}: viewpoint {i} does not exist ({n} viewpoints)")
    for k, move in enumerate((d.get("sequence") or {}).get("moves", [])):
        if move["after_viewpoint"] + 1 >= n:
            raise PlanFileError(f"{source}: field sequence/moves/{k}/after_viewpoint: expected < {n - 1}, got {move['after_viewpoint']}")


def read_plan(path: str | os.PathLike) -> Plan:
    """Read a plan file (JSON), validated against the schema.

    Raises
    ------
    PlanFileError
        The file is not JSON or fails the schema (the message names the field's path).
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise PlanFileError(f"{path}: cannot read the plan file: {exc}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(f"{path}: line {exc.lineno}: not valid JSON: {exc.msg}") from None
    return Plan.from_json_dict(d, source=str(path))
