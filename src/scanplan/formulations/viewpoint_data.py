"""Data the viewpoint program takes and returns; no program here.

The program itself is :class:`scanplan.formulations.viewpoint_nlp.ViewpointNLP`
(``formulations/viewpoint_nlp.md``; equation and section numbers below refer
to it). Here are what it takes besides the sensor and the targets, the reach
of the machine (:class:`Reach`, equations 18 and 19) and the cutting
constraints (:class:`Cut` and its kinds :class:`HalfSpaceCut` and
:class:`PointClearanceCut`, section 7, equations 20 and 21, whose expressions
are written over components so that they evaluate on CasADi symbols and on
floats alike), and what it returns (:class:`Solution`, section 9). Their
mathematics, gathered: ``formulations/viewpoint_data.md``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from scanplan.errors import PlanningError
from scanplan.frames import viewpoint_frames

__all__ = [
    "Reach",
    "Cut",
    "HalfSpaceCut",
    "PointClearanceCut",
    "Solution",
    "STATUSES",
    "VIOLATION_NAMES",
]

STATUSES = ("optimal", "infeasible", "iteration_limit", "solver_error")
VIOLATION_NAMES = (
    "standoff", "incidence_alpha", "incidence_beta", "fov", "plane", "reach", "workspace", "cuts",
)


def _vec3(name: str, value: Any, *, finite: bool = False, unit: bool = False) -> np.ndarray:
    """A read-only (3,) array, checked: no NaN, optionally finite, optionally normalised."""
    arr = np.array(value, dtype=float)
    if arr.shape != (3,) or np.any(np.isnan(arr)) or ((finite or unit) and not np.all(np.isfinite(arr))):
        raise PlanningError(f"{name}: expected 3 {'finite ' if finite or unit else ''}numbers, got {value!r}")
    if unit:
        norm = float(np.linalg.norm(arr))
        if norm <= 0:
            raise PlanningError(f"{name}: expected a non-zero vector, got {value!r}")
        arr = arr / norm
    arr.setflags(write=False)
    return arr


def _positive(name: str, value: Any, *, zero: bool = False) -> float:
    x = float(value)
    if not (math.isfinite(x) and (x >= 0 if zero else x > 0)):
        raise PlanningError(f"{name}: expected a finite value {'>=' if zero else '>'} 0, got {value!r}")
    return x


# ----------------------------------------------------------------------------- reach


@dataclass(frozen=True, eq=False)
class Reach:
    """Where the sensor may be: outside a sphere around the part, inside a box (equations 18, 19).

    Parameters
    ----------
    center_mm : (3,) float, mm
        Centre of the sphere that holds the part.
    radius_mm : float, mm
        Its radius; 0 (default) imposes nothing.
    box_min_mm, box_max_mm : (3,) float, mm
        The machine's workspace box for the projection centre; unbounded by default.
    """

    center_mm: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius_mm: float = 0.0
    box_min_mm: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))
    box_max_mm: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))

    def __post_init__(self) -> None:
        lo, hi = _vec3("Reach.box_min_mm", self.box_min_mm), _vec3("Reach.box_max_mm", self.box_max_mm)
        if np.any(lo > hi):
            raise PlanningError(f"Reach: expected box_min_mm <= box_max_mm, got {lo} and {hi}")
        object.__setattr__(self, "center_mm", _vec3("Reach.center_mm", self.center_mm, finite=True))
        object.__setattr__(self, "radius_mm", _positive("Reach.radius_mm", self.radius_mm, zero=True))
        object.__setattr__(self, "box_min_mm", lo)
        object.__setattr__(self, "box_max_mm", hi)

    def violations(self, position: np.ndarray) -> tuple[float, float]:
        """``(reach, workspace)`` violations of a position, mm (0 when satisfied)."""
        reach = max(self.radius_mm - float(np.linalg.norm(position - self.center_mm)), 0.0)
        work = float(np.max(np.concatenate([self.box_min_mm - position, position - self.box_max_mm, [0.0]])))
        return reach, work


# ----------------------------------------------------------------------------- cuts


def _dot(u, v):
    return u[0] * v[0] + u[1] * v[1] + u[2] * v[2]


def _cross(u, v):
    return (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])


@runtime_checkable
class Cut(Protocol):
    """A cutting constraint ``g(c, R; params) >= 0`` of the pose (section 7).

    Implementations are small frozen classes. ``kind`` names the slot family
    (all cuts of a kind share the expression); ``n_params`` and
    :meth:`neutral_params` describe a slot's data, :meth:`params` this cut's data.
    :meth:`constraint` is written over components and evaluates both on
    CasADi symbols (inside the program) and on floats.
    """

    kind: ClassVar[str]
    n_params: ClassVar[int]

    def params(self, targets: np.ndarray) -> np.ndarray:
        """This cut's slot data, ``(n_params,)`` float; ``targets`` are the (n, 3) targets, mm."""
        ...

    @staticmethod
    def neutral_params(scale_mm: float) -> np.ndarray:
        """Slot data that satisfy the constraint for every pose."""
        ...

    @staticmethod
    def constraint(center, frame, params, scale_mm: float):
        """The scaled constraint value, >= 0 when satisfied; center (3 components, mm),
        frame ``(t, s, b)`` (3 vectors of 3 components), params indexable."""
        ...

    def violation_mm(self, center: np.ndarray, frame: np.ndarray, targets: np.ndarray) -> float:
        """How far the pose is from satisfying the cut, mm (0 when satisfied)."""
        ...


