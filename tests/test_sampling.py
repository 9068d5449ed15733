"""Tests of face areas, area-uniform sampling and face bounding boxes.

Truth: closed-form areas (cylinder, sphere octant, torus patch, planar
polygons), chi-square tests of uniformity over equal-area cells of a cylinder,
and analytic bounding boxes of trimmed patches.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from scanplan.errors import GeometryError
from scanplan.geometry import conversion
from scanplan.geometry.nurbs import NurbsSurface
from scanplan.geometry.sampling import face_area, face_bbox, face_hull_box, sample_face
from scanplan.geometry.trim import TrimmedDomain

S2 = np.sqrt(0.5)
RADIUS, HEIGHT = 20.0, 50.0


def quarter_cylinder(radius=RADIUS, height=HEIGHT):
    """Exact rational quarter cylinder about z (u: 0..1 over the quarter circle, v: 0..1 over the height)."""
    arc = np.array([[radius, 0.0], [radius, radius], [0.0, radius]])
    ctrl = np.zeros((3, 2, 3))
    ctrl[:, :, :2] = arc[:, None, :]
    ctrl[:, 1, 2] = height
    weights = np.array([[1.0, 1.0], [S2, S2], [1.0, 1.0]])
    return NurbsSurface(2, 1, [0, 0, 0, 1, 1, 1], [0, 0, 1, 1], ctrl, weights)


def sphere_octant(radius):
    """Biquadratic rational octant of a sphere, built from the tensor product of two quarter circles."""
    w = np.array([1.0, S2, 1.0])
    # meridian in the xz plane (x = r cos(lat), z = r sin(lat)), then rotated about z by the longitude arc
    meridian = np.array([[radius, 0.0], [radius, radius], [0.0, radius]])  # (rho, z)
    longitude = np.array([[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]])  # (cos, sin) control polygon
    ctrl = np.zeros((3, 3, 3))
    for i in range(3):
        for j in range(3):
            ctrl[i, j] = [longitude[i, 0] * meridian[j, 0], longitude[i, 1] * meridian[j, 0], meridian[j, 1]]
    return NurbsSurface(2, 2, [0, 0, 0, 1, 1, 1], [0, 0, 0, 1, 1, 1], ctrl, np.outer(w, w))


def circle(center, radius, n):
    t = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t)])


def regular_polygon_area(radius, n):
    return 0.5 * n * radius * radius * np.sin(2.0 * np.pi / n)


def test_quarter_cylinder_area():
    s = quarter_cylinder()
    area = face_area(s, TrimmedDomain.rectangle(0, 1, 0, 1))
    assert area == pytest.approx(0.5 * np.pi * RADIUS * HEIGHT, rel=2e-6)


@pytest.mark.parametrize("radius", [1.0, 30.0])
def test_sphere_octant_area(radius):
    s = sphere_octant(radius)
    assert face_area(s, TrimmedDomain.rectangle(0, 1, 0, 1)) == pytest.approx(0.5 * np.pi * radius**2, rel=2e-6)
    # the same from conversion's patch, parametrized by angles
    c = conversion.sphere_patch([1, 2, 3], radius, [0, 0, 1], [1, 0, 0], (0, np.pi / 2), (0, np.pi / 2))
    assert face_area(c, TrimmedDomain.rectangle(*c.domain)) == pytest.approx(0.5 * np.pi * radius**2, rel=2e-6)


def test_plane_with_circular_holes_area():
    # u axis 2 mm per unit: parameter areas scale by 2
    s = conversion.plane_patch([0, 0, 0], [2, 0, 0], [0, 1, 0], (0, 30), (0, 40))
    holes = (circle((8, 20), 5, 64)[::-1], circle((20, 12), 3, 300)[::-1])
    domain = TrimmedDomain(np.array([[0, 0], [30, 0], [30, 40], [0, 40]]), holes)
    expected = 2.0 * (30 * 40 - regular_polygon_area(5, 64) - regular_polygon_area(3, 300))
    assert face_area(s, domain) == pytest.approx(expected, rel=1e-9)


@pytest.mark.parametrize(
    "major,minor", [((0.0, np.pi), (0.0, 2 * np.pi)), ((0.3, 2.0), (-np.pi / 2, np.pi / 3))]
)
def test_torus_patch_area(major, minor):
    big, small = 40.0, 10.0
    s = conversion.torus_patch([0, 0, 0], [0, 0, 1], [1, 0, 0], big, small, major, minor)
    # dA = (R + r cos(phi)) r dtheta dphi
    alpha, (p0, p1) = major[1] - major[0], minor
    expected = small * alpha * (big * (p1 - p0) + small * (np.sin(p1) - np.sin(p0)))
    assert face_area(s, TrimmedDomain.rectangle(*s.domain)) == pytest.approx(expected, rel=2e-6)


def test_area_rtol_is_validated():
    with pytest.raises(GeometryError, match="rtol"):
        face_area(quarter_cylinder(), TrimmedDomain.rectangle(0, 1, 0, 1), rtol=0.0)


def chi_square_p(counts):
    expected = counts.sum() / counts.size
    stat = ((counts - expected) ** 2 / expected).sum()
    return chi2.sf(stat, counts.size - 1)


def cylinder_cells(xyz, n_angle=8, n_height=3):
    """Counts in equal-area cells: equal angle bins times equal height bins."""
    angle = np.arctan2(xyz[:, 1], xyz[:, 0])
    ia = np.clip((angle / (0.5 * np.pi) * n_angle).astype(int), 0, n_angle - 1)
    ih = np.clip((xyz[:, 2] / HEIGHT * n_height).astype(int), 0, n_height - 1)
    return np.bincount(ia * n_height + ih, minlength=n_angle * n_height)


def test_samples_uniform_by_area_on_cylinder():
    s = quarter_cylinder()
    domain = TrimmedDomain.rectangle(0, 1, 0, 1)
    uv, xyz = sample_face(s, domain, 60000, seed=11)
    assert uv.shape == (60000, 2) and xyz.shape == (60000, 3)
    np.testing.assert_allclose(np.hypot(xyz[:, 0], xyz[:, 1]), RADIUS, atol=1e-9)
    assert chi_square_p(cylinder_cells(xyz)) > 1e-3
    # the test has teeth: uniform in (u, v) is not uniform by area on this parametrization
    rng = np.random.default_rng(12)
    from scanplan.geometry.nurbs import surface_points

    uv_flat = rng.random((60000, 2))
    assert chi_square_p(cylinder_cells(surface_points(s, uv_flat[:, 0], uv_flat[:, 1]))) < 1e-6


def test_samples_respect_trims_and_seed():
    s = conversion.plane_patch([0, 0, 0], [1, 0, 0], [0, 1, 0], (0, 30), (0, 40))
    holes = (circle((8, 20), 5, 64)[::-1], circle((20, 12), 3, 32)[::-1])
    domain = TrimmedDomain(np.array([[0, 0], [30, 0], [30, 40], [0, 40]]), holes)
    uv, xyz = sample_face(s, domain, 5000, seed=3)
    assert domain.contains(uv).all()
    assert np.linalg.norm(uv - [8, 20], axis=1).min() >= 5 * np.cos(np.pi / 64)
    assert np.linalg.norm(uv - [20, 12], axis=1).min() >= 3 * np.cos(np.pi / 32)
    np.testing.assert_allclose(xyz[:, :2], uv, atol=1e-12)
    # fraction in the left half equals its area fraction
    left_area = 15 * 40 - regular_polygon_area(5, 64)
    total = 30 * 40 - regular_polygon_area(5, 64) - regular_polygon_area(3, 32)
    frac = np.mean(uv[:, 0] < 15)
    assert frac == pytest.approx(left_area / total, abs=4 * np.sqrt(0.25 / 5000))
    again, _ = sample_face(s, domain, 5000, seed=3)
    np.testing.assert_array_equal(uv, again)
    other, _ = sample_face(s, domain, 5000, seed=4)
    assert not np.array_equal(uv, other)


def test_sample_count_validation():
    s = quarter_cylinder()
    domain = TrimmedDomain.rectangle(0, 1, 0, 1)
    uv, xyz = sample_face(s, domain, 0, seed=1)
    assert uv.shape == (0, 2) and xyz.shape == (0, 3)
    for bad in (-1, 2.5, True):
        with pytest.raises(GeometryError, match="n must"):
            sample_face(s, domain, bad, seed=1)


@pytest.mark.parametrize("tol", [1e-2, 1e-4])
def test_bbox_of_trimmed_cylinder(tol):
    """Trimmed to the first half of the quarter circle (u <= 1/2 is 0..45 degrees by symmetry)."""
    s = quarter_cylinder()
    box = face_bbox(s, TrimmedDomain.rectangle(0, 0.5, 0.2, 0.6), tol)
    exact = np.array([RADIUS * S2, 0.0, 0.2 * HEIGHT, RADIUS, RADIUS * S2, 0.6 * HEIGHT])
    assert np.all(box[:3] <= exact[:3]) and np.all(box[3:] >= exact[3:])
    assert np.abs(box - exact).max() <= 1.0001 * tol
    # the control net would say y up to the radius
    assert box[4] < RADIUS - 1.0


def test_hull_box_holds_the_trimmed_face():
    """The quarter cylinder trimmed to u <= 1/2 (0..45 degrees): the sub-patch's control net is the end points and
    the middle point (R, R tan(22.5 deg)), so its box is the exact box, where the whole net reaches y = R."""
    s = quarter_cylinder()
    hull = face_hull_box(s, TrimmedDomain.rectangle(0, 0.5, 0.2, 0.6))
    exact = np.array([RADIUS * S2, 0.0, 0.2 * HEIGHT, RADIUS, RADIUS * S2, 0.6 * HEIGHT])
    np.testing.assert_allclose(hull, exact, atol=1e-6)  # the uv box is widened by 1e-9 of the domain
    assert np.all(hull[:3] <= exact[:3]) and np.all(hull[3:] >= exact[3:])
    assert s.control_points.reshape(-1, 3)[:, 1].max() == pytest.approx(RADIUS)
    # a trim reaching past the surface's domain (parameters beyond it evaluate clamped): the whole net's box
    wide = face_hull_box(s, TrimmedDomain.rectangle(-0.1, 1.1, 0.2, 0.6))
    net = s.control_points.reshape(-1, 3)
    np.testing.assert_allclose(wide[[0, 1, 3, 4]], [*net.min(axis=0)[:2], *net.max(axis=0)[:2]], atol=1e-12)


def test_bbox_of_sphere_octant_and_plate():
    r = 30.0
    box = face_bbox(sphere_octant(r), TrimmedDomain.rectangle(0, 1, 0, 1), 1e-3)
    np.testing.assert_allclose(box, [0, 0, 0, r, r, r], atol=1.0001e-3)
    s = conversion.plane_patch([0, 0, 7], [1, 0, 0], [0, 1, 0], (-50, 50), (-50, 50))
    disk = TrimmedDomain(circle((10, -5), 8, 16), (), 8 * (1 - np.cos(np.pi / 16)))
    box = face_bbox(s, disk, 1e-3)
    # a flat face: the exact box of the polygon (the face as its trim polyline bounds it)
    np.testing.assert_allclose(box, [2, -13, 7, 18, 3, 7], atol=1e-9)


@pytest.mark.parametrize("name", ["impeller.igs", "hammer.iges", "example_45_faces.iges", "sunglasses_lens.igs"])
def test_part_box_is_the_union_of_its_faces_boxes(name):
    """Second method: every face's box computed and united; the part's box, which skips the faces whose hull box
    cannot widen it, must equal it to the last bit. The hull boxes hold each face's sampled points (the impeller's
    trims reach past their surfaces' domains)."""
    import warnings
    from pathlib import Path

    from scanplan.cad.part import load_part

    path = Path(__file__).resolve().parents[1] / "data" / "parts" / name
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part, again = load_part(path), load_part(path)
    boxes = np.array([f.bbox_mm for f in again.faces])
    np.testing.assert_array_equal(part.bbox_mm, np.concatenate([boxes[:, :3].min(axis=0), boxes[:, 3:].max(axis=0)]))
    for face in part.faces:
        hull = face_hull_box(face.surface, face.domain)
        _, xyz = face.sample(64, seed=3)
        slack = 1e-9 * np.linalg.norm(hull[3:] - hull[:3])
        assert np.all(xyz >= hull[:3] - slack) and np.all(xyz <= hull[3:] + slack), face.id
