"""Small viewpoint programs with known optima, and optimality certificates.

Each problem is built from an analytic shape (plane, cylinder, sphere) and
carries what is known about its optimum independently of our code: a symmetry
line the optimal boresight must lie on, an analytic optimal range and
objective where one exists (from the paper's coefficients, written here
again), or the status and the constraint that must be violated.

:func:`kkt_residual` certifies a solution without the solver's multipliers:
central differences of the objective and of every constraint in natural units
around the returned pose, and the best non-negative multipliers of the active
constraints (NNLS).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import nnls
from scipy.spatial.transform import Rotation

from scanplan.frames import euler_zyz
from scanplan.formulations.viewpoint_data import Cut, HalfSpaceCut, PointClearanceCut, Reach
from scanplan.sensor import Sensor, measure

# The paper's fitted dispersions (Prieto et al. 1999, section 3.2), mm^2.
A2, A1, A0 = 6e-10, -2.22e-7, 2.416e-5
C_ALPHA, K_ALPHA = 3e-6, 0.07
C_BETA, K_BETA = 4e-6, 0.0415
D_BEST = -A1 / (2 * A2)  # 185 mm


def var_d(d):
    """Var(d) of the paper, mm^2."""
    return A2 * d**2 + A1 * d + A0


def var_total(d, alpha_deg, beta_deg, eps_deg=0.0):
    """The paper's variance with |x| smoothed as sqrt(x^2 + eps^2) - eps, mm^2."""
    sa = np.sqrt(np.square(alpha_deg) + eps_deg**2) - eps_deg
    sb = np.sqrt(np.square(beta_deg) + eps_deg**2) - eps_deg
    return var_d(d) + C_ALPHA * np.exp(K_ALPHA * sa) + C_BETA * np.exp(K_BETA * sb)


@dataclass(frozen=True, eq=False)
class Problem:
    """A viewpoint program and what is known about its solution.

    Attributes
    ----------
    targets, normals : (n, 3) float
    reach : Reach or None
    cuts : tuple of Cut
    objective : "sum" or "worst"
    status : expected status
    axis : ((3,), (3,)) or None
        A point and unit normal: the optimal projection centre lies on this line.
    aligned : bool
        The optimal boresight points against the axis normal (symmetric target
        lines; a single target leaves the boresight free within the fan).
    d_mm : float or None
        Analytic optimal range to every target.
    objective_mm2 : float or None
        Analytic optimal objective (program's smoothing; alpha = beta = 0 there).
    violated : tuple of str
        For infeasible problems: the constraint names one of which must be violated.
    """

    name: str
    targets: np.ndarray
    normals: np.ndarray
    reach: Reach | None = None
    cuts: tuple[Cut, ...] = ()
    objective: str = "sum"
    status: str = "optimal"
    axis: tuple[np.ndarray, np.ndarray] | None = None
    aligned: bool = False
    d_mm: float | None = None
    objective_mm2: float | None = None
    violated: tuple[str, ...] = ()
    init: np.ndarray | None = field(default=None)

    @property
    def n(self) -> int:
        return self.targets.shape[0]


def _up(n):
    return np.tile([0.0, 0.0, 1.0], (n, 1))


def plane_single() -> Problem:
    """One target on the plane z = 0: optimum along the normal at d = 185 mm."""
    return Problem(
        "plane_single", np.zeros((1, 3)), _up(1),
        axis=(np.zeros(3), np.array([0.0, 0.0, 1.0])), d_mm=D_BEST,
        objective_mm2=var_d(D_BEST) + C_ALPHA + C_BETA,
    )


def plane_line(width_mm: float = 40.0, n: int = 15) -> Problem:
    """A line of targets across a stripe of the plane z = 0, symmetric about x = 0."""
    x = np.linspace(-width_mm / 2, width_mm / 2, n)
    pts = np.column_stack([x, np.zeros(n), np.zeros(n)])
    return Problem("plane_line", pts, _up(n), axis=(np.zeros(3), np.array([0.0, 0.0, 1.0])), aligned=True)


