"""Areas, uniform samples and bounding boxes of trimmed faces.

The area of a face is the integral of the area element ``|S_u x S_v|`` over its
trimmed parameter domain (The NURBS Book, the first fundamental form; the
domain is the trim polylines' region). It is computed with Radon's 7-point
degree-5 rule on the uv triangles of a conforming triangulation, each triangle
split into four until the split changes its integral by less than its share of
the requested relative tolerance (adaptive quadrature).

Uniform sampling by true surface area picks a triangle of that final set with
probability proportional to its integral, a uv point uniform in it, and keeps
it with probability ``|S_u x S_v| / J_max`` (rejection), which corrects the
density inside each triangle exactly.
"""

from __future__ import annotations

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsSurface
from scanplan.geometry.trim import TrimmedDomain
from scanplan.geometry.triangulate import _check_positive

__all__ = ["face_area", "sample_face", "face_bbox", "face_hull_box", "area_element"]

# Radon's 7-point rule, exact for polynomials of degree 5 (barycentric points, weights summing to 1)
_S15 = np.sqrt(15.0)
_A1, _B1 = (6.0 - _S15) / 21.0, (9.0 + 2.0 * _S15) / 21.0
_A2, _B2 = (6.0 + _S15) / 21.0, (9.0 - 2.0 * _S15) / 21.0
_RULE_POINTS = np.array(
    [
        [1 / 3, 1 / 3, 1 / 3],
        [_A1, _A1, _B1],
        [_A1, _B1, _A1],
        [_B1, _A1, _A1],
        [_A2, _A2, _B2],
        [_A2, _B2, _A2],
        [_B2, _A2, _A2],
    ]
)
_RULE_WEIGHTS = np.array([9 / 40] + [(155.0 - _S15) / 1200.0] * 3 + [(155.0 + _S15) / 1200.0] * 3)

# corner and edge-midpoint barycentrics, added to the rule points for the J bound
_BOUND_POINTS = np.vstack(
    [_RULE_POINTS, np.eye(3), [[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5]]]
)


def area_element(surface: NurbsSurface, uv: np.ndarray) -> np.ndarray:
    """The area element ``|S_u x S_v|`` at parameter points.

    Parameters
    ----------
    surface : NurbsSurface
    uv : (m, 2) float

    Returns
    -------
    (m,) float, mm^2 per unit parameter area
    """
    from scanplan.geometry.nurbs import surface_derivatives

    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    d = surface_derivatives(surface, uv[:, 0], uv[:, 1], 1)
    return np.linalg.norm(np.cross(d[:, 1, 0], d[:, 0, 1]), axis=1)


def face_area(surface: NurbsSurface, domain: TrimmedDomain, rtol: float = 1e-6) -> float:
    """Area of a trimmed face by adaptive Gauss quadrature of ``|S_u x S_v|``.

    Parameters
    ----------
    surface : NurbsSurface
    domain : TrimmedDomain
    rtol : float
        Relative tolerance on the area (over the domain bounded by the trim
        polylines; their own deviation from the exact trims adds to it).

    Returns
    -------
    float, mm^2
    """
    _check(surface, domain)
    _, integrals = _area_cells(surface, domain, _check_positive(rtol, "rtol"))
    return float(integrals.sum())


