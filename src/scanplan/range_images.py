"""Range images of a simulated scan: one image per trajectory, rows the profiles, columns the rays.

Written as a grey PNG for looking (near is bright) and an NPZ with the ranges,
faces and viewpoints for data (:func:`write_range_images`).
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from dataclasses import dataclass

import numpy as np

from scanplan.errors import ScanplanError
from scanplan.files import write_atomic
from scanplan.simulation import ScanSimulation

__all__ = ["RangeImage", "range_images", "write_range_images"]


@dataclass(frozen=True, eq=False)
class RangeImage:
    """The range image of one trajectory: one row per profile, one column per ray.

    Attributes
    ----------
    trajectory_id : int
    range_mm : (rows, n_rays) float, mm
        Measured (noisy) range along each beam; NaN where nothing was measured.
    face_id : (rows, n_rays) int
        Face of each measured point; -1 where none.
    viewpoint : (rows,) int
        Viewpoint of each row.
    """

    trajectory_id: int
    range_mm: np.ndarray
    face_id: np.ndarray
    viewpoint: np.ndarray



def range_images(sim: ScanSimulation) -> dict[int, RangeImage]:
    """Range images of a simulation, one per trajectory.

    Rows are the trajectory's profiles in viewpoint order, then along each move;
    columns are the rays of the fan.

    Returns
    -------
    dict of int to RangeImage
    """
    images: dict[int, RangeImage] = {}
    beam_range = sim.d_mm + sim.noise_mm
    for tid in np.unique(sim.viewpoint_trajectory):
        members = np.flatnonzero(sim.viewpoint_trajectory == tid)
        rows_of_vp = np.zeros(sim.viewpoint_trajectory.size, dtype=np.int64)
        sizes = sim.viewpoint_profiles[members]
        rows_of_vp[members] = np.cumsum(sizes) - sizes
        rows = int(sizes.sum())
        rng = np.full((rows, sim.n_rays), np.nan)
        fids = np.full((rows, sim.n_rays), -1, dtype=np.int64)
        mine = np.flatnonzero(sim.cloud.trajectory_id == tid)
        r = rows_of_vp[sim.viewpoint[mine]] + sim.profile[mine]
        rng[r, sim.ray[mine]] = beam_range[mine]
        fids[r, sim.ray[mine]] = sim.cloud.face_id[mine]
        images[int(tid)] = RangeImage(int(tid), rng, fids, np.repeat(members, sizes))
    return images


def _png_gray(path: str, image: np.ndarray) -> None:
    """Write an 8-bit greyscale PNG (no filter, zlib-compressed; PNG specification, ISO/IEC 15948)."""
    height, width = image.shape
    raw = np.concatenate([np.zeros((height, 1), np.uint8), image.astype(np.uint8)], axis=1).tobytes()

    def chunk(tag: bytes, body: bytes) -> bytes:
        return struct.pack(">I", len(body)) + tag + body + struct.pack(">I", zlib.crc32(tag + body) & 0xFFFFFFFF)

    data = (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 8, 0, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 6)) + chunk(b"IEND", b""))
    write_atomic(path, data)


def write_range_images(sim: ScanSimulation, folder: str | os.PathLike, stem: str = "range") -> list[str]:
    """Write each trajectory's range image as ``<stem>_traj<id>.png`` and ``.npz``.

    The PNG maps the trajectory's range span to grey levels 255 (near) to 1
    (far), 0 where nothing was measured; the NPZ holds ``range_mm``,
    ``face_id`` and ``viewpoint`` (see :class:`RangeImage`).

    Returns
    -------
    list of str
        The files written.
    """
    folder = os.fspath(folder)
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError as err:
        raise ScanplanError(f"write_range_images: cannot create {folder}: {err.strerror}") from None
    written = []
    for tid, img in range_images(sim).items():
        base = os.path.join(folder, f"{stem}_traj{tid}")
        npz = io.BytesIO()
        np.savez_compressed(npz, range_mm=img.range_mm, face_id=img.face_id, viewpoint=img.viewpoint)
        write_atomic(base + ".npz", npz.getbuffer())
        valid = np.isfinite(img.range_mm)
        grey = np.zeros(img.range_mm.shape, dtype=np.uint8)
        if valid.any():
            lo, hi = np.nanmin(img.range_mm), np.nanmax(img.range_mm)
            scale = (img.range_mm[valid] - lo) / (hi - lo) if hi > lo else np.zeros(np.count_nonzero(valid))
            grey[valid] = np.round(255 - 254 * scale).astype(np.uint8)
        _png_gray(base + ".png", grey)
        written += [base + ".png", base + ".npz"]
    return written