def transformed(problem: Problem, rotation: np.ndarray, translation: np.ndarray) -> Problem:
    """The same problem moved rigidly: ``x -> rotation x + translation``."""
    axis = None
    if problem.axis is not None:
        axis = (rotation @ problem.axis[0] + translation, rotation @ problem.axis[1])
    return Problem(
        problem.name + "_moved",
        problem.targets @ rotation.T + translation,
        problem.normals @ rotation.T,
        axis=axis, aligned=problem.aligned, d_mm=problem.d_mm, objective_mm2=problem.objective_mm2,
        objective=problem.objective,
    )


def cylinder_strip(radius_mm: float = 60.0, half_angle_deg: float = 15.0, n: int = 11,
                   concave: bool = False) -> Problem:
    """Targets on an arc across the axis (the y axis) of a cylinder, symmetric about +z.

    Convex: the outside of the cylinder, normals outwards. Concave: the inside,
    normals towards the axis; with ``radius_mm = 185`` the optimum is on the
    axis with every ray along its normal at d = 185 mm.
    """
    ang = np.radians(np.linspace(-half_angle_deg, half_angle_deg, n))
    radial = np.column_stack([np.sin(ang), np.zeros(n), np.cos(ang)])
    if concave:
        pts = -radius_mm * radial + np.array([0.0, 0.0, radius_mm])
        nrm = radial
        top = np.zeros(3)
    else:
        pts = radius_mm * radial
        nrm = radial
        top = np.array([0.0, 0.0, radius_mm])
    exact = concave and abs(radius_mm - D_BEST) < 1e-12
    return Problem(
        "cylinder_concave" if concave else "cylinder_strip", pts, nrm,
        axis=(top, np.array([0.0, 0.0, 1.0])), aligned=True,
        d_mm=D_BEST if exact else None,
        objective_mm2=n * (var_d(D_BEST) + C_ALPHA + C_BETA) if exact else None,
    )


def sphere_cap(radius_mm: float = 80.0, half_angle_deg: float = 12.0, n: int = 9,
               concave: bool = False, azimuth_deg: float = 30.0) -> Problem:
    """Targets on a great-circle arc through the pole of a sphere cap (pole on +z).

    The arc runs in the vertical plane at ``azimuth_deg``. Concave with
    ``radius_mm = 185``: the optimum is the sphere's centre.
    """
    ang = np.radians(np.linspace(-half_angle_deg, half_angle_deg, n))
    az = math.radians(azimuth_deg)
    radial = np.column_stack([np.sin(ang) * math.cos(az), np.sin(ang) * math.sin(az), np.cos(ang)])
    if concave:
        pts = -radius_mm * radial + np.array([0.0, 0.0, radius_mm])
        top = np.zeros(3)
    else:
        pts = radius_mm * radial
        top = np.array([0.0, 0.0, radius_mm])
    exact = concave and abs(radius_mm - D_BEST) < 1e-12
    return Problem(
        "sphere_concave" if concave else "sphere_cap", pts, radial,
        axis=(top, np.array([0.0, 0.0, 1.0])), aligned=True,
        d_mm=D_BEST if exact else None,
        objective_mm2=n * (var_d(D_BEST) + C_ALPHA + C_BETA) if exact else None,
    )


def plane_reach(radius_mm: float = 200.0) -> Problem:
    """One target, reach sphere of radius > 185 mm around it: optimum on the sphere along the normal."""
    return Problem(
        "plane_reach", np.zeros((1, 3)), _up(1), reach=Reach(np.zeros(3), radius_mm),
        axis=(np.zeros(3), np.array([0.0, 0.0, 1.0])), d_mm=radius_mm,
        objective_mm2=var_d(radius_mm) + C_ALPHA + C_BETA,
    )


def plane_box(z_max_mm: float = 178.0) -> Problem:
    """One target, workspace ceiling below 185 mm: optimum on the ceiling along the normal."""
    box = Reach(box_min_mm=np.full(3, -500.0), box_max_mm=np.array([500.0, 500.0, z_max_mm]))
    return Problem(
        "plane_box", np.zeros((1, 3)), _up(1), reach=box,
        axis=(np.zeros(3), np.array([0.0, 0.0, 1.0])), d_mm=z_max_mm,
        objective_mm2=var_d(z_max_mm) + C_ALPHA + C_BETA,
    )


