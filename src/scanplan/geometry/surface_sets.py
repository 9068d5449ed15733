"""Several NURBS surfaces evaluated together (The NURBS Book, A2.1, A2.3, A3.6, A4.4).

Closest points of the boundaries of many faces (one surface each) run the same
Newton iteration on every face; one evaluation for all their points instead of one
per surface removes most of numpy's per-call cost, with the same floating-point
operations per point as :func:`scanplan.geometry.nurbs.surface_derivatives`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.bspline_basis import _basis_ders, _basis_values
from scanplan.geometry.nurbs import _SURFACE_CHUNK, NurbsSurface, _contract_gathered, _rational_surface

__all__ = ["SurfaceSet"]


def _knot_layout(
    knot_vectors: list[np.ndarray], limits: list[tuple]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Concatenated knots, their (surface, knot) keys, each vector's offset, and span limits per vector.

    The keys are complex numbers ``surface + 1j * knot``, which sort as the pairs do,
    so that one ``searchsorted`` finds the knot span (A2.1) of every parameter in
    its own surface's vector.  ``limits`` are each vector's first and last non-empty
    span and domain ``[U[p], U[n]]`` (the surfaces' :func:`~scanplan.geometry.bspline_basis._span_limits`,
    kept with them), returned as one array.
    """
    knots = np.concatenate(knot_vectors)
    sizes = [k.size for k in knot_vectors]
    keys = np.repeat(np.arange(len(knot_vectors), dtype=float), sizes) + 1j * knots
    start = np.cumsum([0] + sizes)[:-1]
    return knots, keys, start, np.array(limits, dtype=float)


