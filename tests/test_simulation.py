"""Scan simulation: points against analytic ray-plane and ray-cylinder intersections,
noise against the paper's variance law, trims and neighbouring faces, range images,
PLY clouds and the simulate command.

Truth: closed-form intersections, incidence angles derived in the test from the
ray and the analytic normal, the paper's dispersions as written in
``problems.py``, projections on the exact surface, Pillow and trimesh as
independent PNG and PLY readers and writers.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import trimesh

import problems as pr
from scanplan.accuracy import laser_rays
from scanplan.cloud import PointCloud, read_cloud, write_cloud
from scanplan.errors import PlanningError, ScanplanError
from scanplan.frames import rotation_zyz, viewpoint_frames
from scanplan.geometry.nurbs import NurbsSurface
from scanplan.geometry.projection import closest_point_on_surface
from scanplan.geometry.trim import TrimmedDomain
from scanplan.sensor import load_sensor
from scanplan.range_images import range_images, write_range_images
from scanplan.simulation import SimulationOptions, profile_offsets, simulate_scans

from analytic_faces import FakeFace, grid_mesh, z_plane_face


def cylinder_face(face_id=2, radius=80.0, length=100.0):
    """x = R sin(a), z = R cos(a) for a in [-45, 45] degrees, y in [-L/2, L/2]; exact rational quadratic."""
    h = np.radians(45.0)
    pts = [(-radius * np.sin(h), radius * np.cos(h)), (0.0, radius / np.cos(h)), (radius * np.sin(h), radius * np.cos(h))]
    ctrl = np.array([[[x, y, z] for y in (-length / 2, length / 2)] for x, z in pts])
    weights = np.array([[1.0, 1.0], [np.cos(h)] * 2, [1.0, 1.0]])
    surf = NurbsSurface(2, 1, [0, 0, 0, 1, 1, 1], [0, 0, 1, 1], ctrl, weights)
    return FakeFace(face_id, surf, TrimmedDomain.rectangle(0, 1, 0, 1))


def pose(x, y, h, phi=0.0, theta=180.0, psi=0.0):
    from scanplan.frames import euler_zyz

    return np.array([x, y, h, *euler_zyz(rotation_zyz(phi, theta, psi)), 16.0])


@pytest.fixture(scope="module")
def nrcc():
    return load_sensor("nrcc")


def incidence_truth(sim, normals, poses):
    """|alpha|, |beta| of each point from its ray and its analytic normal (rays lie in the laser plane).

    The normal splits into a part along the travel axis t and a part n_p in the
    laser plane: |alpha| is the angle between -ray and n_p, tan|beta| = |n.t| / (-n.ray).
    """
    beam = sim.exact_mm - sim.cloud.sensor_mm
    beam /= np.linalg.norm(beam, axis=1, keepdims=True)
    n = np.where((np.sum(normals * beam, axis=1) > 0)[:, None], -normals, normals)
    t = viewpoint_frames(poses)[sim.viewpoint][:, :, 0]
    n_t = np.sum(n * t, axis=1)
    n_p = n - n_t[:, None] * t
    cos_a = np.sum(n_p * -beam, axis=1) / np.linalg.norm(n_p, axis=1)
    alpha = np.degrees(np.arccos(np.clip(cos_a, -1, 1)))
    beta = np.degrees(np.arctan2(np.abs(n_t), np.sum(n * -beam, axis=1)))
    return alpha, beta


def test_profile_offsets_tile_the_move():
    a = profile_offsets(-10.0, 10.0, 0.25)
    assert a.size == 80
    np.testing.assert_allclose(np.diff(a), 0.25)
    np.testing.assert_allclose([a[0], a[-1]], [-9.875, 9.875])
    b = profile_offsets(5.0, -5.0, 0.3)  # backwards: from start to end
    assert b.size == 33 and b[0] > b[-1]
    np.testing.assert_allclose(np.diff(b), -10.0 / 33)
    np.testing.assert_array_equal(profile_offsets(2.0, 2.0, 0.25), [2.0])


def test_plane_points_match_ray_plane_intersections(nrcc):
    face = z_plane_face()
    mesh = grid_mesh([face])
    poses = np.array([pose(5.0, 3.0, 190.0, psi=30.0), pose(-20.0, 0.0, 215.0, phi=20.0, theta=160.0, psi=80.0)])
    offsets = np.array([[-5.0, 5.0], [0.0, 3.0]])
    sim = simulate_scans(nrcc, poses, offsets, [face], mesh, options=SimulationOptions(noise=False))
    assert sim.rays_cast == sim.rays_hit == 512 * (40 + 12) and sim.rays_dropped == 0
    frames = viewpoint_frames(poses)
    expected = 0
    for v in range(2):
        origin, dirs, _ = laser_rays(nrcc, poses[v])
        shift = profile_offsets(*offsets[v], 0.25)
        o = origin + shift[:, None, None] * frames[v, :, 0]  # (profiles, 1, 3)
        t = -o[..., 2] / dirs[None, :, 2]
        truth = o + t[..., None] * dirs[None]  # (profiles, rays, 3)
        # measured where the range is in the depth of field (incidences here stay below 30 degrees)
        seen = (t >= nrcc.standoff_min_mm) & (t <= nrcc.standoff_max_mm)
        mine = sim.viewpoint == v
        assert np.count_nonzero(mine) == np.count_nonzero(seen)
        assert np.all(seen[sim.profile[mine], sim.ray[mine]])
        np.testing.assert_allclose(sim.exact_mm[mine], truth[sim.profile[mine], sim.ray[mine]], atol=1e-6)
        expected += np.count_nonzero(seen)
    assert len(sim.cloud) == expected < sim.rays_cast  # the tilted view reaches beyond the far field
    np.testing.assert_allclose(sim.cloud.points_mm, sim.exact_mm, atol=0)
    assert np.all(sim.cloud.face_id == 1)
    np.testing.assert_allclose(sim.d_mm, np.linalg.norm(sim.exact_mm - sim.cloud.sensor_mm, axis=1), rtol=1e-12)


def variance_check(sim, normals, poses):
    """The noise along the beam has the paper's variance at each point's d, alpha, beta."""
    alpha, beta = incidence_truth(sim, normals, poses)
    d = np.linalg.norm(sim.exact_mm - sim.cloud.sensor_mm, axis=1)
    var = pr.var_total(d, alpha, beta)
    np.testing.assert_allclose(sim.cloud.sigma_mm, np.sqrt(var), rtol=1e-9)
    beam = (sim.exact_mm - sim.cloud.sensor_mm) / d[:, None]
    dev = sim.cloud.points_mm - sim.exact_mm
    along = np.sum(dev * beam, axis=1)
    np.testing.assert_allclose(dev, along[:, None] * beam, atol=1e-12)  # only along the beam
    assert abs(np.mean(along**2) / np.mean(var) - 1.0) < 0.05
    assert abs(np.var(along / np.sqrt(var)) - 1.0) < 0.05
    # also where the model variance is largest
    top = var > np.percentile(var, 75)
    assert abs(np.mean(along[top] ** 2) / np.mean(var[top]) - 1.0) < 0.05
    return var


def test_plane_noise_has_the_modelled_variance(nrcc):
    face = z_plane_face(size=(400.0, 300.0), origin=(-200.0, -150.0))
    mesh = grid_mesh([face], n=(2, 2))
    # tilted views: incidences up to about 30 degrees in and across the laser plane
    poses = np.array([pose(0.0, 0.0, 180.0, psi=0.0), pose(30.0, 0.0, 200.0, phi=0.0, theta=155.0, psi=90.0),
                      pose(0.0, -40.0, 200.0, phi=90.0, theta=160.0, psi=0.0)])
    offsets = np.array([[-11.0, 11.0], [-11.0, 11.0], [-11.0, 11.0]])
    sim = simulate_scans(nrcc, poses, offsets, [face], mesh, seed=3)
    assert len(sim.cloud) >= 1e5
    var = variance_check(sim, np.tile([0.0, 0.0, 1.0], (len(sim.cloud), 1)), poses)
    assert var.max() > 2.0 * var.min()
    np.testing.assert_allclose(sim.exact_mm[:, 2], 0.0, atol=1e-9)


def cylinder_truth(nrcc, poses, offsets, radius, length):
    """First intersections of every ray with x^2 + z^2 = R^2 and whether the sensor measures them.

    Returns, per viewpoint, the points (profiles, rays, 3) and a mask: the hit is on
    the quarter cylinder (|x| <= R sin 45, z > 0, |y| <= L / 2), in the depth of field,
    and within 35 degrees of incidence in and across the laser plane.
    """
    frames = viewpoint_frames(poses)
    out = []
    for v in range(len(poses)):
        origin, dirs, _ = laser_rays(nrcc, poses[v])
        shift = profile_offsets(*offsets[v], 0.25)
        o = origin + shift[:, None, None] * frames[v, :, 0]
        ox, oz, dx, dz = o[..., 0], o[..., 2], dirs[None, :, 0], dirs[None, :, 2]
        a = dx * dx + dz * dz
        b = 2 * (ox * dx + oz * dz)
        c = ox * ox + oz * oz - radius**2
        with np.errstate(invalid="ignore"):
            t = (-b - np.sqrt(b * b - 4 * a * c)) / (2 * a)
        p = o + t[..., None] * dirs[None]
        n = np.stack([p[..., 0], np.zeros_like(t), p[..., 2]], axis=-1) / radius
        travel = frames[v, :, 0]
        n_t = n @ travel
        n_p = n - n_t[..., None] * travel
        cos_in = -np.sum(n * dirs[None], axis=-1)
        alpha = np.degrees(np.arccos(np.clip(-np.sum(n_p * dirs[None], axis=-1) / np.linalg.norm(n_p, axis=-1), -1, 1)))
        beta = np.degrees(np.arctan2(np.abs(n_t), cos_in))
        on_face = np.isfinite(t) & (np.abs(p[..., 0]) <= radius * np.sin(np.radians(45))) & (p[..., 2] > 0)
        on_face &= np.abs(p[..., 1]) <= length / 2
        seen = on_face & (t >= nrcc.standoff_min_mm) & (t <= nrcc.standoff_max_mm) & (alpha <= 35) & (beta <= 35)
        out.append((p, seen))
    return out


def test_cylinder_points_lie_on_the_exact_surface(nrcc):
    radius, length = 80.0, 120.0
    face = cylinder_face(radius=radius, length=length)
    mesh = grid_mesh([face], n=(4, 2))  # chords far (about 1.2 mm) from the arc
    poses = np.array([pose(0.0, 10.0, radius + 185.0, psi=90.0), pose(15.0, -5.0, radius + 190.0, theta=170.0, psi=80.0)])
    offsets = np.array([[-20.0, 20.0], [-5.0, 5.0]])
    sim = simulate_scans(nrcc, poses, offsets, [face], mesh, options=SimulationOptions(noise=False))
    assert sim.rays_dropped == 0
    for v, (truth, seen) in enumerate(cylinder_truth(nrcc, poses, offsets, radius, length)):
        mine = sim.viewpoint == v
        got = np.zeros_like(seen)
        got[sim.profile[mine], sim.ray[mine]] = True
        # the measured rays are those the geometry says, up to rays grazing a limit within 1e-6
        assert np.count_nonzero(got != seen) <= 2
        both = got[sim.profile[mine], sim.ray[mine]] & seen[sim.profile[mine], sim.ray[mine]]
        np.testing.assert_allclose(sim.exact_mm[mine][both], truth[sim.profile[mine], sim.ray[mine]][both], atol=1e-6)
        assert np.count_nonzero(seen) > 0.2 * seen.size
    p = sim.exact_mm
    np.testing.assert_allclose(np.hypot(p[:, 0], p[:, 2]), radius, atol=1e-6)


def test_cylinder_noise_has_the_modelled_variance(nrcc):
    radius = 60.0
    face = cylinder_face(radius=radius, length=200.0)
    mesh = grid_mesh([face], n=(6, 2))
    poses = np.array([pose(0.0, 0.0, radius + 185.0, psi=90.0), pose(20.0, 0.0, radius + 180.0, theta=165.0, psi=90.0),
                      pose(0.0, 30.0, radius + 200.0, phi=90.0, theta=165.0, psi=0.0)])
    offsets = np.array([[-25.0, 25.0], [-10.0, 10.0], [-10.0, 10.0]])
    sim = simulate_scans(nrcc, poses, offsets, [face], mesh, seed=11)
    assert len(sim.cloud) >= 1e5
    p = sim.exact_mm
    radial = np.column_stack([p[:, 0], np.zeros(len(p)), p[:, 2]]) / radius
    variance_check(sim, radial, poses)


def test_trims_holes_and_the_face_below(nrcc):
    """A plate with a square hole over a floor: rays through the hole measure the floor."""
    hole = np.array([[0.4, 0.4], [0.4, 0.6], [0.6, 0.6], [0.6, 0.4]])
    top = z_plane_face(1, size=(100.0, 100.0), origin=(-50.0, -50.0))
    top = FakeFace(1, top.surface, TrimmedDomain(np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), (hole,)))
    floor = z_plane_face(2, size=(100.0, 100.0), z=-10.0, origin=(-50.0, -50.0))
    from scanplan.mesh import tessellate_faces

    mesh = tessellate_faces([(f.id, f.surface, f.domain) for f in (top, floor)], 1.0)
    sim = simulate_scans(nrcc, np.array([pose(0.0, 0.0, 195.0, psi=0.0)]), np.array([[-15.0, 15.0]]), [top, floor], mesh,
              options=SimulationOptions(noise=False))
    p, f = sim.exact_mm, sim.cloud.face_id
    in_hole = (np.abs(p[:, 0]) < 10.0) & (np.abs(p[:, 1]) < 10.0)
    assert np.any(f == 2) and np.any(f == 1)
    np.testing.assert_allclose(p[f == 1, 2], 0.0, atol=1e-9)
    np.testing.assert_allclose(p[f == 2, 2], -10.0, atol=1e-9)
    assert not np.any(in_hole & (f == 1))
    # a floor point is seen through the hole: its ray crosses z = 0 inside the hole
    s = sim.cloud.sensor_mm[f == 2]
    cross = s + (p[f == 2] - s) * (s[:, 2:] / (s[:, 2:] - p[f == 2, 2:]))
    assert np.all(np.abs(cross[:, :2]) <= 10.0 + 1e-9)


def test_points_come_in_ray_order_whatever_the_blocks_and_threads(nrcc):
    """Faces interleave along each profile (a plate with a hole over a floor); points are listed by
    viewpoint, profile and ray, and blocks of any size, in one thread or several, give the same
    points, normals and noise."""
    hole = np.array([[0.4, 0.4], [0.4, 0.6], [0.6, 0.6], [0.6, 0.4]])
    top = z_plane_face(1, size=(100.0, 100.0), origin=(-50.0, -50.0))
    top = FakeFace(1, top.surface, TrimmedDomain(np.array([[0, 0], [1, 0], [1, 1], [0, 1.0]]), (hole,)))
    floor = z_plane_face(2, size=(100.0, 100.0), z=-10.0, origin=(-50.0, -50.0))
    from scanplan.mesh import tessellate_faces

    mesh = tessellate_faces([(f.id, f.surface, f.domain) for f in (top, floor)], 1.0)
    poses = np.array([pose(0.0, 0.0, 195.0), pose(3.0, -2.0, 200.0, psi=30.0)])
    run = [simulate_scans(nrcc, poses, np.array([[-15.0, 15.0], [-8.0, 8.0]]), [top, floor], mesh, seed=5,
                          options=SimulationOptions(n_rays=256, chunk_rays=chunk, threads=threads))
           for chunk, threads in ((1 << 19, 1), (1024, 1), (1024, 3))]
    one = run[0]
    key = np.lexsort((one.ray, one.profile, one.viewpoint))
    np.testing.assert_array_equal(key, np.arange(key.size))
    face = one.cloud.face_id
    assert np.any(np.diff(face[one.viewpoint == 0]) != 0)  # the faces alternate along the rows
    for many in run[1:]:  # blocks of 4 profiles, one thread and three
        for name in ("viewpoint", "profile", "ray", "exact_mm", "normals", "noise_mm"):
            np.testing.assert_array_equal(getattr(many, name), getattr(one, name), err_msg=name)
        np.testing.assert_array_equal(many.cloud.points_mm, one.cloud.points_mm)
        assert (many.rays_hit, many.rays_dropped, many.rays_rejected) == (one.rays_hit, one.rays_dropped,
                                                                          one.rays_rejected)


@pytest.fixture(scope="module")
def hood():
    import warnings

    from scanplan.cad.part import load_part

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        part = load_part("data/parts/freeform_hood.igs")
    return part, part.tessellate(2.0)


def hood_views(part):
    from scanplan.frames import frame_from_axes, poses_from_frames

    c = 0.5 * (part.bbox_mm[:3] + part.bbox_mm[3:])
    out = []
    for k, b in enumerate([(0, 0, -1), (0.5, 0, -1), (0, 0.5, -1), (1, 0.2, -0.3), (-1, 0.1, -0.3), (0.1, -1, -0.3)]):
        b = np.asarray(b, float) / np.linalg.norm(b)
        frame = frame_from_axes(b, np.cross(b, [0.3, 1.0, 0.1]))
        target = c + np.array([20 * np.cos(k), 15 * np.sin(k), 0.0])
        out.append(poses_from_frames((target - 215 * b)[None], frame[None], 16.0)[0])
    return np.array(out)


def test_real_part_points_are_on_their_trimmed_faces(nrcc, hood):
    """Freeform hood, 2 mm tessellation: every point lies on the face it names, inside its trims."""
    part, mesh = hood
    poses = hood_views(part)
    sim = simulate_scans(nrcc, poses, np.tile([-40.0, 40.0], (len(poses), 1)), part.faces, mesh,
                         options=SimulationOptions(noise=False, n_rays=128, profile_spacing_mm=1.0))
    assert len(sim.cloud) > 5000
    assert sim.rays_dropped <= 1e-3 * sim.rays_hit
    assert len(np.unique(sim.cloud.face_id)) >= 4  # the views see walls as well as the top
    for fid in np.unique(sim.cloud.face_id):
        face = part.face(fid)
        pts = sim.exact_mm[sim.cloud.face_id == fid]
        uv, _, dist = closest_point_on_surface(face.surface, pts)
        assert dist.max() < 1e-6
        assert np.all(face.domain.contains(uv))
    # no point is hidden behind another face: along its beam the mesh is met no earlier than
    # the point, less the tessellation's tolerance (2 mm)
    origin, target = sim.cloud.sensor_mm, sim.exact_mm
    length = np.linalg.norm(target - origin, axis=1)
    direction = (target - origin) / length[:, None]
    loc, ray, _ = mesh.mesh.ray.intersects_location(origin, direction, multiple_hits=False)
    first = np.full(len(length), np.inf)
    first[ray] = np.linalg.norm(loc - origin[ray], axis=1)
    assert np.all(first >= length - 2.0)


def test_range_images_and_their_files(nrcc, tmp_path):
    from PIL import Image

    face = z_plane_face()
    mesh = grid_mesh([face])
    poses = np.array([pose(0.0, 0.0, 200.0), pose(0.0, 20.0, 200.0), pose(0.0, 0.0, 185.0, psi=90.0)])
    offsets = np.array([[-2.0, 2.0], [-1.0, 1.0], [-1.0, 1.0]])
    sim = simulate_scans(nrcc, poses, offsets, [face], mesh, trajectory_ids=np.array([4, 4, 9]), seed=1,
                         options=SimulationOptions(n_rays=64))
    images = range_images(sim)
    assert sorted(images) == [4, 9]
    img = images[4]
    assert img.range_mm.shape == (16 + 8, 64)
    np.testing.assert_array_equal(img.viewpoint, [0] * 16 + [1] * 8)
    # row r, column j: the range along ray j of profile r, seen from the analytic plane
    origin, dirs, _ = laser_rays(nrcc, poses[0], 64)
    np.testing.assert_allclose(img.range_mm[:16], np.tile(-200.0 / dirs[:, 2], (16, 1)), atol=0.05)
    files = write_range_images(sim, tmp_path, stem="scan")
    assert len(files) == 4
    png = np.asarray(Image.open(tmp_path / "scan_traj4.png"))
    assert png.shape == (24, 64) and png.dtype == np.uint8
    np.testing.assert_array_equal(png > 0, np.isfinite(img.range_mm))
    with np.load(tmp_path / "scan_traj9.npz") as z:
        np.testing.assert_array_equal(z["range_mm"], images[9].range_mm)
    assert sorted(os.listdir(tmp_path)) == sorted(os.path.basename(f) for f in files)  # no temporaries left
    (tmp_path / "blocked").write_text("a file where the folder should be")
    with pytest.raises(ScanplanError, match="blocked"):
        write_range_images(sim, tmp_path / "blocked", stem="scan")


def test_trajectories_that_measure_nothing_are_named(nrcc):
    face = z_plane_face()
    mesh = grid_mesh([face])
    # trajectory 4 sees the plane from 200 mm; 5 stands 400 mm off, beyond the depth of field; 7 looks away from it
    poses = np.array([pose(0.0, 0.0, 200.0), pose(0.0, 0.0, 400.0), pose(0.0, 0.0, 200.0, theta=0.0)])
    offsets = np.array([[-1.0, 1.0]] * 3)
    sim = simulate_scans(nrcc, poses, offsets, [face], mesh, trajectory_ids=np.array([4, 5, 7]), seed=1,
                         options=SimulationOptions(n_rays=64))
    assert sorted(set(sim.cloud.trajectory_id.tolist())) == [4]
    assert sim.empty_trajectories == [5, 7]
    assert sim.rays_rejected > 0  # the far one's rays met the plane, outside the depth of field
    images = range_images(sim)
    assert not np.isfinite(images[5].range_mm).any() and not np.isfinite(images[7].range_mm).any()


def test_cloud_ply_round_trip_and_foreign_files(tmp_path):
    rng = np.random.default_rng(0)
    n = 500
    cloud = PointCloud(rng.normal(size=(n, 3)) * 100, rng.integers(0, 50, n), rng.integers(-1, 9, n),
                       rng.uniform(0.001, 0.01, n), rng.normal(size=(n, 3)) * 300)
    path = tmp_path / "c.ply"
    write_cloud(path, cloud, comment="test cloud")
    back = read_cloud(path)
    for name in ("points_mm", "face_id", "trajectory_id", "sigma_mm", "sensor_mm"):
        np.testing.assert_array_equal(getattr(back, name), getattr(cloud, name))
    # trimesh reads our file and its own export reads back (float32 x, y, z only)
    loaded = trimesh.load(path)
    np.testing.assert_allclose(np.asarray(loaded.vertices), cloud.points_mm)
    other = tmp_path / "t.ply"
    trimesh.PointCloud(cloud.points_mm).export(other)
    foreign = read_cloud(other)
    np.testing.assert_allclose(foreign.points_mm, cloud.points_mm, rtol=1e-6)
    assert np.all(foreign.face_id == -1) and np.all(np.isnan(foreign.sigma_mm))
    # ASCII, big-endian, an element before the vertices
    ascii_ply = tmp_path / "a.ply"
    ascii_ply.write_text("ply\nformat ascii 1.0\nelement camera 1\nproperty float k\nelement vertex 2\n"
                         "property float x\nproperty float y\nproperty float z\nproperty int face_id\nend_header\n"
                         "7\n1 2 3 5\n4 5 6 8\n")
    a = read_cloud(ascii_ply)
    np.testing.assert_array_equal(a.points_mm, [[1, 2, 3], [4, 5, 6]])
    np.testing.assert_array_equal(a.face_id, [5, 8])
    big = tmp_path / "b.ply"
    body = np.array([(1.5, -2.0, 3.25)], dtype=">f8").tobytes()
    big.write_bytes(b"ply\nformat binary_big_endian 1.0\nelement vertex 1\nproperty double x\nproperty double y\n"
                    b"property double z\nend_header\n" + body)
    np.testing.assert_array_equal(read_cloud(big).points_mm, [[1.5, -2.0, 3.25]])
    truncated = tmp_path / "short.ply"
    truncated.write_bytes(path.read_bytes()[:-10])
    with pytest.raises(ScanplanError, match="truncated"):
        read_cloud(truncated)
    with pytest.raises(ScanplanError, match="x, y, z"):
        (tmp_path / "noxyz.ply").write_text("ply\nformat ascii 1.0\nelement vertex 1\nproperty float q\nend_header\n1\n")
        read_cloud(tmp_path / "noxyz.ply")
    with pytest.raises(ScanplanError, match="cannot read"):
        read_cloud(tmp_path / "missing.ply")
    assert list(tmp_path.glob(".scanplan-*")) == []  # no temporary file left behind


def test_options_are_validated():
    with pytest.raises(PlanningError, match="profile_spacing_mm"):
        SimulationOptions(profile_spacing_mm=0.0)
    with pytest.raises(PlanningError, match="n_rays"):
        SimulationOptions(n_rays=0)
    with pytest.raises(PlanningError, match="max_incidence_deg"):
        SimulationOptions(max_incidence_deg=95.0)
    with pytest.raises(PlanningError, match="threads"):
        SimulationOptions(threads=0)