def wide_stripe(width_mm: float = 90.0, n: int = 15) -> Problem:
    """A stripe wider than the fan covers at 240 mm (2 * 240 * sin 8 deg = 66.8 mm): infeasible."""
    base = plane_line(width_mm, n)
    return Problem("wide_stripe", base.targets, base.normals, status="infeasible",
                   violated=("fov", "standoff"))


def plane_halfspace(x_min_mm: float = 30.0) -> Problem:
    """One target; a half-space cut keeps the sensor at x >= x_min (the cut is active)."""
    return Problem("plane_halfspace", np.zeros((1, 3)), _up(1),
                   cuts=(HalfSpaceCut(np.array([1.0, 0.0, 0.0]), x_min_mm),))


def plane_clearance(height_mm: float = 100.0, margin_mm: float = 10.0, side=(1.0, 0.0, 0.0),
                    offset_mm: float = 0.0) -> Problem:
    """One target; a witness above it (on its normal line when ``offset_mm`` = 0) must stay
    ``margin_mm`` off the sight line, passing on ``side`` (None: on any side)."""
    witness = np.array([offset_mm, 0.0, height_mm])
    side = None if side is None else np.asarray(side, dtype=float)
    name = "plane_clearance" if side is not None else "plane_clearance_any_side"
    return Problem(name, np.zeros((1, 3)), _up(1),
                   cuts=(PointClearanceCut(witness, 0, margin_mm, side),))


def optimal_problems() -> list[Problem]:
    """The feasible problems, each with a certificate."""
    return [
        plane_single(), plane_line(), cylinder_strip(), cylinder_strip(D_BEST, 6.0, 7, concave=True),
        sphere_cap(), sphere_cap(D_BEST, 6.0, 7, concave=True), plane_reach(), plane_box(),
        plane_halfspace(), plane_clearance(), plane_clearance(side=None, offset_mm=3.0),
    ]


# ----------------------------------------------------------------------------- certificates


def _constraints(sensor: Sensor, pose, problem: Problem, plane_tol_mm: float) -> np.ndarray:
    """Every constraint of the program as g >= 0 in natural units (mm, degrees)."""
    m = measure(sensor, pose, problem.targets, problem.normals, plane_tol_mm=plane_tol_mm)
    half = pose[6] / 2
    c = pose[:3]
    rows = [
        m.d_mm - sensor.standoff_min_mm, sensor.standoff_max_mm - m.d_mm,
        sensor.alpha_max_deg - m.alpha_deg, sensor.alpha_max_deg + m.alpha_deg,
        sensor.beta_max_deg - m.beta_deg, sensor.beta_max_deg + m.beta_deg,
        half - m.sweep_deg, half + m.sweep_deg,
        plane_tol_mm - m.offset_mm, plane_tol_mm + m.offset_mm,
    ]
    if problem.reach is not None:
        r = problem.reach
        if r.radius_mm > 0:
            rows.append([np.linalg.norm(c - r.center_mm) - r.radius_mm])
        rows.append(np.where(np.isfinite(r.box_max_mm), r.box_max_mm - c, np.inf))
        rows.append(np.where(np.isfinite(r.box_min_mm), c - r.box_min_mm, np.inf))
    frame = Rotation.from_euler("ZYZ", pose[3:6], degrees=True).as_matrix()
    for cut in problem.cuts:
        if isinstance(cut, HalfSpaceCut):
            rows.append([float(cut.normal @ c) - cut.offset_mm])
        elif isinstance(cut, PointClearanceCut):
            q = problem.targets[cut.target_index]
            if cut.side is None:
                dist = np.linalg.norm(np.cross(cut.witness - c, q - c)) / np.linalg.norm(q - c)
            else:  # the line's closest point to the witness, measured along the side
                lam = np.dot(cut.witness - c, q - c) / np.dot(q - c, q - c)
                dist = np.dot(cut.side, c + lam * (q - c) - cut.witness)
            rows.append([dist - cut.margin_mm])
        else:
            rows.append([-cut.violation_mm(c, frame, problem.targets)])
    return np.concatenate([np.ravel(r) for r in rows])