def sample_face(
    surface: NurbsSurface, domain: TrimmedDomain, n: int, seed: int | None = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Points uniformly distributed by surface area inside the trims.

    Parameters
    ----------
    surface : NurbsSurface
    domain : TrimmedDomain
    n : int
        Number of samples.
    seed : int or None
        Seed of ``numpy.random.default_rng``; the same seed gives the same points.

    Returns
    -------
    uv : (n, 2) float
    xyz : (n, 3) float, mm
    """
    from scanplan.geometry.nurbs import surface_points

    _check(surface, domain)
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise GeometryError(f"sample_face: n must be a non-negative integer, got {n!r}")
    n = int(n)
    rng = np.random.default_rng(seed)
    cells, integrals = _area_cells(surface, domain, 1e-4)
    if n == 0:
        return np.zeros((0, 2)), np.zeros((0, 3))
    total = integrals.sum()
    if not total > 0:
        raise GeometryError("sample_face: the face has zero area")
    # bound of the area element on every triangle, with a margin
    probe = np.einsum("kj,tjd->tkd", _BOUND_POINTS, cells).reshape(-1, 2)
    j_max = area_element(surface, probe).reshape(cells.shape[0], -1).max(axis=1) * 1.05
    which = rng.choice(cells.shape[0], size=n, p=integrals / total)
    uv = np.zeros((n, 2))
    pending = np.arange(n)
    for _ in range(200):
        if pending.size == 0:
            break
        tri = cells[which[pending]]
        r1 = np.sqrt(rng.random(pending.size))
        r2 = rng.random(pending.size)
        cand = (1.0 - r1)[:, None] * tri[:, 0] + (r1 * (1.0 - r2))[:, None] * tri[:, 1] + (r1 * r2)[:, None] * tri[:, 2]
        accept = rng.random(pending.size) * j_max[which[pending]] <= area_element(surface, cand)
        uv[pending[accept]] = cand[accept]
        pending = pending[~accept]
    if pending.size:
        raise GeometryError(f"sample_face: rejection sampling left {pending.size} samples after 200 rounds")
    return uv, surface_points(surface, uv[:, 0], uv[:, 1])


def face_bbox(surface: NurbsSurface, domain: TrimmedDomain, tolerance_mm: float) -> np.ndarray:
    """Axis-aligned bounding box of the trimmed face (not of its control net).

    The face is tessellated coarsely (chordal tolerance ``max(tolerance_mm,
    1e-3 * control-net diagonal)``), then only the triangles that could reach
    more than ``tolerance_mm / 8`` beyond the box of the vertices (those whose
    chordal deviation exceeds it and whose corner box grown by it pokes out)
    are bisected until none is left. Every point of the face (as
    bounded by the trim polylines, like its area and samples) then lies within
    ``tolerance_mm`` of the vertex box, so the vertex box grown by it holds the
    face; the exact trims may reach ``domain.tolerance_mm`` beyond. The box
    returned is the union of the triangles' corner boxes, each grown by 1.25
    times the triangle's sampled chordal deviation, capped by that bound: the
    exact box for flat faces, never more than ``tolerance_mm`` too large.

    Parameters
    ----------
    surface : NurbsSurface
    domain : TrimmedDomain
    tolerance_mm : float
        Allowed excess of the box over the exact face, mm.

    Returns
    -------
    (6,) float, mm
        ``[xmin, ymin, zmin, xmax, ymax, zmax]``.
    """
    from scanplan.geometry.nurbs import surface_points
    from scanplan.geometry.face_triangulation import chordal_deviation, triangulate_face
    from scanplan.geometry.triangulate import bisect_triangles

    _check(surface, domain)
    tol = _check_positive(tolerance_mm, "tolerance_mm")
    ctrl = surface.control_points.reshape(-1, 3)
    coarse = max(tol, 1e-3 * float(np.linalg.norm(ctrl.max(axis=0) - ctrl.min(axis=0))))
    tri, xyz = triangulate_face(surface, domain, coarse)
    known_keys, known_dev = np.zeros(0, dtype=np.int64), np.zeros(0)
    for _ in range(60):
        corners = xyz[tri.triangles]
        lo, hi = corners.reshape(-1, 3).min(axis=0), corners.reshape(-1, 3).max(axis=0)
        # deviations of triangles unchanged since the last round are reused
        keys = _triangle_keys(tri.triangles)
        pos = np.clip(np.searchsorted(known_keys, keys), 0, max(known_keys.size - 1, 0))
        seen = (known_keys.size > 0) & (known_keys[pos] == keys) if known_keys.size else np.zeros(keys.size, bool)
        dev = np.zeros(keys.size)
        dev[seen] = known_dev[pos[seen]]
        dev[~seen] = chordal_deviation(surface, tri.uv, xyz, tri.triangles[~seen])
        order = np.argsort(keys)
        known_keys, known_dev = keys[order], dev[order]
        # refined to an eighth of the tolerance, so the box is tight as well as safe
        target = 0.125 * tol
        pokes = (corners.min(axis=1) - dev[:, None] < lo - target).any(axis=1)
        pokes |= (corners.max(axis=1) + dev[:, None] > hi + target).any(axis=1)
        bad = pokes & (dev > target)
        if not bad.any():
            # each triangle's corner box grown by 1.25 times its sampled deviation
            # holds its piece of the face; flat faces get their exact box
            grown_lo = np.min(corners.min(axis=1) - 1.25 * dev[:, None], axis=0)
            grown_hi = np.max(corners.max(axis=1) + 1.25 * dev[:, None], axis=0)
            return np.concatenate([np.maximum(grown_lo, lo - tol), np.minimum(grown_hi, hi + tol)])
        n = tri.uv.shape[0]
        tri = bisect_triangles(tri, bad)
        xyz = np.vstack([xyz, surface_points(surface, tri.uv[n:, 0], tri.uv[n:, 1])])
    raise GeometryError(f"face_bbox: the box did not settle to {tol} mm after 60 refinement rounds")


def face_hull_box(surface: NurbsSurface, domain: TrimmedDomain) -> np.ndarray:
    """A box that holds the trimmed face: the control net's box of the sub-patch over the trims' uv bounds.

    A NURBS patch with positive weights lies in the convex hull of its control
    points (The NURBS Book, P4.4), so the box of the control net of the exact
    sub-patch over the outer loop's parameter box (clipped to the surface's
    domain: parameters beyond it evaluate clamped) holds every point of the face.
    Costs one knot insertion per direction; larger than :func:`face_bbox` by
    the control net's bulge.

    Returns
    -------
    (6,) float, mm
        ``[xmin, ymin, zmin, xmax, ymax, zmax]``.
    """
    from scanplan.geometry.refine import extract_surface

    _check(surface, domain)
    du0, du1, dv0, dv1 = surface.domain
    u0, u1, v0, v1 = domain.bounds
    # widened by a little more than the knot snapping of extract_surface may move an end inwards
    mu, mv = 1e-9 * (du1 - du0), 1e-9 * (dv1 - dv0)
    a, b, c, d = max(du0, u0 - mu), min(du1, u1 + mu), max(dv0, v0 - mv), min(dv1, v1 + mv)
    patch = extract_surface(surface, a, b, c, d) if a < b and c < d else surface
    ctrl = patch.control_points.reshape(-1, 3)
    return np.concatenate([ctrl.min(axis=0), ctrl.max(axis=0)])


# ---------------------------------------------------------------- internals


def _area_cells(
    surface: NurbsSurface, domain: TrimmedDomain, rtol: float, max_rounds: int = 40
) -> tuple[np.ndarray, np.ndarray]:
    """Adaptive quadrature: final uv triangles and their integrals of ``|S_u x S_v|``.

    A triangle is final when splitting it into four changes its integral by no
    more than ``rtol / 4`` of its share, ``|I_4 - I_1| <= rtol / 4 * I_4`` (or
    of its uv-area share of the first estimate, when larger); its four
    children are kept (the finer value), so the errors add up to well below
    ``rtol`` of the area. Near a point where the area element vanishes
    (apex, pole) only the few triangles around it keep refining.

    Returns
    -------
    cells : (k, 3, 2) float
    integrals : (k,) float, mm^2
    """
    from scanplan.geometry.face_triangulation import surface_metric
    from scanplan.geometry.triangulate import triangulate_domain

    metric = surface_metric(surface, domain)
    scale = np.maximum(metric.first, 1e-12 * max(float(metric.first.max()), 1e-300))
    u0, u1, v0, v1 = domain.bounds
    box = np.hypot((u1 - u0) * scale[0], (v1 - v0) * scale[1])
    tri = triangulate_domain(domain, box / 12.0, scale=scale)
    active = tri.uv[tri.triangles]
    # the area element is smooth inside knot spans only: cut the triangles there
    for axis, knots in ((0, surface.knots_u), (1, surface.knots_v)):
        lo, hi = (u0, u1) if axis == 0 else (v0, v1)
        for k in np.unique(knots[(knots > lo) & (knots < hi)]):
            active = _cut(active, axis, float(k))
    # slivers left by cuts through a corner carry no area but only rounding noise
    uv_area = _uv_areas(active)
    active = active[uv_area > 1e-12 * uv_area.mean()]
    value = _integrate(surface, active)
    # a triangle's allowance: its own integral, or its uv share of the first
    # estimate when that is larger (near apexes and poles, where the area
    # element vanishes and converges slowly)
    floor = abs(float(value.sum()))
    per_uv_area = floor / max(float(_uv_areas(active).sum()), 1e-300)
    done_cells, done_values = [], []
    for _ in range(max_rounds):
        kids = _subdivide(active)
        kid_values = _integrate(surface, kids)
        fine = kid_values.reshape(-1, 4).sum(axis=1)
        allowance = np.maximum(np.abs(fine), per_uv_area * _uv_areas(active))
        # (plus a floor far below the budget for triangles shrunk to rounding noise)
        final = np.abs(fine - value) <= 0.25 * rtol * allowance + 1e-15 * floor
        keep = np.repeat(final, 4)
        done_cells.append(kids[keep])
        done_values.append(kid_values[keep])
        active, value = kids[~keep], kid_values[~keep]
        if active.shape[0] == 0:
            return np.concatenate(done_cells), np.concatenate(done_values)
        if active.shape[0] > 2_000_000:
            break
    raise GeometryError(
        f"face_area: the area did not converge to rtol={rtol} ({active.shape[0]} triangles still "
        "refining); the surface may be singular inside the trims"
    )


def _integrate(surface: NurbsSurface, cells: np.ndarray) -> np.ndarray:
    """(k,) integrals of ``|S_u x S_v|`` over uv triangles ``cells (k, 3, 2)``."""
    pts = np.einsum("qj,tjd->tqd", _RULE_POINTS, cells).reshape(-1, 2)
    jac = area_element(surface, pts).reshape(cells.shape[0], -1)
    return _uv_areas(cells) * (jac @ _RULE_WEIGHTS)


def _uv_areas(cells: np.ndarray) -> np.ndarray:
    """(k,) parameter-plane areas of uv triangles ``cells (k, 3, 2)``."""
    e1 = cells[:, 1] - cells[:, 0]
    e2 = cells[:, 2] - cells[:, 0]
    return 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])


def _cut(cells: np.ndarray, axis: int, value: float) -> np.ndarray:
    """Split the uv triangles crossing the line ``uv[axis] = value`` into three each.

    The corner alone on its side is rotated to the front; with ``p`` and ``q``
    the crossings on its two edges the pieces are ``(c0, p, q)``, ``(p, c1, c2)``
    and ``(p, c2, q)``.
    """
    side = cells[:, :, axis] > value
    cross = side.any(axis=1) & ~side.all(axis=1)
    cross &= (cells[:, :, axis] < value).any(axis=1)
    if not cross.any():
        return cells
    tri = cells[cross]
    sd = side[cross]
    # the lone corner differs from the other two
    lone = np.where(sd[:, 0] == sd[:, 1], 2, np.where(sd[:, 0] == sd[:, 2], 1, 0))
    order = (lone[:, None] + np.arange(3)[None, :]) % 3
    tri = np.take_along_axis(tri, order[:, :, None], axis=1)
    c0, c1, c2 = tri[:, 0], tri[:, 1], tri[:, 2]

    def crossing(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        t = (value - a[:, axis]) / (b[:, axis] - a[:, axis])
        return a + t[:, None] * (b - a)

    p, q = crossing(c0, c1), crossing(c0, c2)
    pieces = np.concatenate([np.stack([c0, p, q], 1), np.stack([p, c1, c2], 1), np.stack([p, c2, q], 1)])
    return np.concatenate([cells[~cross], pieces])


def _subdivide(cells: np.ndarray) -> np.ndarray:
    """Split uv triangles into four at their edge midpoints, (k, 3, 2) -> (4k, 3, 2)."""
    a, b, c = cells[:, 0], cells[:, 1], cells[:, 2]
    ab, bc, ca = 0.5 * (a + b), 0.5 * (b + c), 0.5 * (c + a)
    kids = np.stack(
        [np.stack([a, ab, ca], 1), np.stack([ab, b, bc], 1), np.stack([ca, bc, c], 1), np.stack([ab, bc, ca], 1)],
        axis=1,
    )
    return kids.reshape(-1, 3, 2)


def _triangle_keys(triangles: np.ndarray) -> np.ndarray:
    """(t,) int64 key of each triangle's vertex set (indices below 2**21)."""
    k = np.sort(triangles.astype(np.int64), axis=1)
    return (k[:, 0] << 42) | (k[:, 1] << 21) | k[:, 2]


def _check(surface: NurbsSurface, domain: TrimmedDomain) -> None:
    if not isinstance(surface, NurbsSurface):
        raise GeometryError(f"expected a NurbsSurface, got {type(surface).__name__}")
    if not isinstance(domain, TrimmedDomain):
        raise GeometryError(f"expected a TrimmedDomain, got {type(domain).__name__}")