@dataclass(frozen=True, eq=False)
class SurfaceSet:
    """Several surfaces evaluated together at scattered parameters.

    Surfaces of one pair of degrees are laid end to end: their knot vectors and
    homogeneous control nets are concatenated and every parameter pair reads its
    own surface's part, so each result is the one
    :func:`scanplan.geometry.nurbs.surface_derivatives` gives for that surface
    (the same floating-point operations), with one pass of A2.3 per direction and
    one gather per pair of degrees instead of one per surface.

    Parameters
    ----------
    surfaces : tuple of NurbsSurface
    """

    surfaces: tuple[NurbsSurface, ...]

    def __post_init__(self) -> None:
        surfaces = tuple(self.surfaces)
        if not all(isinstance(s, NurbsSurface) for s in surfaces):
            raise GeometryError("SurfaceSet: expected NurbsSurface members")
        object.__setattr__(self, "surfaces", surfaces)

    @cached_property
    def _groups(self) -> dict[tuple[int, int], tuple]:
        """Per (p, q): members, u and v knot layouts, control columns, offsets and row lengths."""
        degrees = np.array([(s.degree_u, s.degree_v) for s in self.surfaces], dtype=int).reshape(-1, 2)
        groups = {}
        for p, q in sorted({(int(a), int(b)) for a, b in degrees}):
            members = np.flatnonzero((degrees[:, 0] == p) & (degrees[:, 1] == q))
            surfaces = [self.surfaces[i] for i in members]
            layout_u = _knot_layout([s.knots_u for s in surfaces], [s._limits[0] for s in surfaces])
            layout_v = _knot_layout([s.knots_v for s in surfaces], [s._limits[1] for s in surfaces])
            columns = np.concatenate([s._pw_columns for s in surfaces], axis=1)  # (4, total n_u n_v)
            ctrl_start = np.cumsum([0] + [s.weights.size for s in surfaces])[:-1]
            n_v = np.array([s.weights.shape[1] for s in surfaces])
            groups[(p, q)] = (members, layout_u, layout_v, columns, ctrl_start, n_v)
        return groups

    @cached_property
    def _places(self) -> tuple[np.ndarray, np.ndarray]:
        """Per member, (n,) int each: the index of its group in :attr:`_groups` and its place in that group."""
        group_of = np.empty(len(self.surfaces), dtype=np.intp)
        place = np.empty(len(self.surfaces), dtype=np.intp)
        for g, group in enumerate(self._groups.values()):
            group_of[group[0]] = g
            place[group[0]] = np.arange(group[0].size)
        return group_of, place

    def derivatives(
        self, index: np.ndarray, u: np.ndarray, v: np.ndarray, order: int, total: int | None = None
    ) -> np.ndarray:
        """Partial derivatives of ``surfaces[index[i]]`` at ``(u[i], v[i])``, (m, order + 1, order + 1, 3).

        Parameters
        ----------
        index : (m,) int
        u, v : (m,) float
            Clamped to each surface's domain.
        order : int
            Highest derivative order in each of u and v.
        total : int, optional
            Only the derivatives with ``k + l <= total`` are computed (the others are NaN).

        Returns
        -------
        ders : (m, order + 1, order + 1, 3) float, mm / parameter^(k + l)
        """
        u = np.asarray(u, dtype=float)
        v = np.asarray(v, dtype=float)
        index = np.asarray(index)
        if not (index.shape == u.shape == v.shape and index.ndim == 1) or not np.issubdtype(index.dtype, np.integer):
            raise GeometryError(
                f"SurfaceSet.derivatives: expected integer indices and parameters of one shape (m,), "
                f"got {index.dtype} {index.shape}, {u.shape}, {v.shape}"
            )
        if index.size and (index.min() < 0 or index.max() >= len(self.surfaces)):
            raise GeometryError(f"SurfaceSet.derivatives: indices must lie in [0, {len(self.surfaces) - 1}]")
        out = np.empty((u.size, order + 1, order + 1, 3))
        groups = self._groups
        group_of, place = self._places
        own_group = group_of[index] if len(groups) > 1 else None
        for g, ((p, q), group) in enumerate(groups.items()):
            rows = np.arange(u.size) if own_group is None else np.flatnonzero(own_group == g)
            if rows.size == 0:
                continue
            which = place[index[rows]]
            for a in range(0, rows.size, _SURFACE_CHUNK):
                r, w = rows[a : a + _SURFACE_CHUNK], which[a : a + _SURFACE_CHUNK]
                out[r] = self._group_ders(group, w, u[r], v[r], p, q, order, total)
        return out

    @staticmethod
    def _group_ders(group, which, u, v, p, q, order, total):
        """A3.6 on ``Pw`` and A4.4 for surfaces of degrees (p, q); ``which`` indexes the group."""
        _, layout_u, layout_v, columns, ctrl_start, n_v = group
        first = []
        basis = []
        for (knots, keys, start, limits), t, deg in ((layout_u, u, p), (layout_v, v, q)):
            lim = limits[which]
            t = np.minimum(np.maximum(t, lim[:, 2]), lim[:, 3])
            local = np.searchsorted(keys, which + 1j * t, side="right") - start[which]
            span = np.minimum(np.maximum(local - 1, lim[:, 0].astype(np.intp)), lim[:, 1].astype(np.intp))
            if order == 0:
                basis.append(_basis_values(knots, deg, span + start[which], t)[None])
            else:
                basis.append(_basis_ders(knots, deg, span + start[which], t, order))
            first.append(span - deg)
        (iu, iv), (nu, nv) = first, basis
        nv_rows = n_v[which]
        base = (iu[None, :] + np.arange(p + 1)[:, None]) * nv_rows[None, :] + iv[None, :] + ctrl_start[which][None, :]
        gathered = columns.take(base[:, None, :] + np.arange(q + 1)[None, :, None], axis=1)  # (4, p + 1, q + 1, m)
        aw = _contract_gathered(nu, nv, gathered, p, q)
        if order == 0:
            return np.ascontiguousarray((aw[0, 0, :3] / aw[0, 0, 3:]).T)[:, None, None, :]
        return np.moveaxis(_rational_surface(aw, total), -1, 0)