def _objective(sensor: Sensor, pose, problem: Problem, eps_deg: float, mags=None) -> float:
    """The program's objective in um^2 (mean variance), from the paper's model.

    With ``mags = (s, u)`` the incidence magnitudes are the epigraph variables.
    """
    m = measure(sensor, pose, problem.targets, problem.normals)
    if mags is None:
        v = 1e6 * var_total(m.d_mm, m.alpha_deg, m.beta_deg, eps_deg)
    else:
        v = 1e6 * (var_d(m.d_mm) + C_ALPHA * np.exp(K_ALPHA * mags[0]) + C_BETA * np.exp(K_BETA * mags[1]))
    return float(np.mean(v))


def _epigraph_rows(sensor: Sensor, pose, problem: Problem, mags) -> np.ndarray:
    m = measure(sensor, pose, problem.targets, problem.normals)
    s, u = mags
    return np.concatenate([s - m.alpha_deg, s + m.alpha_deg, u - m.beta_deg, u + m.beta_deg,
                           sensor.alpha_max_deg - s, sensor.beta_max_deg - u, s, u])


def _perturbed(pose, z, scale_mm):
    rot = Rotation.from_euler("ZYZ", pose[3:6], degrees=True) * Rotation.from_rotvec(z[3:6])
    out = np.array(pose, dtype=float)
    out[:3] = pose[:3] + scale_mm * z[:3]
    out[3:6] = euler_zyz(rot.as_matrix())
    return out


@dataclass(frozen=True)
class Certificate:
    residual: float  #: |grad f - sum lambda_i grad g_i| at the best lambda >= 0, um^2 per unit
    gradient: float  #: |grad f|
    n_active: int
    min_slack: float  #: smallest constraint value (negative: violated)


def kkt_residual(sensor: Sensor, problem: Problem, pose, *, plane_tol_mm=0.5, eps_deg=0.01,
                 epigraph=False, active_tol=1e-4, step=1e-6) -> Certificate:
    """First-order optimality certificate of a pose for the sum objective.

    Variables: position offset in units of 205 mm and a rotation vector (rad)
    applied in the sensor frame; with ``epigraph`` also the incidence
    magnitudes ``s_k >= |alpha_k|``, ``u_k >= |beta_k|`` (degrees, set to
    ``|alpha_k|``, ``|beta_k|``), which makes the program smooth where an angle is 0.
    Gradients by central differences with ``step``.
    """
    pose = np.asarray(pose, dtype=float)
    L = 0.5 * (sensor.standoff_min_mm + sensor.standoff_max_mm)
    n = problem.n
    m0 = measure(sensor, pose, problem.targets, problem.normals)
    z0 = np.concatenate([np.zeros(6), np.abs(m0.alpha_deg), np.abs(m0.beta_deg)]) if epigraph else np.zeros(6)

    def evaluate(z):
        p = _perturbed(pose, z, L)
        if epigraph:
            mags = (z[6 : 6 + n], z[6 + n :])
            g = np.concatenate([_constraints(sensor, p, problem, plane_tol_mm), _epigraph_rows(sensor, p, problem, mags)])
            return _objective(sensor, p, problem, 0.0, mags), g
        return _objective(sensor, p, problem, eps_deg), _constraints(sensor, p, problem, plane_tol_mm)

    _, g0 = evaluate(z0)
    finite = np.isfinite(g0)
    active = finite & (g0 <= active_tol)
    grad_f = np.zeros(z0.size)
    jac = np.zeros((z0.size, int(active.sum())))
    for i in range(z0.size):
        e = np.zeros(z0.size)
        e[i] = step
        fp, gp = evaluate(z0 + e)
        fm, gm = evaluate(z0 - e)
        grad_f[i] = (fp - fm) / (2 * step)
        jac[i] = (gp[active] - gm[active]) / (2 * step)
    if jac.shape[1]:
        lam, res = nnls(jac, grad_f)
    else:
        res = float(np.linalg.norm(grad_f))
    return Certificate(float(res), float(np.linalg.norm(grad_f)), int(active.sum()), float(np.min(g0[finite])))
