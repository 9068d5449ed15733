"""The surface planner on faces with known answers, checked by independent recomputation."""

import numpy as np
import pytest

from scanplan.geometry.nurbs import surface_normals
from scanplan.planning.options import PlanOptions
from scanplan.planning.surface import plan_face
from scanplan.sensor import load_sensor

from analytic_faces import cylinder_face, plane_face

SENSOR = load_sensor("nrcc")


def frame_of(pose):
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYZ", pose[3:6], degrees=True).as_matrix()


def independent_measure(pose, p, n):
    """d, |alpha|, |beta| of points seen while the sensor slides along its travel axis."""
    rot = frame_of(pose)
    t, s, b = rot[:, 0], rot[:, 1], rot[:, 2]
    c = pose[:3]
    c_shift = c + np.outer((p - c) @ t, t)
    ray = p - c_shift
    d = np.linalg.norm(ray, axis=1)
    rho = ray / d[:, None]

    def angle_in_plane(basis_a, basis_b):
        # angle between -rho and n projected on span(a, b)
        na = np.einsum("ij,ij->i", n, basis_a)
        nb = np.einsum("ij,ij->i", n, basis_b)
        ra = np.einsum("ij,ij->i", -rho, basis_a)
        rb = np.einsum("ij,ij->i", -rho, basis_b)
        return np.degrees(np.abs(np.arctan2(na * rb - nb * ra, na * ra + nb * rb)))

    # laser plane: span(s, b); plane of ray and travel: span(rho, t)
    sb = np.broadcast_to(s, p.shape)
    bb = np.broadcast_to(b, p.shape)
    tt = np.broadcast_to(t, p.shape)
    alpha = angle_in_plane(sb, bb)
    beta = angle_in_plane(rho, tt)
    fan = np.degrees(np.abs(np.arctan2(ray @ s, ray @ b)))
    return d, alpha, beta, fan


def check_plan(fp, face):
    """Every cell a viewpoint is credited with is measured within the sensor's limits."""
    assert fp.viewpoints, "no viewpoints"
    covered = fp.best_viewpoint >= 0
    for i, vp in enumerate(fp.viewpoints):
        mine = fp.best_viewpoint == i
        if not mine.any():
            continue
        p = fp.bitmap.points[mine]
        n = surface_normals(face.surface, fp.bitmap.uv[mine, 0], fp.bitmap.uv[mine, 1])
        d, alpha, beta, fan = independent_measure(vp.pose, p, n)
        assert d.min() >= SENSOR.standoff_min_mm - 1e-6 and d.max() <= SENSOR.standoff_max_mm + 1e-6
        assert alpha.max() <= SENSOR.alpha_max_deg + 1e-6
        assert beta.max() <= SENSOR.beta_max_deg + 1e-6
        assert fan.max() <= vp.pose[6] / 2 + 1e-6
        # the predicted variance is the model's at the independently measured geometry
        model = SENSOR.variance_mm2(d, alpha, beta)
        assert np.allclose(fp.best_variance_mm2[mine], model, rtol=1e-6)
    return covered


def test_flat_face_narrower_than_the_fan_takes_one_pass_at_best_standoff():
    face = plane_face(150.0, 40.0)
    # the paper's passes alone (no polishing stations)
    fp = plan_face(face, SENSOR, PlanOptions(reach="none", polish_rounds=0))
    covered = check_plan(fp, face)
    assert fp.share_meeting(None) >= 0.99
    assert {vp.pass_key for vp in fp.viewpoints} == {(0, 0)}
    # the laser line runs across the narrow side (sweep along y), the trajectory along x
    frame = fp.region_frames[0]
    assert abs(frame.e[1]) > 0.999
    # looking straight down, near the minimum of Var(d) shifted by the fan
    for vp in fp.viewpoints:
        b = frame_of(vp.pose)[:, 2]
        assert b[2] < -0.999
    assert covered.mean() >= 0.99


def test_polishing_a_flat_face_measures_its_fan_edges_nearer_the_fan_centre():
    face = plane_face(150.0, 40.0)
    plain = plan_face(face, SENSOR, PlanOptions(reach="none", polish_rounds=0))
    fp = plan_face(face, SENSOR, PlanOptions(reach="none"))
    check_plan(fp, face)
    assert fp.share_meeting(None) >= 0.99
    # the cells at the line's ends, about 6 degrees out in the fan, are more than 5 % above the sensor's
    # optimum; the stations laid on them bring every cell within 5 % of it, and none gets worse
    best = np.sqrt(SENSOR.variance_mm2(SENSOR.best_standoff_mm, 0.0, 0.0))
    assert np.sqrt(plain.best_variance_mm2).max() > 1.05 * best
    assert np.sqrt(fp.best_variance_mm2).max() <= 1.05 * best * (1 + 1e-9)
    assert np.all(fp.best_variance_mm2 <= plain.best_variance_mm2 * (1 + 1e-12))
    assert len(fp.viewpoints) > len(plain.viewpoints)


