"""Options of the planner: a frozen dataclass with units in its field names."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from scanplan.errors import PlanningError

__all__ = ["PlanOptions"]


@dataclass(frozen=True)
class PlanOptions:
    """How a plan is made.

    Parameters
    ----------
    accuracy_sigma_mm : float, optional
        The specified accuracy: every point should be measured with a modelled
        sigma at most this; ``None`` asks only for coverage.
    bitmap_spacing_mm : float, optional
        Cell size of a face's bitmap (the dense sample for sweep direction and
        accuracy); ``None`` picks ``clip(sqrt(area / 4000), 0.5, 4)`` per face.
    spacing_mm : float, optional
        Distance ``b`` between viewpoints along a trajectory; ``None`` uses
        ``profiles_per_viewpoint * scan_speed / profile_rate`` of the sensor.
    profiles_per_viewpoint : int
        Laser lines scanned from one viewpoint when ``spacing_mm`` is not given.
    n_targets : int
        Targets per laser line in the viewpoint program.
    max_passes : int
        Most parallel trajectories per face region.
    max_cone_deg : float
        A face whose normals deviate more than this from their mean is split into
        regions planned on their own.
    n_dirs : int
        Candidate sweep directions (over 180 degrees).
    max_rounds : int
        Refinement rounds (passes, spacing) per region.
    coverage_goal : float
        Share of a region's digitizable area that must meet the specification.
    solver : {"ipopt", "sqpmethod", "fatrop"}
    objective : {"sum", "worst"}
    voxel_mm : float, optional
        Voxel size of the part's voxel model; ``None`` picks 1/64 of the part's
        largest extent, at least 0.5 mm.
    reach : {"sphere", "none"}
        ``"sphere"``: the sensor stays outside the sphere holding the part's voxel
        model (the paper's reachability); ``"none"``: no reach constraint.
    max_extent_ratio : float
        A part whose diagonal exceeds this many times the sensor's far field is
        refused (most often a units mistake) unless ``allow_large``.
    allow_large : bool
    occlusion : bool
        Plan among obstacles: the part itself and the objects of the plan's scene
        hide surfaces and stop the sensor head (:mod:`scanplan.planning.occlusion`).
        ``False`` plans as if every sight line were free and the head could pass
        through the part.
    cut_rounds : int
        Rounds of occlusion cuts per station before the tilt fallback.
    clearance_mm : float, mm
        Clearance the occlusion cuts ask of sight lines and of the head.
    gap_rounds : int
        Among obstacles: rounds of extra stations, one on each patch of cells the
        passes leave failing (a station's line through the patch), after the passes.
    gap_stations : int
        Most extra stations per round and region, on the largest patches.
    orient_faces : bool
        Turn faces whose normals point into the material where the file does not
        say which side is outside (:func:`scanplan.visibility.orientation.orient_outward`).
    polish_rounds : int
        Rounds of polishing stations per region (:mod:`scanplan.planning.surface`,
        step 7) on the patches of cells measured more than ``polish_slack`` above
        their accuracy floor, round ``j`` cutting each patch in ``2^j`` pieces
        along the laser line; 0 for none.
    polish_slack : float
        Share above the floor's sigma that a cell may keep without polishing.
    """

    accuracy_sigma_mm: float | None = None
    bitmap_spacing_mm: float | None = None
    spacing_mm: float | None = None
    profiles_per_viewpoint: int = 128
    n_targets: int = 12
    max_passes: int = 10
    max_cone_deg: float = 45.0
    n_dirs: int = 18
    max_rounds: int = 8
    coverage_goal: float = 0.99
    solver: str = "ipopt"
    objective: str = "sum"
    voxel_mm: float | None = None
    reach: str = "sphere"
    max_extent_ratio: float = 50.0
    allow_large: bool = False
    occlusion: bool = True
    cut_rounds: int = 6
    clearance_mm: float = 1.0
    gap_rounds: int = 3
    gap_stations: int = 8
    orient_faces: bool = True
    polish_rounds: int = 3
    polish_slack: float = 0.05

    def __post_init__(self) -> None:
        def positive(name: str, allow_none: bool = False) -> None:
            value = getattr(self, name)
            if value is None and allow_none:
                return
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
                raise PlanningError(f"PlanOptions.{name}: expected a number > 0, got {value!r}")

        for name in ("accuracy_sigma_mm", "bitmap_spacing_mm", "spacing_mm", "voxel_mm"):
            positive(name, allow_none=True)
        positive("max_cone_deg")
        positive("clearance_mm")
        positive("polish_slack")
        for name in ("allow_large", "occlusion", "orient_faces"):
            if not isinstance(getattr(self, name), bool):
                raise PlanningError(f"PlanOptions.{name}: expected True or False, got {getattr(self, name)!r}")
        for name in ("cut_rounds", "gap_rounds", "gap_stations", "polish_rounds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise PlanningError(f"PlanOptions.{name}: expected an integer >= 0, got {value!r}")
        positive("max_extent_ratio")
        for name in ("profiles_per_viewpoint", "n_targets", "max_passes", "n_dirs", "max_rounds"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise PlanningError(f"PlanOptions.{name}: expected an integer >= 1, got {value!r}")
        if self.n_targets < 2:
            raise PlanningError(f"PlanOptions.n_targets: expected at least 2, got {self.n_targets}")
        if not 0 < self.coverage_goal <= 1:
            raise PlanningError(f"PlanOptions.coverage_goal: expected a share in (0, 1], got {self.coverage_goal!r}")
        if self.solver not in ("ipopt", "sqpmethod", "fatrop"):
            raise PlanningError(f"PlanOptions.solver: expected ipopt, sqpmethod or fatrop, got {self.solver!r}")
        if self.objective not in ("sum", "worst"):
            raise PlanningError(f"PlanOptions.objective: expected 'sum' or 'worst', got {self.objective!r}")
        if self.reach not in ("sphere", "none"):
            raise PlanningError(f"PlanOptions.reach: expected 'sphere' or 'none', got {self.reach!r}")

    def to_dict(self) -> dict:
        return asdict(self)
