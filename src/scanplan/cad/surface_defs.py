"""Exact descriptions of IGES surfaces (:class:`SurfaceDef` and one subclass per kind).

:func:`scanplan.cad.surfaces.decode_surface` builds them.  A surface definition
knows three parametrizations and the exact maps between them:

* its *analytic* parameters, chosen per kind (an angle in radians and a height in
  file units for a cylinder, the B-spline parameters for a 128, ...): the ones
  :meth:`~SurfaceDef.points` evaluates and :meth:`~SurfaceDef.analytic_parameters`
  inverts;
* the entity's own *IGES* parameter space, the one a 142's parameter-space curve or
  a 508 loop's parameter curve is written in: :meth:`~SurfaceDef.from_iges_parameters`
  maps it to the analytic parameters (this is where each entity's parametrization
  convention lives);
* the parameters of the exact NURBS of :meth:`~SurfaceDef.to_nurbs`, reached from
  the analytic ones by the returned :class:`UvMap` (affine where a direction is
  polynomial, the tangent-half-angle relation of
  :func:`scanplan.geometry.conversion.angle_to_nurbs_parameter` in a circular one).

Coordinates stay in the file's model units.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from scanplan.cad.parametrization import IgesCurve, arc_length_inverse
from scanplan.cad.transforms import apply_transform
from scanplan.errors import GeometryError
from scanplan.geometry import conversion
from scanplan.geometry.nurbs import NurbsCurve, NurbsSurface, curve_points, surface_points
from scanplan.geometry.projection import closest_point_on_curve, closest_point_on_surface
from scanplan.geometry.refine import extract_curve

__all__ = [
    "UvMap", "SurfaceDef", "BSplineSurfaceDef", "PlaneDef", "CylinderDef", "ConeDef", "SphereDef", "TorusDef",
    "RevolutionDef", "TabulatedCylinderDef", "RuledDef",
]

_TWO_PI = 2.0 * np.pi
_DEG = np.pi / 180.0
_INF = float("inf")
#: how far (relative to its extent) a generatrix's control polygon may leave the half-plane through the
#: axis for the closed-form inverse of a surface of revolution
_MERIDIAN_RTOL = 1e-12


@dataclass(frozen=True)
class _AxisMap:
    """A one-dimensional exact map: affine ``y = offset + scale x`` or circular.

    A circular map sends an angle to the NURBS parameter of a circular direction
    built over ``[angle0, angle1]`` (``conversion.angle_to_nurbs_parameter``).
    """

    kind: str  # "affine" or "circular"
    a: float = 0.0  # offset, or angle0
    b: float = 1.0  # scale, or angle1
    inverted: bool = False

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if self.kind == "affine":
            return (x - self.a) / self.b if self.inverted else self.a + self.b * x
        if self.inverted:
            return conversion.nurbs_parameter_to_angle(x, self.a, self.b)
        return conversion.angle_to_nurbs_parameter(x, self.a, self.b)

    def inverse(self) -> _AxisMap:
        return _AxisMap(self.kind, self.a, self.b, not self.inverted)


_IDENTITY_AXIS = _AxisMap("affine")


@dataclass(frozen=True)
class UvMap:
    """Exact map from a surface's analytic parameters to those of its NURBS (or back).

    Call it on ``(m, 2)`` parameters; :attr:`inverse` is the map the other way.
    """

    u: _AxisMap = _IDENTITY_AXIS
    v: _AxisMap = _IDENTITY_AXIS

    def __call__(self, uv: np.ndarray) -> np.ndarray:
        uv = _uv_array(uv, "UvMap")
        return np.column_stack([self.u(uv[:, 0]), self.v(uv[:, 1])])

    @property
    def inverse(self) -> UvMap:
        """The map from NURBS parameters back to analytic ones."""
        return UvMap(self.u.inverse(), self.v.inverse())


def _uv_array(uv: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(uv, dtype=float)
    arr = arr.reshape(1, 2) if arr.shape == (2,) else arr
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise GeometryError(f"{what}: expected (m, 2) parameters, got shape {np.shape(uv)}")
    return arr


def _points_array(points: np.ndarray, what: str) -> np.ndarray:
    arr = np.asarray(points, dtype=float)
    arr = arr.reshape(1, 3) if arr.shape == (3,) else arr
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise GeometryError(f"{what}: expected (m, 3) points, got shape {np.shape(points)}")
    return arr


def _bounds_tuple(bounds, what: str) -> tuple[float, float, float, float]:
    try:
        b = tuple(float(x) for x in bounds)
    except (TypeError, ValueError) as exc:
        raise GeometryError(f"{what}: expected bounds (u0, u1, v0, v1), got {bounds!r}") from exc
    if len(b) != 4 or not all(np.isfinite(b)) or not (b[0] < b[1] and b[2] < b[3]):
        raise GeometryError(f"{what}: expected finite bounds with u0 < u1 and v0 < v1, got {bounds!r}")
    return b




@dataclass(frozen=True, eq=False)
class SurfaceDef:
    """Base of the exact surface descriptions (one frozen dataclass per kind).

    Attributes
    ----------
    de : int
        DE number of the surface entity.
    entity_type : int
    matrix : (4, 4) float
        The entity's transformation (definition space to model space).
    """

    de: int
    entity_type: int
    matrix: np.ndarray = field(repr=False)

    #: Periods of the analytic parameters (None when not periodic).
    period_u: float | None = field(default=None, init=False)
    period_v: float | None = field(default=None, init=False)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """Natural analytic parameter bounds ``(u0, u1, v0, v1)`` (+-inf where unbounded)."""
        raise NotImplementedError

    def points(self, uv: np.ndarray) -> np.ndarray:
        """Exact model-space points at analytic parameters, (m, 2) -> (m, 3), file units."""
        uv = _uv_array(uv, f"{type(self).__name__}.points")
        return apply_transform(self.matrix, self._local_points(uv))

    def analytic_parameters(self, points: np.ndarray) -> np.ndarray:
        """Analytic parameters of model-space points on (or near) the surface, (m, 3) -> (m, 2)."""
        pts = _points_array(points, f"{type(self).__name__}.analytic_parameters")
        return self._local_parameters(apply_transform(self._inverse_matrix, pts))

    def projection_target(self) -> tuple[NurbsSurface, tuple | None, object] | None:
        """``(surface, bounds, map)`` where :meth:`analytic_parameters` is a closest-point search.

        It is then ``map(closest_point_on_surface(surface, points, bounds=bounds)[0])``
        (``map`` None for none), which lets the loader run those of many faces
        together (:func:`scanplan.geometry.projection.closest_points_on_surfaces`).
        None where the inverse is in closed form.
        """
        return None

    def from_iges_parameters(self, uv: np.ndarray) -> np.ndarray:
        """Map the entity's own IGES parameters (of 142 and 508 curves) to analytic ones, (m, 2)."""
        raise GeometryError(f"surface entity type {self.entity_type} (DE {self.de}) has no IGES parameter space")

    def to_nurbs(self, bounds: tuple[float, float, float, float] | None = None) -> tuple[NurbsSurface, UvMap]:
        """An exact NURBS over analytic parameter bounds, and the map to its parameters.

        Parameters
        ----------
        bounds : (u0, u1, v0, v1), optional
            Analytic parameter box to cover; default :attr:`bounds` (an error when
            unbounded).  Angle ranges may exceed the natural bounds by whole turns
            but span at most 2 pi.

        Returns
        -------
        surface : NurbsSurface
            Model space, file units.
        uv_map : UvMap
            Analytic (m, 2) -> NURBS (m, 2) parameters; ``uv_map.inverse`` the way back.
        """
        what = f"{type(self).__name__}.to_nurbs"
        if bounds is None:
            if not all(np.isfinite(self.bounds)):
                raise GeometryError(f"{what}: surface DE {self.de} is unbounded; give explicit bounds")
            bounds = self.bounds
        local, uv_map = self._local_nurbs(_bounds_tuple(bounds, what))
        if not np.array_equal(self.matrix, np.eye(4)):
            local = local.transformed(self.matrix)
        return local, uv_map

    # -- to be provided by the analytic kinds -------------------------------

    def _local_points(self, uv: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _local_parameters(self, points: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def _local_nurbs(self, bounds: tuple[float, float, float, float]) -> tuple[NurbsSurface, UvMap]:
        raise NotImplementedError

    @cached_property
    def _inverse_matrix(self) -> np.ndarray:
        return np.linalg.inv(self.matrix)


def _angle_span(a0: float, a1: float, what: str) -> None:
    if a1 - a0 > _TWO_PI * (1 + 1e-12):
        raise GeometryError(f"{what}: an angle range spans at most 2 pi, got [{a0}, {a1}]")




@dataclass(frozen=True, eq=False)
class PlaneDef(SurfaceDef):
    """Plane ``S(u, v) = O + u U + v V`` (108 Plane, 190 Plane Surface).

    Attributes
    ----------
    origin, u_axis, v_axis : (3,) float
        Definition space (before :attr:`matrix`); unit, orthogonal axes.
    parametrized : bool
        True for a 190 form 1, whose IGES parameters are ``(u, v)`` themselves.
    boundary : int
        For a bounded 108 (forms 1 and -1), the DE of its closed boundary curve; 0
        otherwise.
    natural_bounds : (4,) float
        +-inf, or the box of the boundary curve's control points.
    """

    origin: np.ndarray = None
    u_axis: np.ndarray = None
    v_axis: np.ndarray = None
    parametrized: bool = False
    boundary: int = 0
    natural_bounds: tuple[float, float, float, float] = (-_INF, _INF, -_INF, _INF)

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        return self.natural_bounds

    def from_iges_parameters(self, uv: np.ndarray) -> np.ndarray:
        if not self.parametrized:
            raise GeometryError(
                f"plane DE {self.de} (type {self.entity_type}, form {'0' if self.entity_type == 190 else 'any'}) "
                "is not parametrized in IGES; use model-space curves"
            )
        return _uv_array(uv, "PlaneDef.from_iges_parameters").copy()

    def _local_points(self, uv):
        return self.origin + uv[:, :1] * self.u_axis + uv[:, 1:] * self.v_axis

    def _local_parameters(self, points):
        return conversion.plane_parameters(points, self.origin, self.u_axis, self.v_axis)

    def _local_nurbs(self, bounds):
        surface = conversion.plane_patch(self.origin, self.u_axis, self.v_axis, bounds[:2], bounds[2:])
        return surface, UvMap()


@dataclass(frozen=True, eq=False)
class _AxialDef(SurfaceDef):
    """A surface with a location, an axis and a reference direction (192-198)."""

    location: np.ndarray = None
    axis: np.ndarray = None
    ref_dir: np.ndarray = None
    form: int = 1

    def __post_init__(self) -> None:
        object.__setattr__(self, "period_u", _TWO_PI)

    @property
    def _frame(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(X, Y, Z)``: reference direction, ``Z x X`` and the axis (orthonormal)."""
        return self.ref_dir, np.cross(self.axis, self.ref_dir), self.axis

    def _require_form1(self) -> None:
        if self.form != 1:
            raise GeometryError(
                f"surface DE {self.de} (type {self.entity_type}) is form 0, not parametrized in IGES; "
                "use model-space curves"
            )


@dataclass(frozen=True, eq=False)
class CylinderDef(_AxialDef):
    """Right Circular Cylindrical Surface (Type 192); analytic ``(angle rad, height)``.

    ``S(a, h) = L + r (cos a X + sin a Y) + h Z`` with ``Z`` the axis, ``X`` the
    reference direction made orthogonal to it and ``Y = Z x X``.
    """

    radius: float = 1.0

    @property
    def bounds(self):
        return (0.0, _TWO_PI, -_INF, _INF)

    def from_iges_parameters(self, uv):
        self._require_form1()
        uv = _uv_array(uv, "CylinderDef.from_iges_parameters")
        return np.column_stack([uv[:, 0] * _DEG, uv[:, 1]])

    def _local_points(self, uv):
        x, y, z = self._frame
        a = uv[:, :1]
        return self.location + self.radius * (np.cos(a) * x + np.sin(a) * y) + uv[:, 1:] * z

    def _local_parameters(self, points):
        return conversion.cylinder_parameters(points, self.location, self.axis, self.ref_dir)

    def _local_nurbs(self, bounds):
        _angle_span(bounds[0], bounds[1], "CylinderDef.to_nurbs")
        surface = conversion.cylinder_patch(
            self.location, self.axis, self.ref_dir, self.radius, bounds[:2], bounds[2:]
        )
        return surface, UvMap(_AxisMap("circular", bounds[0], bounds[1]))


@dataclass(frozen=True, eq=False)
class ConeDef(_AxialDef):
    """Right Circular Conical Surface (Type 194); analytic ``(angle rad, height along the axis)``.

    ``S(a, h) = L + (r + h tan s) (cos a X + sin a Y) + h Z``, ``s`` the semi-angle;
    heights below the apex ``-r / tan s`` are outside the surface.
    """

    radius: float = 0.0
    semi_angle: float = 0.25 * np.pi  # rad

    @property
    def bounds(self):
        return (0.0, _TWO_PI, -self.radius / np.tan(self.semi_angle), _INF)

    def from_iges_parameters(self, uv):
        self._require_form1()
        uv = _uv_array(uv, "ConeDef.from_iges_parameters")
        return np.column_stack([uv[:, 0] * _DEG, uv[:, 1] * np.cos(self.semi_angle)])

    def _local_points(self, uv):
        x, y, z = self._frame
        a, h = uv[:, :1], uv[:, 1:]
        return self.location + (self.radius + h * np.tan(self.semi_angle)) * (np.cos(a) * x + np.sin(a) * y) + h * z

    def _local_parameters(self, points):
        return conversion.cone_parameters(points, self.location, self.axis, self.ref_dir)

    def _local_nurbs(self, bounds):
        _angle_span(bounds[0], bounds[1], "ConeDef.to_nurbs")
        h0 = max(bounds[2], self.bounds[2])
        if not bounds[3] > h0:
            raise GeometryError(f"ConeDef.to_nurbs: the height range {bounds[2:]} lies beyond the apex")
        surface = conversion.cone_patch(
            self.location, self.axis, self.ref_dir, self.radius, self.semi_angle, bounds[:2], (h0, bounds[3])
        )
        return surface, UvMap(_AxisMap("circular", bounds[0], bounds[1]))


@dataclass(frozen=True, eq=False)
class SphereDef(_AxialDef):
    """Spherical Surface (Type 196); analytic ``(longitude, latitude)`` in radians."""

    radius: float = 1.0

    @property
    def bounds(self):
        return (0.0, _TWO_PI, -0.5 * np.pi, 0.5 * np.pi)

    def from_iges_parameters(self, uv):
        self._require_form1()
        return _uv_array(uv, "SphereDef.from_iges_parameters") * _DEG

    def _local_points(self, uv):
        x, y, z = self._frame
        a, b = uv[:, :1], uv[:, 1:]
        return self.location + self.radius * (np.cos(b) * (np.cos(a) * x + np.sin(a) * y) + np.sin(b) * z)

    def _local_parameters(self, points):
        return conversion.sphere_parameters(points, self.location, self.axis, self.ref_dir)

    def _local_nurbs(self, bounds):
        _angle_span(bounds[0], bounds[1], "SphereDef.to_nurbs")
        b0, b1 = max(bounds[2], -0.5 * np.pi), min(bounds[3], 0.5 * np.pi)
        surface = conversion.sphere_patch(self.location, self.radius, self.axis, self.ref_dir, bounds[:2], (b0, b1))
        return surface, UvMap(_AxisMap("circular", bounds[0], bounds[1]), _AxisMap("circular", b0, b1))


@dataclass(frozen=True, eq=False)
class TorusDef(_AxialDef):
    """Toroidal Surface (Type 198); analytic ``(major angle, minor angle)`` in radians.

    ``S(a, b) = L + (R + r cos b)(cos a X + sin a Y) + r sin b Z``.
    """

    major_radius: float = 2.0
    minor_radius: float = 1.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "period_u", _TWO_PI)
        object.__setattr__(self, "period_v", _TWO_PI)

    @property
    def bounds(self):
        return (0.0, _TWO_PI, 0.0, _TWO_PI)

    def from_iges_parameters(self, uv):
        self._require_form1()
        uv = _uv_array(uv, "TorusDef.from_iges_parameters")
        return np.column_stack([(360.0 - uv[:, 1]) * _DEG, uv[:, 0] * _DEG])

    def _local_points(self, uv):
        x, y, z = self._frame
        a, b = uv[:, :1], uv[:, 1:]
        ring = self.major_radius + self.minor_radius * np.cos(b)
        return self.location + ring * (np.cos(a) * x + np.sin(a) * y) + self.minor_radius * np.sin(b) * z

    def _local_parameters(self, points):
        return conversion.torus_parameters(points, self.location, self.axis, self.ref_dir, self.major_radius)

    def _local_nurbs(self, bounds):
        _angle_span(bounds[0], bounds[1], "TorusDef.to_nurbs")
        _angle_span(bounds[2], bounds[3], "TorusDef.to_nurbs")
        surface = conversion.torus_patch(
            self.location, self.axis, self.ref_dir, self.major_radius, self.minor_radius, bounds[:2], bounds[2:]
        )
        return surface, UvMap(_AxisMap("circular", bounds[0], bounds[1]), _AxisMap("circular", bounds[2], bounds[3]))




@dataclass(frozen=True, eq=False)
class BSplineSurfaceDef(SurfaceDef):
    """Rational B-Spline Surface (Type 128): analytic = IGES = B-spline parameters.

    Attributes
    ----------
    surface : NurbsSurface
        The whole surface, model space.
    natural_bounds : (4,) float
        The entity's U0 U1 V0 V1.
    """

    surface: NurbsSurface = None
    natural_bounds: tuple[float, float, float, float] = None

    @property
    def bounds(self):
        return self.natural_bounds

    def points(self, uv):
        uv = _uv_array(uv, "BSplineSurfaceDef.points")
        return surface_points(self.surface, uv[:, 0], uv[:, 1])

    def analytic_parameters(self, points):
        pts = _points_array(points, "BSplineSurfaceDef.analytic_parameters")
        return closest_point_on_surface(self.surface, pts, bounds=self.natural_bounds)[0]

    def projection_target(self):
        """``(surface, bounds, None)``: :meth:`analytic_parameters` is the closest point on the
        B-spline within its natural bounds (no map after it)."""
        return self.surface, self.natural_bounds, None

    def from_iges_parameters(self, uv):
        return _uv_array(uv, "BSplineSurfaceDef.from_iges_parameters").copy()

    def to_nurbs(self, bounds=None):
        """The whole surface and the identity map.

        Bounds may overshoot the surface's domain by 1e-3 of its extent (exporters
        write trimming curves that far outside); the surface is not extended.
        """
        if bounds is not None:
            b = _bounds_tuple(bounds, "BSplineSurfaceDef.to_nurbs")
            d = self.surface.domain
            su, sv = 1e-3 * (d[1] - d[0]), 1e-3 * (d[3] - d[2])
            if b[0] < d[0] - su or b[1] > d[1] + su or b[2] < d[2] - sv or b[3] > d[3] + sv:
                raise GeometryError(f"BSplineSurfaceDef.to_nurbs: bounds {b} exceed the surface domain {d}")
        return self.surface, UvMap()


@dataclass(frozen=True, eq=False)
class _CurveBuiltDef(SurfaceDef):
    """A surface built from curves (120, 122, 118), held in definition space before :attr:`matrix`.

    Model-space points are projected onto the exact NURBS over the natural bounds
    (Newton, :func:`scanplan.geometry.projection.closest_point_on_surface`) and mapped
    back to analytic parameters; a surface of revolution whose generatrix lies in a
    half-plane through its axis does it in closed form (:meth:`RevolutionDef._local_parameters`).
    """

    natural_bounds: tuple[float, float, float, float] = None

    @property
    def bounds(self):
        return self.natural_bounds

    @cached_property
    def _natural(self) -> tuple[NurbsSurface, UvMap]:
        return self.to_nurbs()

    def analytic_parameters(self, points):
        pts = _points_array(points, f"{type(self).__name__}.analytic_parameters")
        surface, uv_map = self._natural
        return uv_map.inverse(closest_point_on_surface(surface, pts)[0])

    def projection_target(self):
        """``(surface, None, map)``: :meth:`analytic_parameters` is the closest point on the
        natural NURBS, then its parameters mapped back to analytic ones."""
        surface, uv_map = self._natural
        return surface, None, uv_map.inverse


@dataclass(frozen=True, eq=False)
class RevolutionDef(_CurveBuiltDef):
    """Surface of Revolution (Type 120); analytic ``(s, angle)``.

    ``s`` is the parameter of the generatrix's pieces joined into one curve
    (:attr:`IgesCurve.joined`); the angle, in radians, turns it counter-clockwise
    about :attr:`axis_dir` through :attr:`axis_point` (definition space).
    """

    generatrix: IgesCurve = None
    axis_point: np.ndarray = None
    axis_dir: np.ndarray = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "period_v", _TWO_PI)

    def from_iges_parameters(self, uv):
        uv = _uv_array(uv, "RevolutionDef.from_iges_parameters")
        return np.column_stack([self.generatrix.joined_parameters(uv[:, 0]), uv[:, 1]])

    def _local_points(self, uv):
        curve = self.generatrix.joined[0]
        base = curve_points(curve, np.clip(uv[:, 0], *curve.domain))
        return conversion.rotate_about_axis(base, self.axis_point, self.axis_dir, uv[:, 1])

    @cached_property
    def _meridian(self) -> np.ndarray | None:
        """The unit direction from the axis toward the generatrix, where the generatrix lies in
        one half-plane bounded by the axis (its control polygon to ``_MERIDIAN_RTOL`` of its
        extent, and with it the curve); None where it does not."""
        curve = self.generatrix.joined[0]
        z = self.axis_dir / np.linalg.norm(self.axis_dir)
        rel = curve.control_points - self.axis_point
        radial = rel - np.outer(rel @ z, z)
        rho = np.linalg.norm(radial, axis=1)
        slack = _MERIDIAN_RTOL * max(float(np.abs(rel).max()), 1e-300)
        far = int(np.argmax(rho))
        if not rho[far] > slack:
            return None
        x = radial[far] / rho[far]
        if np.abs(radial @ np.cross(z, x)).max() > slack or (radial @ x).min() < -slack:
            return None
        return x

    @cached_property
    def _generatrix_circle(self):
        """:func:`scanplan.geometry.conversion.circle_of_arc` of the generatrix (None unless a circular arc)."""
        return conversion.circle_of_arc(self.generatrix.joined[0])

    def analytic_parameters(self, points):
        """In closed form where the generatrix lies in a half-plane through the axis
        (:meth:`_local_parameters`), else the closest point on the natural NURBS."""
        if self._meridian is None:
            return super().analytic_parameters(points)
        return SurfaceDef.analytic_parameters(self, points)

    def projection_target(self):
        return None if self._meridian is not None else super().projection_target()

    def _local_parameters(self, points):
        """``(s, angle)`` of the closest surface points, for a generatrix in one half-plane.

        Turned about the axis, a generatrix point at radius ``rho_g`` and height ``h_g``
        comes nearest to a point at ``(rho, h)`` in the point's own half-plane, at distance
        ``|(rho - rho_g, h - h_g)|``.  So the angle is the point's angle from the
        generatrix's half-plane (:func:`scanplan.geometry.conversion.revolution_parameters`,
        taken in the turn that centres the sweep's gap on its ends), and ``s`` that of the
        closest generatrix point to the point turned into that half-plane: in closed form
        on a straight segment and a circular arc, else by
        :func:`scanplan.geometry.projection.closest_point_on_curve`.
        """
        s0, s1, a0, a1 = self.natural_bounds
        z = self.axis_dir / np.linalg.norm(self.axis_dir)
        angle, h, rho = conversion.revolution_parameters(
            points, self.axis_point, z, self._meridian, a0 - 0.5 * (_TWO_PI - (a1 - a0))
        ).T
        profile = self.axis_point + np.outer(h, z) + np.outer(rho, self._meridian)
        curve = self.generatrix.joined[0]
        if curve.degree == 1 and curve.weights.size == 2 and curve.weights[0] == curve.weights[1]:
            a, b = curve.control_points
            t0, t1 = curve.domain
            s = t0 + (t1 - t0) * ((profile - a) @ (b - a) / ((b - a) @ (b - a)))
        elif self._generatrix_circle is not None:
            s = conversion.circular_arc_parameters(profile, self._generatrix_circle, *curve.domain)
        else:
            s = closest_point_on_curve(curve, profile, bounds=(s0, s1))[0]
        return np.column_stack([np.clip(s, s0, s1), angle])

    def _local_nurbs(self, bounds):
        _angle_span(bounds[2], bounds[3], "RevolutionDef.to_nurbs")
        gen = _restrict(self.generatrix.joined[0], bounds[0], bounds[1], "RevolutionDef.to_nurbs")
        surface = conversion.revolution_surface(gen, self.axis_point, self.axis_dir, bounds[2], bounds[3])
        return surface, UvMap(v=_AxisMap("circular", bounds[2], bounds[3]))


@dataclass(frozen=True, eq=False)
class TabulatedCylinderDef(_CurveBuiltDef):
    """Tabulated Cylinder (Type 122); analytic ``(s, v)``: ``S = C(s) + v d`` (definition space).

    ``s`` is the parameter of the directrix's joined pieces, ``d`` the terminate
    point of the generatrix minus the directrix's start, ``v`` in [0, 1].
    """

    directrix: IgesCurve = None
    direction: np.ndarray = None

    def from_iges_parameters(self, uv):
        uv = _uv_array(uv, "TabulatedCylinderDef.from_iges_parameters")
        return np.column_stack([self.directrix.relative_parameters(uv[:, 0]), uv[:, 1]])

    def _local_points(self, uv):
        curve = self.directrix.joined[0]
        return curve_points(curve, np.clip(uv[:, 0], *curve.domain)) + uv[:, 1:] * self.direction

    def _local_nurbs(self, bounds):
        curve = _restrict(self.directrix.joined[0], bounds[0], bounds[1], "TabulatedCylinderDef.to_nurbs")
        return conversion.extrusion_surface(curve, self.direction, bounds[2:]), UvMap()


@dataclass(frozen=True, eq=False)
class RuledDef(_CurveBuiltDef):
    """Ruled Surface (Type 118); analytic = NURBS parameters ``(s, v)`` in [0, 1]^2.

    ``S(s, v) = (1 - v) A(s) + v B(s)`` (:func:`scanplan.geometry.conversion.ruled_surface`,
    rails made compatible over [0, 1]); the IGES ``u`` maps to ``s`` through the
    first rail: relative IGES parameter (form 1) or relative arc length (form 0,
    :attr:`arc_table` of :func:`scanplan.cad.parametrization.relative_arc_length`).
    """

    surface: NurbsSurface = None
    rail: IgesCurve = None
    form: int = 0
    arc_table: tuple[np.ndarray, np.ndarray] | None = None

    def from_iges_parameters(self, uv):
        uv = _uv_array(uv, "RuledDef.from_iges_parameters")
        curve = self.rail.joined[0]
        if self.form == 1:
            lo, hi = curve.domain
            s = (self.rail.relative_parameters(uv[:, 0]) - lo) / (hi - lo)
        else:
            s = arc_length_inverse(curve, self.arc_table, uv[:, 0])
        return np.column_stack([s, uv[:, 1]])

    def _local_points(self, uv):
        st = np.clip(uv, 0.0, 1.0)
        return surface_points(self.surface, st[:, 0], st[:, 1])

    def _local_nurbs(self, bounds):
        if bounds[0] < -1e-9 or bounds[1] > 1 + 1e-9 or bounds[2] < -1e-9 or bounds[3] > 1 + 1e-9:
            raise GeometryError(f"RuledDef.to_nurbs: bounds {bounds} exceed [0, 1] x [0, 1]")
        return self.surface, UvMap()


def _restrict(curve: NurbsCurve, s0: float, s1: float, what: str) -> NurbsCurve:
    lo, hi = curve.domain
    slack = 1e-9 * (hi - lo)
    if s0 < lo - slack or s1 > hi + slack:
        raise GeometryError(f"{what}: the curve parameter range [{s0}, {s1}] exceeds its domain [{lo}, {hi}]")
    s0, s1 = max(s0, lo), min(s1, hi)
    return curve if s0 - lo <= slack and hi - s1 <= slack else extract_curve(curve, s0, s1)
