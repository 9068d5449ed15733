"""The IGES parametrization of decoded curves: pieces, joined curves and arc length.

An :class:`IgesCurve` holds a curve entity's exact NURBS pieces and the exact maps
from the entity's own IGES parameter to the pieces' parameters (the decoders of
:mod:`scanplan.cad.curves` build them).  :func:`join_curves` joins pieces into one
NURBS curve exactly; :func:`arc_length`, :func:`relative_arc_length` and
:func:`arc_length_inverse` give the arc-length parametrization that ruled surfaces
(118 form 0) use.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import Callable

import numpy as np

from scanplan.errors import GeometryError
from scanplan.geometry.nurbs import NurbsCurve, curve_derivatives, curve_points
from scanplan.geometry.refine import elevate_degree, extract_curve

__all__ = ["IgesCurve", "join_curves", "arc_length", "relative_arc_length", "arc_length_inverse"]


@dataclass(frozen=True, eq=False)
class IgesCurve:
    """A decoded curve: its NURBS pieces and the map from the IGES parameter to theirs.

    Parameters
    ----------
    de : int
        DE number of the entity.
    entity_type : int
    pieces : tuple of NurbsCurve
        3D curves in model space (file units), start to end in the IGES direction.
    breaks : (k + 1,) float or None
        IGES parameter at the start of each piece and at the end of the last one;
        None when the entity's IGES parametrization is not mapped (104, 106).
    maps : tuple of callables or None
        ``maps[i](t) -> s``: IGES parameter (m,) to the NURBS parameter (m,) of
        ``pieces[i]``, exact.
    """

    de: int
    entity_type: int
    pieces: tuple[NurbsCurve, ...]
    breaks: np.ndarray | None = None
    maps: tuple[Callable[[np.ndarray], np.ndarray], ...] | None = None

    @property
    def parametrized(self) -> bool:
        """Whether :meth:`nurbs_parameters` can map IGES parameters."""
        return self.breaks is not None and self.maps is not None and len(self.pieces) > 0

    @property
    def iges_range(self) -> tuple[float, float]:
        """``(t_start, t_end)`` of the IGES parameter."""
        self._require()
        return float(self.breaks[0]), float(self.breaks[-1])

    def _require(self) -> None:
        if not self.parametrized:
            raise GeometryError(
                f"entity DE {self.de} (type {self.entity_type}): its IGES parametrization is not supported"
            )

    def nurbs_parameters(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Piece index and NURBS parameter for IGES parameters.

        Parameters
        ----------
        t : (m,) float
            IGES parameters; values outside the range go to the first or last piece
            (clamped to its domain).

        Returns
        -------
        index : (m,) int
        s : (m,) float
        """
        self._require()
        t = np.atleast_1d(np.asarray(t, dtype=float))
        k = len(self.pieces)
        index = np.clip(np.searchsorted(self.breaks, t, side="right") - 1, 0, k - 1)
        s = np.empty_like(t)
        for i in np.unique(index):
            sel = index == i
            lo, hi = self.pieces[i].domain
            s[sel] = np.clip(self.maps[i](t[sel]), lo, hi)
        return index, s

    @cached_property
    def joined(self) -> tuple[NurbsCurve, np.ndarray]:
        """The pieces joined into one curve and each piece's parameter offset (:func:`join_curves`)."""
        if not self.pieces:
            raise GeometryError(f"entity DE {self.de} (type {self.entity_type}) has no bounded piece")
        return join_curves(self.pieces)

    def joined_parameters(self, t: np.ndarray) -> np.ndarray:
        """Parameters of :attr:`joined` at IGES parameters ``t`` (m,)."""
        index, s = self.nurbs_parameters(t)
        return s + self.joined[1][index]

    def relative_parameters(self, u: np.ndarray) -> np.ndarray:
        """Parameters of :attr:`joined` at relative IGES parameters ``u`` in [0, 1] (m,)."""
        t0, t1 = self.iges_range
        return self.joined_parameters(t0 + np.asarray(u, dtype=float) * (t1 - t0))

    def points(self, t: np.ndarray) -> np.ndarray:
        """Model-space points at IGES parameters ``t`` (m,) -> (m, 3)."""
        index, s = self.nurbs_parameters(t)
        out = np.empty((s.size, 3))
        for i in np.unique(index):
            sel = index == i
            out[sel] = curve_points(self.pieces[i], s[sel])
        return out


def _clamped(curve: NurbsCurve) -> NurbsCurve:
    p, k = curve.degree, curve.knots
    if np.all(k[: p + 1] == k[0]) and np.all(k[-p - 1 :] == k[-1]):
        return curve
    return extract_curve(curve, *curve.domain)


