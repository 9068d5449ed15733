"""Regenerate the two designed test parts, ``freeform_hood.igs`` and ``pocket_rib.igs``.

Usage::

    python data/parts/make_parts.py [output_folder]

The output folder defaults to the folder of this script.  Both parts are closed
solids written as trimmed NURBS faces (entities 128/126/142/144) whose ``S_u x S_v``
points out of the material; the files are byte-for-byte reproducible.

``pocket_rib.igs``
    A 160 x 120 x 40 mm block (corner at the origin) with a 60 x 40 x 35 mm deep
    pocket in its top face (x 20-80, y 40-80, floor at z = 5) and a rib 6 mm thick,
    80 mm long and 50 mm tall standing on the top face (x 95-101, y 20-100,
    z 40-90), 15 mm beside the pocket's rim at x = 80: the rib shadows the strip
    of top face between them and the pocket for oblique views.  16 plane faces;
    the top face is trimmed by its outline with two holes (pocket opening, rib
    foot).  Area 76 400 mm^2, volume 708 000 mm^3.

``freeform_hood.igs``
    A hood-like solid over 200 x 150 mm: a doubly curved bicubic rational top
    surface rising from z = 30 at the front-left corner to z = 105 at the back-right
    (tilted 16.7 degrees along y and 8.5 along x) with a 14 mm crown, so that its
    normals lie 6 to 36 degrees from the vertical; trimmed by a semicircular
    cut-out of radius 30 in its right edge and a circular hole of radius 18;
    vertical ruled walls down to the plane z = 0 along every boundary piece (13
    faces in all), and a flat bottom.  The walls' top edges are the exact images of the
    trim curves on the top surface (:func:`scanplan.geometry.composition.curve_on_surface`),
    so the faces close up exactly.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from scanplan.cad.writer import TrimmedFace, write_iges
from scanplan.errors import GeometryError
from scanplan.geometry.composition import curve_on_surface
from scanplan.geometry.nurbs import NurbsCurve, NurbsSurface
from scanplan.geometry.refine import elevate_degree, reverse_curve

TIMESTAMP = "20240601.120000"
AUTHOR = "scanplan developers"


# ---------------------------------------------------------------------------
# Building blocks
# ---------------------------------------------------------------------------


def plane_patch(origin, edge_u, edge_v) -> NurbsSurface:
    """A degree-1 parallelogram ``S(u, v) = origin + u e_u + v e_v``.

    Parameters
    ----------
    origin, edge_u, edge_v : (3,) float, mm
        Corner and the two edges; ``u`` runs over ``[0, |edge_u|]`` and ``v`` over
        ``[0, |edge_v|]`` (parameters in mm), ``S_u x S_v`` is along
        ``edge_u x edge_v``.
    """
    o, eu, ev = (np.asarray(a, dtype=float) for a in (origin, edge_u, edge_v))
    lu, lv = float(np.linalg.norm(eu)), float(np.linalg.norm(ev))
    ctrl = np.array([[o, o + ev], [o + eu, o + eu + ev]])
    return NurbsSurface(1, 1, [0.0, 0.0, lu, lu], [0.0, 0.0, lv, lv], ctrl, np.ones((2, 2)))


def line(a, b) -> NurbsCurve:
    """The segment from ``a`` to ``b`` as a degree-1 curve over ``[0, |b - a|]``."""
    pts = np.array([a, b], dtype=float)
    length = float(np.linalg.norm(pts[1] - pts[0]))
    return NurbsCurve(1, [0.0, 0.0, length, length], pts, np.ones(2))


def arc(center, radius: float, start_deg: float, end_deg: float) -> NurbsCurve:
    """A circular arc in the plane as a rational quadratic (The NURBS Book, A7.1).

    Split into equal pieces of at most 90 degrees with double interior knots; the
    parameter is the arc length (mm in the plane).  ``end_deg < start_deg`` runs
    clockwise.
    """
    c = np.asarray(center, dtype=float)
    sweep = np.radians(end_deg - start_deg)
    n = int(np.ceil(abs(sweep) / (0.5 * np.pi) - 1e-12))
    half = 0.5 * sweep / n
    angles = np.radians(start_deg) + np.arange(2 * n + 1) * half
    radii = np.where(np.arange(2 * n + 1) % 2 == 1, radius / np.cos(half), radius)
    ctrl = c + radii[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
    weights = np.where(np.arange(2 * n + 1) % 2 == 1, np.cos(half), 1.0)
    length = abs(sweep) * radius
    inner = np.repeat(np.arange(1, n) * (length / n), 2)
    knots = np.concatenate([[0.0] * 3, inner, [length] * 3])
    return NurbsCurve(2, knots, ctrl, weights)


def join_curves(pieces: list[NurbsCurve]) -> NurbsCurve:
    """Clamped curves joined end to end into one, at their highest degree.

    Lower-degree pieces are degree-elevated (The NURBS Book, section 5.5); each
    piece's parameter range follows the previous one, its homogeneous control
    points are scaled so that the weights agree at the joint, and the joints get
    knots of multiplicity ``p`` (continuity C0).
    """
    degree = max(c.degree for c in pieces)
    pieces = [elevate_degree(c, degree - c.degree) for c in pieces]
    knots = [np.full(degree + 1, pieces[0].knots[0])]
    ctrl = [pieces[0].control_points]
    weights = [pieces[0].weights]
    offset = 0.0
    for k, c in enumerate(pieces):
        t0, t1 = c.domain
        if not (np.all(c.knots[: degree + 1] == t0) and np.all(c.knots[-degree - 1 :] == t1)):
            raise GeometryError(f"join_curves: piece {k} is not clamped")
        interior = c.knots[degree + 1 : -degree - 1] - t0 + offset
        offset += t1 - t0
        knots += [interior, np.full(degree if k < len(pieces) - 1 else degree + 1, offset)]
        if k == 0:
            continue
        gap = float(np.linalg.norm(c.control_points[0] - ctrl[-1][-1]))
        if gap > 1e-9 * (1.0 + float(np.abs(c.control_points).max())):
            raise GeometryError(f"join_curves: piece {k} starts {gap:.3g} away from the end of piece {k - 1}")
        ctrl.append(c.control_points[1:])
        weights.append(c.weights[1:] * (weights[-1][-1] / c.weights[0]))
    return NurbsCurve(degree, np.concatenate(knots), np.concatenate(ctrl), np.concatenate(weights))


def vertical_wall(top: NurbsCurve, floor_z: float) -> NurbsSurface:
    """The ruled surface from a curve straight down to the plane ``z = floor_z``.

    ``R(t, s) = (1 - s) Pi(C(t)) + s C(t)`` for ``s`` in [0, 1], ``Pi`` the vertical
    projection: the bottom row of the control net is the top row projected, with
    the same weights, so ``R(t, 0) = Pi(C(t))`` and ``R(t, 1) = C(t)`` exactly.
    ``R_t x R_s`` points to the right of the curve seen from above.
    """
    low = top.control_points.copy()
    low[:, 2] = floor_z
    ctrl = np.stack([low, top.control_points], axis=1)
    weights = np.stack([top.weights, top.weights], axis=1)
    return NurbsSurface(top.degree, 1, top.knots, [0.0, 0.0, 1.0, 1.0], ctrl, weights)


def rectangle(u0: float, u1: float, v0: float, v1: float) -> NurbsCurve:
    """The closed rectangle ``[u0, u1] x [v0, v1]`` counter-clockwise, degree 1."""
    pts = np.array([[u0, v0], [u1, v0], [u1, v1], [u0, v1], [u0, v0]], dtype=float)
    params = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    return NurbsCurve(1, np.concatenate([[0.0], params, [params[-1]]]), pts, np.ones(5))


@dataclass(frozen=True)
class Box:
    """An axis-aligned box ``[lo, hi]``, mm."""

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]

    def side(self, axis: int, upper: bool, outward: bool = True) -> NurbsSurface:
        """The plane patch of one side; ``S_u x S_v`` points out of the box when ``outward``.

        For the side normal to ``axis`` (0, 1, 2 for x, y, z) the parameters are the
        two other coordinates, in cyclic order, minus ``lo`` (swapped to flip the
        normal).
        """
        lo, hi = np.array(self.lo, dtype=float), np.array(self.hi, dtype=float)
        b, c = (axis + 1) % 3, (axis + 2) % 3
        origin = lo.copy()
        origin[axis] = hi[axis] if upper else lo[axis]
        eb = np.zeros(3)
        ec = np.zeros(3)
        eb[b] = hi[b] - lo[b]
        ec[c] = hi[c] - lo[c]
        along = upper == outward  # e_b x e_c = +axis
        return plane_patch(origin, eb, ec) if along else plane_patch(origin, ec, eb)


# ---------------------------------------------------------------------------
# pocket_rib
# ---------------------------------------------------------------------------


BLOCK = Box((0.0, 0.0, 0.0), (160.0, 120.0, 40.0))
POCKET = Box((20.0, 40.0, 5.0), (80.0, 80.0, 40.0))
RIB = Box((95.0, 20.0, 40.0), (101.0, 100.0, 90.0))


def pocket_rib_faces() -> list[TrimmedFace]:
    """The 16 faces of the block with a pocket and a rib (see the module docstring)."""
    faces = []
    for axis in range(3):
        for upper in (False, True):
            if axis == 2 and upper:
                top = BLOCK.side(2, True)  # parameters (x, y)
                holes = tuple(
                    reverse_curve(rectangle(box.lo[0], box.hi[0], box.lo[1], box.hi[1])) for box in (POCKET, RIB)
                )
                faces.append(TrimmedFace(top, rectangle(0.0, 160.0, 0.0, 120.0), holes))
            else:
                faces.append(TrimmedFace(BLOCK.side(axis, upper)))
    for axis in range(3):
        for upper in (False, True):
            if not (axis == 2 and upper):
                faces.append(TrimmedFace(POCKET.side(axis, upper, outward=False)))
    for axis in range(3):
        for upper in (False, True):
            if not (axis == 2 and not upper):
                faces.append(TrimmedFace(RIB.side(axis, upper)))
    return faces


# ---------------------------------------------------------------------------
# freeform_hood
# ---------------------------------------------------------------------------

HOOD_SIZE = (200.0, 150.0)
HOOD_FLOOR_Z = 0.0
CUTOUT = ((200.0, 75.0), 30.0)  # centre (u, v) and radius of the semicircular cut-out
HOLE = ((70.0, 75.0), 18.0)  # centre and radius of the circular hole


def hood_surface() -> NurbsSurface:
    """The bicubic rational top surface over ``u`` in [0, 200], ``v`` in [0, 150].

    Control points sit over the Greville abscissae of the knot vectors, so ``x``
    and ``y`` follow ``u`` and ``v`` closely; the heights are a plane tilted by
    0.3 in y and 0.15 in x plus a crown ``18 b_i c_j`` whose weights
    ``1 + 0.6 b_i c_j`` pull the surface further up.  The boundary rows lie in the
    planes x = 0, x = 200, y = 0 and y = 150.
    """
    lu, lv = HOOD_SIZE
    ku = np.array([0, 0, 0, 0, lu / 3, 2 * lu / 3, lu, lu, lu, lu])
    kv = np.array([0, 0, 0, 0, lv / 2, lv, lv, lv, lv])
    gu = np.array([ku[i + 1 : i + 4].mean() for i in range(6)])
    gv = np.array([kv[j + 1 : j + 4].mean() for j in range(5)])
    b = np.array([0.0, 0.5, 1.0, 1.0, 0.5, 0.0])
    c = np.array([0.0, 0.6, 1.0, 0.6, 0.0])
    x, y = np.meshgrid(gu, gv, indexing="ij")
    crown = np.outer(b, c)
    z = 30.0 + 0.15 * x + 0.3 * y + 18.0 * crown
    return NurbsSurface(3, 3, ku, kv, np.stack([x, y, z], axis=2), 1.0 + 0.6 * crown)


def hood_outline() -> tuple[list[NurbsCurve], list[NurbsCurve]]:
    """Pieces of the outer trim loop (counter-clockwise) and of the hole (clockwise), in (u, v)."""
    lu, lv = HOOD_SIZE
    (cu, cv), r = CUTOUT
    outer = [
        line((0.0, 0.0), (lu, 0.0)),
        line((lu, 0.0), (lu, cv - r)),
        arc((cu, cv), r, -90.0, -180.0),
        arc((cu, cv), r, 180.0, 90.0),
        line((lu, cv + r), (lu, lv)),
        line((lu, lv), (0.0, lv)),
        line((0.0, lv), (0.0, 0.0)),
    ]
    (hu, hv), rh = HOLE
    hole = [arc((hu, hv), rh, 360.0 - 90.0 * k, 270.0 - 90.0 * k) for k in range(4)]
    return outer, hole


def _to_floor_parameters(curve: NurbsCurve) -> NurbsCurve:
    """A model-space curve projected onto the floor, in the floor patch's (u, v) = (y, x)."""
    pts = curve.control_points[:, [1, 0]]
    return NurbsCurve(curve.degree, curve.knots, pts, curve.weights)


