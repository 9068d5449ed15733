"""geomdl (an independent NURBS implementation) as the reference evaluator of curves and surfaces."""

import numpy as np
from geomdl import NURBS

from scanplan.geometry.nurbs import NurbsCurve, NurbsSurface


def gd_curve_points(curve: NurbsCurve, t: np.ndarray) -> np.ndarray:
    """Points (m, dim) of the curve at parameters (m,), evaluated by geomdl."""
    g = NURBS.Curve(normalize_kv=False)
    g.degree = curve.degree
    g.ctrlptsw = np.column_stack([curve.control_points * curve.weights[:, None], curve.weights]).tolist()
    g.knotvector = curve.knots.tolist()
    return np.array(g.evaluate_list(np.asarray(t, dtype=float).tolist()))


def gd_surface_points(surface: NurbsSurface, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Points (m, 3) of the surface at parameters (m,) and (m,), evaluated by geomdl."""
    g = NURBS.Surface(normalize_kv=False)
    g.degree_u, g.degree_v = surface.degree_u, surface.degree_v
    g.ctrlpts_size_u, g.ctrlpts_size_v = surface.weights.shape
    w = surface.weights[..., None]
    g.ctrlptsw = np.concatenate([surface.control_points * w, w], axis=2).reshape(-1, 4).tolist()
    g.knotvector_u = surface.knots_u.tolist()
    g.knotvector_v = surface.knots_v.tolist()
    return np.array(g.evaluate_list(np.column_stack([u, v]).tolist()))