def join_curves(pieces: tuple[NurbsCurve, ...] | list[NurbsCurve]) -> tuple[NurbsCurve, np.ndarray]:
    """Join curve pieces end to end into one NURBS curve, exactly.

    Every piece is clamped and raised to the highest degree (The NURBS Book, Sec.
    5.5), shifted in parameter so that it starts where the previous one ends, and
    its weights scaled (which leaves a rational curve unchanged) so that the weights
    agree at the junction; the junction knot gets multiplicity ``p``.

    Parameters
    ----------
    pieces : sequence of NurbsCurve
        Consecutive pieces, each starting where the previous one ends.

    Returns
    -------
    curve : NurbsCurve
    offsets : (k,) float
        ``s_joined = s_piece + offsets[i]`` on piece ``i``.
    """
    pieces = [_clamped(c) for c in pieces]
    if not pieces:
        raise GeometryError("join_curves: no pieces")
    if len(pieces) == 1:
        return pieces[0], np.zeros(1)
    p = max(c.degree for c in pieces)
    pieces = [elevate_degree(c, p - c.degree) for c in pieces]
    knots = [pieces[0].knots[:-1]]
    ctrl = [pieces[0].control_points]
    weights = [pieces[0].weights]
    offsets = [0.0]
    end = pieces[0].domain[1]
    for c in pieces[1:]:
        shift = end - c.domain[0]
        scale = weights[-1][-1] / c.weights[0]
        knots.append(c.knots[p + 1 : -1] + shift)
        ctrl.append(c.control_points[1:])
        weights.append(c.weights[1:] * scale)
        offsets.append(shift)
        end = c.domain[1] + shift
    knots.append([end])
    joined = NurbsCurve(p, np.concatenate(knots), np.vstack(ctrl), np.concatenate(weights))
    return joined, np.asarray(offsets)


def arc_length(curve: NurbsCurve, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Arc lengths of a curve between parameters, by the 12-point Gauss-Legendre rule.

    Parameters
    ----------
    curve : NurbsCurve
    a, b : (m,) float
        Interval ends; keep each interval inside one knot span for accuracy to
        rounding (the speed is smooth there).

    Returns
    -------
    (m,) float
        Lengths in the curve's units (negative where ``b < a``).
    """
    nodes, wts = np.polynomial.legendre.leggauss(12)
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    mid, half = 0.5 * (a + b), 0.5 * (b - a)
    q = mid[:, None] + half[:, None] * nodes[None, :]
    speed = np.linalg.norm(curve_derivatives(curve, q.ravel(), 1)[:, 1], axis=1).reshape(q.shape)
    return half * (speed @ wts)


def relative_arc_length(curve: NurbsCurve, s: np.ndarray) -> np.ndarray:
    """Arc length from the curve's start over its whole length, at sorted parameters.

    Parameters
    ----------
    curve : NurbsCurve
    s : (m,) float
        Increasing parameters from the start to the end of the domain.

    Returns
    -------
    (m,) float
        From 0 to 1.
    """
    total = np.concatenate([[0.0], np.cumsum(arc_length(curve, s[:-1], s[1:]))])
    return total / total[-1]


def arc_length_inverse(curve: NurbsCurve, table: tuple[np.ndarray, np.ndarray], lam: np.ndarray) -> np.ndarray:
    """Normalized parameters at given relative arc lengths (the inverse of :func:`relative_arc_length`).

    Starts from the table by linear interpolation and polishes with Newton steps on
    ``lambda(s) - lam`` (``lambda' = |C'| (b - a) / L``), integrating from the
    nearest table node, to rounding.

    Parameters
    ----------
    curve : NurbsCurve
    table : ((k,) float, (k,) float)
        Normalized parameters ``s`` in [0, 1] over the domain ``[a, b]`` and their
        relative arc lengths.
    lam : (m,) float
        Relative arc lengths in [0, 1].

    Returns
    -------
    (m,) float
        Normalized parameters in [0, 1].
    """
    s_tab, lam_tab = table
    lo, hi = curve.domain
    length = arc_length(curve, lo + s_tab[:-1] * (hi - lo), lo + s_tab[1:] * (hi - lo)).sum()
    lam = np.clip(np.asarray(lam, dtype=float), 0.0, 1.0)
    s = np.interp(lam, lam_tab, s_tab)
    for _ in range(4):
        k = np.clip(np.searchsorted(s_tab, s) - 1, 0, s_tab.size - 1)
        partial = arc_length(curve, lo + s_tab[k] * (hi - lo), lo + s * (hi - lo)) / length
        speed = np.linalg.norm(curve_derivatives(curve, lo + s * (hi - lo), 1)[:, 1], axis=1) * (hi - lo) / length
        s = np.clip(s - (lam_tab[k] + partial - lam) / np.maximum(speed, 1e-300), 0.0, 1.0)
    return s