@dataclass(frozen=True, eq=False)
class HalfSpaceCut:
    """Keep the projection centre in the half-space ``h.c >= offset`` (equation 20).

    Parameters
    ----------
    normal : (3,) float
        ``h``; normalised here (any length > 0).
    offset_mm : float, mm
    """

    normal: np.ndarray
    offset_mm: float

    kind: ClassVar[str] = "halfspace"
    n_params: ClassVar[int] = 4

    def __post_init__(self) -> None:
        object.__setattr__(self, "normal", _vec3("HalfSpaceCut.normal", self.normal, unit=True))
        offset = float(self.offset_mm)
        if not math.isfinite(offset):
            raise PlanningError(f"HalfSpaceCut.offset_mm: expected a finite value, got {self.offset_mm!r}")
        object.__setattr__(self, "offset_mm", offset)

    def params(self, targets: np.ndarray) -> np.ndarray:
        return np.array([*self.normal, self.offset_mm])

    @staticmethod
    def neutral_params(scale_mm: float) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, -scale_mm])

    @staticmethod
    def constraint(center, frame, params, scale_mm: float):
        return (params[0] * center[0] + params[1] * center[1] + params[2] * center[2] - params[3]) / scale_mm

    def violation_mm(self, center: np.ndarray, frame: np.ndarray, targets: np.ndarray) -> float:
        return max(self.offset_mm - float(np.dot(self.normal, center)), 0.0)


