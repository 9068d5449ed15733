"""Triangulation of a trimmed face to a chordal tolerance.

The parameter domain is triangulated by :func:`scanplan.geometry.triangulate.triangulate_domain`
in a metric taken from the surface's second derivatives (:func:`surface_metric`:
a chord of metric length ``l`` deviates by at most ``l^2 / 8``), with the edge
length graded by the local curvature; :func:`triangulate_face` then bisects
triangles (:func:`~scanplan.geometry.triangulate.bisect_triangles`) until
their linear interpolation stays within the tolerance of ``S(u, v)``, probed by
:func:`chordal_deviation`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsSurface
from scanplan.geometry.trim import TrimmedDomain
from scanplan.geometry.triangulate import (
    UvTriangulation,
    _check_positive,
    _triangle_key,
    bisect_triangles,
    triangulate_domain,
)

__all__ = ["SurfaceMetric", "surface_metric", "triangulate_face", "chordal_deviation"]

# barycentric points at which a triangle's chordal deviation is sampled:
# the three edge midpoints, the centroid and three points between centroid and corners
_PROBE_BARY = np.array(
    [
        [0.5, 0.5, 0.0],
        [0.0, 0.5, 0.5],
        [0.5, 0.0, 0.5],
        [1 / 3, 1 / 3, 1 / 3],
        [2 / 3, 1 / 6, 1 / 6],
        [1 / 6, 2 / 3, 1 / 6],
        [1 / 6, 1 / 6, 2 / 3],
    ]
)


@dataclass(frozen=True, eq=False)
class SurfaceMetric:
    """Per-direction metric and local curvature of a surface over a domain.

    Parameters
    ----------
    scale : (2,) float
        ``(s_u, s_v)``, sqrt(mm) per parameter unit (see :func:`surface_metric`).
    first : (2,) float
        Largest ``|S_u|`` and ``|S_v|``, mm per parameter unit.
    u_breaks, v_breaks : (a,), (b,) float
        Sample lines; cell ``(i, j)`` spans ``[u_breaks[i], u_breaks[i + 1]] x ...``.
    relative : (a - 1, b - 1) float
        Local curvature over the cell relative to the global bound, in (0, 1].
    """

    scale: np.ndarray
    first: np.ndarray
    u_breaks: np.ndarray
    v_breaks: np.ndarray
    relative: np.ndarray

    def edge_length(self, uv: np.ndarray, h: float, *, longest: float = 4.0) -> np.ndarray:
        """Target metric edge length ``h / sqrt(relative)``, at most ``longest * h``.

        Parameters
        ----------
        uv : (m, 2) float
        h : float
            Metric length where the curvature is largest.

        Returns
        -------
        (m,) float
        """
        i = np.clip(np.searchsorted(self.u_breaks, uv[:, 0]) - 1, 0, self.relative.shape[0] - 1)
        j = np.clip(np.searchsorted(self.v_breaks, uv[:, 1]) - 1, 0, self.relative.shape[1] - 1)
        rel = np.maximum(self.relative[i, j], 1.0 / (longest * longest))
        return h / np.sqrt(rel)


def surface_metric(surface: NurbsSurface, domain: TrimmedDomain, *, samples: int = 24) -> SurfaceMetric:
    """Per-direction metric from the second derivatives of a surface over a domain.

    With ``M_uu = max |S_uu|``, ``M_uv = max |S_uv|``, ``M_vv = max |S_vv|`` (mm)
    over the domain's bounding rectangle, the chordal deviation of a chord
    ``(du, dv)`` is bounded by (Taylor, ``|a b| <= (a^2 + b^2)/2``)

        e <= (M_uu du^2 + 2 M_uv |du dv| + M_vv dv^2) / 8 <= (s_u^2 du^2 + s_v^2 dv^2) / 8

    with ``s_u^2 = M_uu + M_uv`` and ``s_v^2 = M_vv + M_uv``: in the metric
    ``(s_u u, s_v v)`` a chord of length ``l`` deviates by at most ``l^2 / 8`` mm.
    The same bound per sample cell, relative to the global one, gives the local
    curvature used to grade the edge length.

    Parameters
    ----------
    surface : NurbsSurface
    domain : TrimmedDomain
    samples : int
        Uniform samples per direction, to which the knots and the knot-span
        midpoints inside the domain are added.

    Returns
    -------
    SurfaceMetric
        ``scale`` is floored so that a direction without curvature (planes,
        rulings) still gets a tenth of the other direction's metric per mm.
    """
    from scanplan.geometry.nurbs import surface_grid_derivatives

    u0, u1, v0, v1 = domain.bounds
    us = _sample_axis(surface.knots_u, u0, u1, samples)
    vs = _sample_axis(surface.knots_v, v0, v1, samples)
    d = surface_grid_derivatives(surface, us, vs, 2)  # (a, b, 3, 3, 3)
    norm = np.linalg.norm(d, axis=-1)
    first = np.array([norm[:, :, 1, 0].max(), norm[:, :, 0, 1].max()])
    m_uu, m_uv, m_vv = norm[:, :, 2, 0], norm[:, :, 1, 1], norm[:, :, 0, 2]
    scale2 = np.array([(m_uu + m_uv).max(), (m_vv + m_uv).max()])
    scale = np.sqrt(scale2)
    ref = max(float(np.max(scale / np.maximum(first, 1e-300))), 1e-12)
    scale = np.maximum(scale, 0.1 * ref * first)
    if not np.all(np.isfinite(scale)) or np.any(scale <= 0):
        raise GeometryError(f"surface_metric: degenerate surface derivatives, scale {scale}")
    node = np.maximum((m_uu + m_uv) / scale[0] ** 2, (m_vv + m_uv) / scale[1] ** 2)
    cell = np.maximum.reduce([node[:-1, :-1], node[1:, :-1], node[:-1, 1:], node[1:, 1:]])
    return SurfaceMetric(scale, first, us, vs, np.clip(cell, 1e-12, 1.0))


def triangulate_face(
    surface: NurbsSurface,
    domain: TrimmedDomain,
    tolerance_mm: float,
    *,
    max_edge_mm: float | None = None,
    max_points: int = 2_000_000,
    max_rounds: int = 60,
) -> tuple[UvTriangulation, np.ndarray]:
    """Triangulate a trimmed face to a chordal tolerance.

    The initial spacing comes from :func:`surface_metric`: an equilateral
    triangle of metric edge ``h`` deviates by at most ``h^2 / 6`` (the
    circumradius bound ``R^2 / 2`` with ``R = h / sqrt(3)``), so ``h =
    sqrt(6 tol)``, lengthened where the local curvature is lower. Then every
    triangle is probed at its edge midpoints, centroid and three inner points:
    where ``|S(u, v) - L(u, v)|`` (``L`` the linear interpolation of the corner
    points) exceeds the tolerance, the triangle's longest metric edge is split
    (boundary segments are split on the trim polyline), until every triangle
    passes.

    Parameters
    ----------
    surface : NurbsSurface
    domain : TrimmedDomain
    tolerance_mm : float
        Chordal tolerance, mm. The boundary edges also deviate from the exact
        trimming curves by the domain's own ``tolerance_mm``.
    max_edge_mm : float, optional
        Cap on the edge length in model space; default a sixth of the diagonal
        of the control net's bounding box.

    Returns
    -------
    tri : UvTriangulation
    xyz : (n, 3) float, mm
        ``S(u, v)`` at the vertices.
    """
    from scanplan.geometry.nurbs import surface_points

    tol = _check_positive(tolerance_mm, "tolerance_mm")
    metric = surface_metric(surface, domain)
    if max_edge_mm is None:
        ctrl = surface.control_points.reshape(-1, 3)
        max_edge_mm = float(np.linalg.norm(ctrl.max(axis=0) - ctrl.min(axis=0))) / 6.0
    max_edge_mm = _check_positive(max_edge_mm, "max_edge_mm")
    # metric length of a max_edge_mm chord along the direction with most mm per metric unit
    h_cap = max_edge_mm / float(np.max(metric.first / metric.scale))
    h = min(0.9 * np.sqrt(6.0 * tol), h_cap)
    longest = max(1.0, min(4.0, h_cap / h))
    tri = triangulate_domain(
        domain,
        lambda uv: metric.edge_length(uv, h, longest=longest),
        scale=metric.scale,
        max_points=max_points,
        max_rounds=max_rounds,
    )
    xyz = surface_points(surface, tri.uv[:, 0], tri.uv[:, 1])
    passed = np.zeros(0, dtype=np.int64)
    for _ in range(max_rounds):
        n = tri.uv.shape[0]
        keys = _triangle_key(tri.triangles)
        todo = ~np.isin(keys, passed)
        dev = chordal_deviation(surface, tri.uv, xyz, tri.triangles[todo])
        bad = dev > 0.9 * tol
        passed = np.union1d(passed, keys[todo][~bad])
        if not bad.any():
            return tri, xyz
        mark = np.zeros(tri.triangles.shape[0], dtype=bool)
        mark[np.flatnonzero(todo)[bad]] = True
        tri = bisect_triangles(tri, mark)
        new_uv = tri.uv[n:]
        xyz = np.vstack([xyz, surface_points(surface, new_uv[:, 0], new_uv[:, 1])])
    raise GeometryError(
        f"triangulate_face: chordal tolerance {tol} mm not reached after {max_rounds} refinement "
        f"rounds ({tri.uv.shape[0]} vertices); the surface may be singular inside the trims"
    )


def chordal_deviation(
    surface: NurbsSurface, uv: np.ndarray, xyz: np.ndarray, triangles: np.ndarray
) -> np.ndarray:
    """Largest distance between each flat triangle and the surface at probe points.

    The deviation at barycentric ``l`` is ``|S(sum l_i uv_i) - sum l_i xyz_i|``,
    the distance along the parameter map (an upper bound of the distance to the
    closest surface point), sampled at the edge midpoints, the centroid and the
    three points ``(2/3, 1/6, 1/6)``.

    Parameters
    ----------
    surface : NurbsSurface
    uv : (n, 2) float
    xyz : (n, 3) float, mm
    triangles : (t, 3) int

    Returns
    -------
    (t,) float, mm
    """
    from scanplan.geometry.nurbs import surface_points

    if triangles.shape[0] == 0:
        return np.zeros(0)
    tuv = uv[triangles]  # (t, 3, 2)
    txyz = xyz[triangles]  # (t, 3, 3)
    puv = np.einsum("kj,tjd->tkd", _PROBE_BARY, tuv).reshape(-1, 2)
    lin = np.einsum("kj,tjd->tkd", _PROBE_BARY, txyz).reshape(-1, 3)
    exact = surface_points(surface, puv[:, 0], puv[:, 1])
    dev = np.linalg.norm(exact - lin, axis=1).reshape(triangles.shape[0], -1)
    return dev.max(axis=1)


def _sample_axis(knots: np.ndarray, lo: float, hi: float, samples: int) -> np.ndarray:
    """Samples of ``[lo, hi]``: uniform, plus the knots inside and their span midpoints."""
    inner = np.unique(knots[(knots > lo) & (knots < hi)])
    breaks = np.concatenate([[lo], inner, [hi]])
    mids = 0.5 * (breaks[1:] + breaks[:-1])
    return np.unique(np.concatenate([np.linspace(lo, hi, samples), breaks, mids]))