def test_flat_face_wider_than_the_fan_is_split_into_parallel_passes():
    face = plane_face(120.0, 150.0)
    fp = plan_face(face, SENSOR, PlanOptions(reach="none"))
    check_plan(fp, face)
    assert len({vp.pass_key for vp in fp.viewpoints}) >= 2
    assert fp.share_meeting(None) >= 0.99


def test_cylinder_is_swept_along_its_axis_with_normal_aligned_viewpoints():
    face = cylinder_face(60.0, 100.0)
    fp = plan_face(face, SENSOR, PlanOptions(reach="none"))
    check_plan(fp, face)
    assert fp.share_meeting(None) >= 0.99
    for frame in fp.region_frames:
        assert abs(frame.e[0]) > 0.99  # laser line along the axis (no incidence change along it)
    # every boresight points at the axis (the normal of a cylinder passes through it)
    for vp in fp.viewpoints:
        b = frame_of(vp.pose)[:, 2]
        c = vp.pose[:3]
        radial = np.array([0.0, c[1], c[2]])
        radial /= np.linalg.norm(radial)
        assert np.degrees(np.arccos(np.clip(-b @ radial, -1, 1))) < 12.0


def test_tilted_face_gets_tilted_viewpoints_and_same_accuracy():
    flat = plan_face(plane_face(100.0, 40.0), SENSOR, PlanOptions(reach="none"))
    tilted_face = plane_face(100.0, 40.0, tilt_deg=40.0, offset=(10.0, -5.0, 30.0))
    tilted = plan_face(tilted_face, SENSOR, PlanOptions(reach="none"))
    check_plan(tilted, tilted_face)
    # a rigid motion of the face does not change the predicted accuracy
    m_flat = np.average(flat.sigma_mm[np.isfinite(flat.sigma_mm)])
    m_tilt = np.average(tilted.sigma_mm[np.isfinite(tilted.sigma_mm)])
    assert m_tilt == pytest.approx(m_flat, rel=0.02)


def test_impossible_accuracy_is_a_reported_region_not_an_exception():
    face = plane_face(80.0, 40.0)
    floor = float(np.sqrt(SENSOR.variance_mm2(SENSOR.best_standoff_mm, 0.0, 0.0)))
    fp = plan_face(face, SENSOR, PlanOptions(reach="none", accuracy_sigma_mm=0.5 * floor, max_rounds=2))
    reasons = {u.reason for u in fp.uncovered}
    assert reasons == {"accuracy_unreachable"}
    assert sum(u.area_mm2 for u in fp.uncovered) == pytest.approx(fp.area_mm2, rel=1e-9)
    assert fp.share_meeting(0.5 * floor) == 0.0


def test_same_input_same_plan():
    face = cylinder_face(50.0, 80.0)
    a = plan_face(face, SENSOR, PlanOptions(reach="none"))
    b = plan_face(face, SENSOR, PlanOptions(reach="none"))
    assert len(a.viewpoints) == len(b.viewpoints)
    for va, vb in zip(a.viewpoints, b.viewpoints):
        assert np.array_equal(va.pose, vb.pose)


def test_cells_called_unreachable_are_not_met_by_a_tighter_plan():
    """A cell reported accuracy_unreachable at 3.7 um must not be measured within
    3.7 um by the plan for a tighter 3.5 um: that plan shows a pose exists. (Cells
    a region leaves once it has met its 99 % goal are reported not_covered.)"""
    import warnings
    from pathlib import Path

    from scanplan.cad.part import load_part

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part(Path(__file__).resolve().parents[1] / "data" / "parts" / "sunglasses_lens.igs")
    face = part.face(9)
    tight = plan_face(face, SENSOR, PlanOptions(reach="none", accuracy_sigma_mm=0.0035, occlusion=False))
    loose = plan_face(face, SENSOR, PlanOptions(reach="none", accuracy_sigma_mm=0.0037, occlusion=False))
    assert np.array_equal(tight.bitmap.uv, loose.bitmap.uv)
    unreachable = loose.reason == "accuracy_unreachable"
    met_by_tight = tight.best_variance_mm2 <= 0.0037**2
    assert not np.any(unreachable & met_by_tight)
    assert loose.digitizable_share_meeting(0.0037) >= 0.99