@dataclass(frozen=True, eq=False)
class PointClearanceCut:
    """Keep the sight line to a target at least ``margin_mm`` from a witness point (equation 21).

    Parameters
    ----------
    witness : (3,) float, mm
        A point of an occluder.
    target_index : int
        Which of the program's targets the sight line goes to.
    margin_mm : float, mm, > 0
    side : (3,) float, optional
        The direction in which the sight line must pass the witness (normalised
        here), equation 21b. Without it the cut is the squared distance to the
        line (21a), whose gradient vanishes when the witness lies on the line:
        give a side whenever the witness may lie on the current sight line.
    """

    witness: np.ndarray
    target_index: int
    margin_mm: float
    side: np.ndarray | None = None

    kind: ClassVar[str] = "clearance"
    n_params: ClassVar[int] = 11

    def __post_init__(self) -> None:
        object.__setattr__(self, "witness", _vec3("PointClearanceCut.witness", self.witness, finite=True))
        if isinstance(self.target_index, bool) or not isinstance(self.target_index, (int, np.integer)):
            raise PlanningError(f"PointClearanceCut.target_index: expected an integer, got {self.target_index!r}")
        object.__setattr__(self, "target_index", int(self.target_index))
        object.__setattr__(self, "margin_mm", _positive("PointClearanceCut.margin_mm", self.margin_mm))
        if self.side is not None:
            object.__setattr__(self, "side", _vec3("PointClearanceCut.side", self.side, unit=True))

    def _target(self, targets: np.ndarray) -> np.ndarray:
        if not -targets.shape[0] <= self.target_index < targets.shape[0]:
            raise PlanningError(
                f"PointClearanceCut.target_index: expected an index below {targets.shape[0]}, "
                f"got {self.target_index}"
            )
        return targets[self.target_index]

    def params(self, targets: np.ndarray) -> np.ndarray:
        # witness (3), target (3), side (3), margin^2 or margin, mode (0: squared, 1: sided)
        if self.side is None:
            return np.array([*self.witness, *self._target(targets), 0.0, 0.0, 0.0, self.margin_mm**2, 0.0])
        return np.array([*self.witness, *self._target(targets), *self.side, self.margin_mm, 1.0])

    @staticmethod
    def neutral_params(scale_mm: float) -> np.ndarray:
        return np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -(scale_mm**2), 0.0])

    @staticmethod
    def constraint(center, frame, params, scale_mm: float):
        wc = (params[0] - center[0], params[1] - center[1], params[2] - center[2])
        qc = (params[3] - center[0], params[4] - center[1], params[5] - center[2])
        cross = _cross(wc, qc)
        qq = _dot(qc, qc)
        # (21a), divided by 2 m L^3 so that near the boundary it reads (distance - m) / L
        m_abs = (params[9] * params[9]) ** 0.25
        squared = (_dot(cross, cross) - params[9] * qq) / (2.0 * m_abs * scale_mm**3)
        lam = _dot(wc, qc) / (qq + 1e-9 * scale_mm**2)  # guarded: a neutral slot has q = 0
        # closest point of the line to the witness, minus the witness: lam qc - wc
        gap = tuple(lam * qc[i] - wc[i] for i in range(3))
        sided = (params[6] * gap[0] + params[7] * gap[1] + params[8] * gap[2] - params[9]) / scale_mm  # (21b)
        mode = params[10]
        return mode * sided + (1.0 - mode) * squared

    def violation_mm(self, center: np.ndarray, frame: np.ndarray, targets: np.ndarray) -> float:
        q = self._target(targets)
        line = q - center
        if self.side is None:
            dist = float(np.linalg.norm(np.cross(self.witness - center, line)) / np.linalg.norm(line))
        else:
            lam = float(np.dot(self.witness - center, line) / np.dot(line, line))
            dist = float(np.dot(self.side, center + lam * line - self.witness))
        return max(self.margin_mm - dist, 0.0)


# ----------------------------------------------------------------------------- solution


@dataclass(frozen=True, eq=False)
class Solution:
    """The result of one viewpoint solve.

    Attributes
    ----------
    status : str
        One of ``"optimal"``, ``"infeasible"``, ``"iteration_limit"``, ``"solver_error"``.
    pose : (7,) float
        ``x, y, z`` (mm), ``phi, theta, psi, gamma`` (degrees, z-y-z).
    objective : float, mm^2
        ``sum_k V_k`` or ``max_k V_k`` (equations 12, 13) at ``pose``, with the
        program's smoothing.
    d_mm, alpha_deg, beta_deg, sigma_mm, sweep_deg, offset_mm : (n,) float
        Per target, measured again with :func:`scanplan.sensor.measure`.
    violations : mapping str -> float
        Named maximum violations in mm or degrees (section 9), 0 when satisfied.
    iterations : int
    solve_time_s : float, s
        Wall time of the solver call (the build excluded).
    solver : str
    return_status : str
        The backend's own status text.
    """

    status: str
    pose: np.ndarray
    objective: float
    d_mm: np.ndarray
    alpha_deg: np.ndarray
    beta_deg: np.ndarray
    sigma_mm: np.ndarray
    sweep_deg: np.ndarray
    offset_mm: np.ndarray
    violations: Mapping[str, float]
    iterations: int
    solve_time_s: float
    solver: str
    return_status: str

    @property
    def optimal(self) -> bool:
        return self.status == "optimal"

    @property
    def position_mm(self) -> np.ndarray:
        """(3,) float, mm."""
        return self.pose[:3]

    @cached_property
    def frame(self) -> np.ndarray:
        """(3, 3) float: columns travel, sweep, boresight."""
        return viewpoint_frames(self.pose[None, :])[0]

    @property
    def max_violation(self) -> float:
        return max(self.violations.values())

    @property
    def worst_violation(self) -> str:
        """Name of the largest violation."""
        return max(self.violations, key=self.violations.get)