def freeform_hood_faces() -> list[TrimmedFace]:
    """Top, one wall per boundary piece and the bottom of the hood (13 faces)."""
    top = hood_surface()
    outer, hole = hood_outline()
    faces = [TrimmedFace(top, join_curves(outer), (join_curves(hole),))]
    floor_loops = []
    for pieces in (outer, hole):
        edges = [curve_on_surface(top, piece) for piece in pieces]
        faces += [TrimmedFace(vertical_wall(edge, HOOD_FLOOR_Z)) for edge in edges]
        # (x, y) -> (y, x) mirrors the loop: run it backwards to keep its orientation
        floor_loops.append(reverse_curve(join_curves([_to_floor_parameters(e) for e in edges])))
    lu, lv = HOOD_SIZE
    floor = plane_patch((0.0, 0.0, HOOD_FLOOR_Z), (0.0, lv, 0.0), (lu, 0.0, 0.0))  # S_u x S_v = -z
    faces.append(TrimmedFace(floor, floor_loops[0], (floor_loops[1],)))
    return faces


# ---------------------------------------------------------------------------


def main(folder: str | Path | None = None) -> list[Path]:
    """Write both parts into ``folder`` (default: beside this script); return the paths."""
    out = Path(folder) if folder is not None else Path(__file__).resolve().parent
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for name, faces in (("freeform_hood.igs", freeform_hood_faces()), ("pocket_rib.igs", pocket_rib_faces())):
        path = out / name
        write_iges(path, faces, units="MM", system="scanplan make_parts", author=AUTHOR,
                   organization="scanplan", timestamp=TIMESTAMP)
        written.append(path)
    return written


if __name__ == "__main__":
    for p in main(sys.argv[1] if len(sys.argv) > 1 else None):
        print(p)
