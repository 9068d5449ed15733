"""scanplan: CAD-based laser range sensor placement.

Plans where a laser range sensor must stand to digitize a part completely and as
accurately as the sensor allows, from its IGES model.
"""

from __future__ import annotations

from scanplan.errors import (
    GeometryError,
    IgesError,
    MissingDependency,
    PlanFileError,
    PlanningError,
    ScanplanError,
    SensorError,
    SolverError,
)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "load_part",
    "Part",
    "Face",
    "Sensor",
    "load_sensor",
    "PlanOptions",
    "plan_part",
    "naive_plan",
    "read_plan",
    "simulate_plan",
    "evaluate",
    "order_plan",
    "compare",
    "register",
    "ScanplanError",
    "IgesError",
    "GeometryError",
    "SensorError",
    "PlanningError",
    "SolverError",
    "PlanFileError",
    "MissingDependency",
]


def load_part(path, **kwargs):
    """Read an IGES file into a Part; see :func:`scanplan.cad.part.load_part`."""
    from scanplan.cad.part import load_part as _load_part

    return _load_part(path, **kwargs)


_LAZY = {
    "Part": "scanplan.cad.part",
    "Face": "scanplan.cad.part",
    "Sensor": "scanplan.sensor",
    "load_sensor": "scanplan.sensor",
    "PlanOptions": "scanplan.planning.options",
    "plan_part": "scanplan.planning.part",
    "naive_plan": "scanplan.planning.baseline",
    "read_plan": "scanplan.plan",
    "simulate_plan": "scanplan.simulation",
    "evaluate": "scanplan.evaluation",
    "order_plan": "scanplan.ordering",
    "compare": "scanplan.comparison",
    "register": "scanplan.registration",
}


def __getattr__(name: str):
    # the public API is imported on first use, which keeps `import scanplan` fast
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'scanplan' has no attribute {name!r}")
    from importlib import import_module

    return getattr(import_module(module), name)
