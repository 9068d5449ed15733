"""The faces of a part planned in worker processes: the plans of one process, on several cores.

A face's plan depends only on the face, the sensor, the options, the reach
sphere and the scene (:func:`scanplan.planning.surface.plan_face`), so the faces
of a part can be planned side by side. Each worker process receives the part as
read and makes the scene from it once (:func:`scanplan.planning.part.part_scene`,
deterministic: the same turned faces and the same tessellation as the calling
process), then plans the faces it is handed. Faces are handed out largest first,
so that the long ones start early, and the results are put back in the order of
the chosen faces: the plan is the same, byte for byte, whatever the number of
workers.

Workers are started by the ``spawn`` method (a fresh interpreter, which neither
Embree's nor the linear algebra libraries' threads survive a ``fork`` into). As
with any ``spawn`` pool, a script that plans with several workers must do so
under ``if __name__ == "__main__":``.
"""

from __future__ import annotations

import multiprocessing
import os
import sys
from collections.abc import Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool

from scanplan.errors import GeometryError, PlanningError

__all__ = ["plan_one_face", "worker_count", "plan_in_workers"]

#: The worker's planning context, set once per process by :func:`_start_worker`.
_CONTEXT: dict = {}


def plan_one_face(placed, fid: int, sensor, options, reach, cache, scene):
    """The plan of face ``fid``, or the reason it could not be planned (a string).

    Planning errors that belong to the face (:class:`PlanningError`,
    :class:`GeometryError`) are returned as their message, so that the part's
    other faces are still planned; any other exception propagates.
    """
    from scanplan.planning.surface import plan_face

    try:
        return plan_face(placed.face(fid), sensor, options, reach=reach, nlp_cache=cache, scene=scene)
    except (PlanningError, GeometryError) as exc:
        return str(exc)


def worker_count(jobs: int, tasks: int) -> int:
    """Worker processes for ``tasks`` faces: ``jobs``, or every usable core when 0, at most one per face.

    Raises
    ------
    PlanningError
        ``jobs`` negative or not an integer.
    """
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 0:
        raise PlanningError(f"jobs: expected a whole number of worker processes >= 0 (0: one per core), got {jobs!r}")
    if jobs == 0:
        jobs = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    return max(1, min(jobs, tasks))


def _check_main() -> None:
    """A spawned worker first imports the calling script: refuse a script that is not a file (``python - < x.py``).

    Raises
    ------
    PlanningError
    """
    main = sys.modules.get("__main__")
    if getattr(getattr(main, "__spec__", None), "name", None) is not None:
        return  # run as a module (python -m): imported by name
    path = getattr(main, "__file__", None)
    if path is not None and not os.path.isfile(path):
        raise PlanningError(
            f"jobs: worker processes start by importing the calling script, and {path!r} is not a file; "
            "run the script from a file (under if __name__ == '__main__':) or plan with jobs=1"
        )


def _start_worker(part, sensor, options, reach, scene_objects, scene_name) -> None:
    """Worker initializer: the part as planned, its scene and a viewpoint program, once per process."""
    from scanplan.planning.part import part_scene
    from scanplan.planning.surface import _NLPCache

    placed, scene, _ = part_scene(part, options, scene_objects, scene_name)
    _CONTEXT.update(placed=placed, sensor=sensor, options=options, reach=reach, scene=scene,
                    cache=_NLPCache(sensor, options))


def _plan_in_worker(fid: int):
    c = _CONTEXT
    return plan_one_face(c["placed"], fid, c["sensor"], c["options"], c["reach"], c["cache"], c["scene"])


def plan_in_workers(
    part,
    sensor,
    options,
    chosen: Sequence[int],
    reach,
    scene_objects: Sequence,
    scene_name: str,
    workers: int,
) -> Iterator[tuple[int, object]]:
    """Plan the chosen faces in ``workers`` processes; yields ``(index in chosen, outcome)`` as faces finish.

    ``outcome`` is what :func:`plan_one_face` returns. ``part`` is the part as
    read (before its faces are turned outward): each worker makes the part as
    planned and its scene from it, as :func:`scanplan.planning.part.plan_faces`
    does.

    Raises
    ------
    PlanningError
        A worker process died (killed, or out of memory).
    """
    _check_main()
    areas = [part.face(fid).area_mm2 for fid in chosen]
    order = sorted(range(len(chosen)), key=lambda k: (-areas[k], k))
    pool = ProcessPoolExecutor(
        max_workers=workers, mp_context=multiprocessing.get_context("spawn"),
        initializer=_start_worker, initargs=(part, sensor, options, reach, tuple(scene_objects), scene_name),
    )
    try:
        pending = {pool.submit(_plan_in_worker, chosen[k]): k for k in order}
        while pending:
            done, _ = wait(pending, return_when=FIRST_COMPLETED)
            for future in sorted(done, key=pending.get):
                yield pending.pop(future), future.result()
    except BrokenProcessPool:
        raise PlanningError(
            f"{part.path or 'part'}: a planning worker process stopped (killed, out of memory, or it could not start: "
            "a script that plans with several workers must do so under if __name__ == '__main__':); "
            "plan with fewer workers or jobs=1"
        ) from None
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
