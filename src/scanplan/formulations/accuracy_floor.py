"""The accuracy floor of a surface point for given sight lines (``formulations/accuracy_floor.md``).

Array functions only: the least incidence variance for an angle from the
normal (equation 3), the stand-off on a free sight line (4) and the floors of
sigma and of the expected distance to the surface over a set of sight lines
(5, 6), and whether a free normal attains both floors (7). The directions and
the ray casting are :mod:`scanplan.planning.floor`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from scanplan.errors import PlanningError

__all__ = ["IncidenceTable", "incidence_table", "cone_half_angle_deg", "free_standoff_mm", "line_values", "line_floor",
           "normal_attains_floor"]


def cone_half_angle_deg(sensor) -> float:
    """Largest angle from the normal some roll keeps within both incidence limits (section 5), degrees."""
    ta, tb = math.tan(math.radians(sensor.alpha_max_deg)), math.tan(math.radians(sensor.beta_max_deg))
    return math.degrees(math.atan(math.hypot(ta, tb)))


@dataclass(frozen=True, eq=False)
class IncidenceTable:
    """``g(theta)`` of equation (3) on a grid, with the roll that attains it.

    Attributes
    ----------
    theta_deg : (k,) float, degrees
    variance_mm2 : (k,) float, mm^2
        ``g``; ``inf`` beyond the cone of section 5.
    chi_deg : (k,) float, degrees
        The roll of the travel axis about the ray at the minimum.
    """

    theta_deg: np.ndarray
    variance_mm2: np.ndarray
    chi_deg: np.ndarray

    def __call__(self, theta_deg: np.ndarray) -> np.ndarray:
        """``g`` at angles from the normal (linear interpolation; ``inf`` outside the cone)."""
        theta = np.asarray(theta_deg, dtype=float)
        finite = np.isfinite(self.variance_mm2)
        top = self.theta_deg[finite][-1]
        out = np.interp(theta, self.theta_deg[finite], self.variance_mm2[finite])
        return np.where(theta <= top + 1e-9, out, np.inf)


def incidence_table(sensor, theta_step_deg: float = 0.05, chi_step_deg: float = 0.25) -> IncidenceTable:
    """Tabulate equation (3): the least ``Var_alpha + Var_beta`` over the roll ``chi``.

    Parameters
    ----------
    sensor : Sensor
        ``var_alpha``, ``var_beta`` = (c, k) with angles in degrees, and the limits.
    theta_step_deg, chi_step_deg : float, degrees
        Grid spacings.

    Returns
    -------
    IncidenceTable
    """
    if not (0 < theta_step_deg <= 1 and 0 < chi_step_deg <= 5):
        raise PlanningError(f"incidence_table: steps: expected theta in (0, 1], chi in (0, 5] degrees, "
                            f"got {theta_step_deg}, {chi_step_deg}")
    top = cone_half_angle_deg(sensor)
    theta = np.append(np.arange(0.0, top, theta_step_deg), top)
    tan_t = np.tan(np.radians(theta))[:, None]
    # the grid, and per angle the rolls that put alpha or beta exactly on its limit
    # (the ends of the feasible interval, where the minimum can sit on a kink)
    ratio_a = math.tan(math.radians(sensor.alpha_max_deg)) / np.maximum(tan_t, 1e-300)
    ratio_b = math.tan(math.radians(sensor.beta_max_deg)) / np.maximum(tan_t, 1e-300)
    grid = np.radians(np.linspace(0.0, 90.0, int(round(90.0 / chi_step_deg)) + 1))
    chi = np.hstack([np.broadcast_to(grid, (theta.size, grid.size)),
                     np.arccos(np.minimum(ratio_a, 1.0)), np.arcsin(np.minimum(ratio_b, 1.0))])
    alpha = np.degrees(np.arctan(tan_t * np.cos(chi)))
    beta = np.degrees(np.arctan(tan_t * np.sin(chi)))
    (ca, ka), (cb, kb) = sensor.var_alpha, sensor.var_beta
    v = ca * np.exp(ka * alpha) + cb * np.exp(kb * beta)
    v[(alpha > sensor.alpha_max_deg + 1e-9) | (beta > sensor.beta_max_deg + 1e-9)] = np.inf
    best = np.argmin(v, axis=1)
    g = v[np.arange(theta.size), best]
    return IncidenceTable(theta, g, np.degrees(chi[np.arange(theta.size), best]))


def free_standoff_mm(sensor, free_range_mm: np.ndarray) -> np.ndarray:
    """Equation (4): the stand-off of least ``Var_d`` on sight lines free for ``free_range_mm``.

    Parameters
    ----------
    sensor : Sensor
    free_range_mm : (...) float, mm
        Distance from the point to the first obstacle along the line (``inf`` where free).

    Returns
    -------
    (...) float, mm
        NaN where the line is blocked nearer than the near field.
    """
    h = np.asarray(free_range_mm, dtype=float)
    d = np.clip(sensor.best_standoff_mm, sensor.standoff_min_mm, np.minimum(sensor.standoff_max_mm, h))
    return np.where(h > sensor.standoff_min_mm, d, np.nan)


def line_values(sensor, table: IncidenceTable, theta_deg: np.ndarray, free_range_mm: np.ndarray):
    """Sigma and expected distance on each sight line, the terms of equations (5) and (6).

    Parameters
    ----------
    sensor : Sensor
    table : IncidenceTable
        Of the same sensor.
    theta_deg : (...) float, degrees
        Angle of each line from its point's normal.
    free_range_mm : (...) float, mm
        Its free range (``inf`` where nothing is in the way).

    Returns
    -------
    sigma_mm, distance_mm : (...) float, mm
        ``inf`` where the line is infeasible.
    """
    theta = np.asarray(theta_deg, dtype=float)
    d = free_standoff_mm(sensor, free_range_mm)
    a2, a1, a0 = sensor.var_d
    var = (a2 * d + a1) * d + a0 + table(theta)
    ok = np.isfinite(var)
    sigma = np.where(ok, np.sqrt(np.where(ok, var, 0.0)), np.inf)
    dist = np.where(ok, math.sqrt(2.0 / math.pi) * np.cos(np.radians(theta)) * np.where(ok, sigma, 0.0), np.inf)
    return sigma, dist


def line_floor(sensor, table: IncidenceTable, theta_deg: np.ndarray, free_range_mm: np.ndarray):
    """Equations (5) and (6) over a set of sight lines per point.

    Parameters
    ----------
    sensor : Sensor
    table : IncidenceTable
        Of the same sensor.
    theta_deg : (n, m) float, degrees
        Angle of each of a point's ``m`` sight lines from its normal.
    free_range_mm : (n, m) float, mm
        Their free ranges (``inf`` where nothing is in the way).

    Returns
    -------
    sigma_mm, distance_mm : (n,) float, mm
        The least sigma and the least expected distance to the surface;
        ``inf`` where no line is feasible.
    best_sigma, best_distance : (n,) int
        Index of the line attaining each (0 where none is feasible).
    """
    theta = np.asarray(theta_deg, dtype=float)
    h = np.asarray(free_range_mm, dtype=float)
    if theta.shape != h.shape or theta.ndim != 2:
        raise PlanningError(f"line_floor: expected theta and ranges of one (n, m) shape, got {theta.shape}, {h.shape}")
    if theta.shape[1] == 0:
        inf = np.full(theta.shape[0], np.inf)
        zero = np.zeros(theta.shape[0], dtype=int)
        return inf, inf.copy(), zero, zero.copy()
    sigma, dist = line_values(sensor, table, theta, h)
    bs, bd = np.argmin(sigma, axis=1), np.argmin(dist, axis=1)
    rows = np.arange(theta.shape[0])
    return sigma[rows, bs], dist[rows, bd], bs, bd


def normal_attains_floor(sensor, table: IncidenceTable) -> bool:
    """Condition (7) of section 5 on the table's angles: ``g`` and ``f = cos theta sqrt(Var_d(d_b) + g)`` least at 0.

    Where it holds, a point whose normal is free beyond the best stand-off
    ``d_b`` has both floors (5) and (6) on its normal (section 5: the table's
    angles suffice, since ``f`` and the interpolated ``g`` are least at an end
    of every interval between them).

    Parameters
    ----------
    sensor : Sensor
    table : IncidenceTable
        Of the same sensor.

    Returns
    -------
    bool
    """
    g = table.variance_mm2
    finite = np.isfinite(g)
    if not finite[0]:
        return False
    a2, a1, a0 = sensor.var_d
    d = sensor.best_standoff_mm
    f = np.cos(np.radians(table.theta_deg[finite])) * np.sqrt((a2 * d + a1) * d + a0 + g[finite])
    return bool(np.all(g[finite] >= g[0]) and np.all(f >= f[0]))
