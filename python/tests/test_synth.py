"""Tests of the synthetic RGB-D renderer (densevo.synth): geometry, noise, motion, files."""

from __future__ import annotations

import numpy as np
import pytest
from PIL import Image

from densevo.errors import InputError
from densevo.synth import (
    Box,
    Camera,
    Scene,
    Sphere,
    Trajectory,
    add_depth_noise,
    add_intensity_noise,
    frame_times,
    hole_mask,
    inverse,
    kinect_axial_sigma,
    look_pose,
    min_clearance,
    quaternion_to_rotation,
    render_layers,
    render_pair,
    rotation_to_quaternion,
    se3_exp,
    so3_log,
    to_gray,
    translation,
    write_sequence,
)
from densevo.synth.scene import ROOM_HI, ROOM_LO

COLOURS = [((0.1, 0.2, 0.3), (0.8, 0.7, 0.6))]


@pytest.fixture(scope="module")
def scene():
    return Scene.default(0)


@pytest.fixture(scope="module")
def empty_room(scene):
    return Scene(scene.room, [])


def _rays(camera: Camera, T_world_cam):
    """World ray directions (H, W, 3) with unit camera-frame z, and the centre."""
    u, v = np.meshgrid(np.arange(camera.width), np.arange(camera.height))
    d_cam = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones(u.shape)], -1)
    return d_cam @ T_world_cam[:3, :3].T, T_world_cam[:3, 3]


# -- geometry -------------------------------------------------------------------------------


def test_room_depth_equals_analytic_plane_depth(empty_room):
    cam = Camera.default(320, 240)
    T = look_pose((0.4, -0.3, 1.4), yaw=0.5, pitch=-0.35, roll=0.1)
    r = render_layers(empty_room, cam, T, supersample=1)
    d, o = _rays(cam, T)
    # Each wall is a plane x_k = const; along d (unit camera z) the ray parameter is the z-depth.
    best = np.full(d.shape[:2], np.inf)
    for k in range(3):
        for wall in (ROOM_LO[k], ROOM_HI[k]):
            with np.errstate(divide="ignore"):
                lam = (wall - o[k]) / d[..., k]
            best = np.where((lam > 0) & (lam < best), lam, best)
    assert np.all(r.label == 0)
    np.testing.assert_allclose(r.depth, best, rtol=2e-6, atol=2e-6)


def test_frontal_wall_depth_is_z_depth_not_ray_length(empty_room):
    cam = Camera.default(160, 120)
    T = look_pose((1.0, 0.2, 1.5), yaw=0.0, pitch=0.0)  # optical axis along +x, wall at x = 3
    depth = render_layers(empty_room, cam, T, supersample=1).depth
    np.testing.assert_allclose(depth, 2.0, atol=1e-5)  # ray length would grow towards the corners


def test_pixel_centre_convention_with_sphere():
    rng = np.random.default_rng(3)
    cam = Camera(200.0, 210.0, 100.0, 80.0, 201, 161)
    T = look_pose((0.0, 0.0, 0.0), yaw=0.3, pitch=0.1, roll=0.2)
    # On the optical axis: the silhouette is a disc centred on pixel (cx, cy) = (100, 80).
    c_cam = np.array([0.0, 0.0, 2.0])
    sphere = Sphere(0.3, translation(*(T[:3, :3] @ c_cam + T[:3, 3])), rng, COLOURS)
    r = render_layers(Scene(None, [sphere]), cam, T, supersample=1)
    mask = r.label == 1
    v, u = np.nonzero(mask)
    assert abs(u.mean() - 100.0) < 1e-9 and abs(v.mean() - 80.0) < 1e-9
    assert np.array_equal(mask, mask[::-1, ::-1])
    assert r.depth[0, 0] == 0.0 and r.label[0, 0] == -1 and np.all(r.rgb[0, 0] == 0)
    # Off axis: the ray of integer pixel (u0, v0) hits the centre, so its depth is
    # z_c - r / |(x, y, 1)| exactly.
    u0, v0, z = 150, 40, 2.5
    xy1 = np.array([(u0 - cam.cx) / cam.fx, (v0 - cam.cy) / cam.fy, 1.0])
    c_world = T[:3, :3] @ (z * xy1) + T[:3, 3]
    r = render_layers(Scene(None, [Sphere(0.3, translation(*c_world), rng, COLOURS)]), cam, T)
    assert r.depth[v0, u0] == pytest.approx(z - 0.3 / np.linalg.norm(xy1), abs=2e-6)
    # ... and every other pixel sees the sphere farther along its own ray.
    d, _ = _rays(cam, T)
    ray_len = r.depth * np.linalg.norm(d, axis=-1)
    ray_len[r.label != 1] = np.inf
    assert np.unravel_index(np.argmin(ray_len), ray_len.shape) == (v0, u0)


def test_box_depth_and_labels():
    rng = np.random.default_rng(5)
    cam = Camera.default(160, 120)
    T = look_pose((0.0, 0.0, 0.0), yaw=0.0, pitch=0.0)
    box = Box((0.5, 0.4, 0.3), translation(3.0, 0.0, 0.0), rng, COLOURS)  # front face at x = 2.5
    r = render_layers(Scene(None, [box]), cam, T, supersample=1)
    # Front face spans |y| <= 0.4, |z| <= 0.3 at x = 2.5: |u - cx| <= 0.4/2.5 fx, |v - cy| <= 0.3/2.5 fy.
    u, v = np.meshgrid(np.arange(cam.width), np.arange(cam.height))
    inside = (np.abs(u - cam.cx) < 0.4 / 2.5 * cam.fx - 0.5) & (np.abs(v - cam.cy) < 0.3 / 2.5 * cam.fy - 0.5)
    outside = (np.abs(u - cam.cx) > 0.4 / 2.5 * cam.fx + 0.5) | (np.abs(v - cam.cy) > 0.3 / 2.5 * cam.fy + 0.5)
    assert np.all(r.label[inside] == 1) and np.all(r.label[outside] == -1)
    np.testing.assert_allclose(r.depth[inside], 2.5, atol=1e-5)
    np.testing.assert_allclose(r.cos_incidence[inside], 1.0 / np.sqrt(
        1 + ((u[inside] - cam.cx) / cam.fx) ** 2 + ((v[inside] - cam.cy) / cam.fy) ** 2), atol=1e-5)


def test_render_is_deterministic_and_textures_depend_on_seed(scene):
    cam = Camera.default(320, 240)
    T = look_pose((-0.5, 0.2, 1.5), yaw=2.5, pitch=-0.3)
    a, b = render_layers(scene, cam, T), render_layers(scene, cam, T)
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth)
    tex = [Box((0.3, 0.3, 0.3), np.eye(4), np.random.default_rng(s), COLOURS).surfaces[0].texture
           for s in (1, 1, 2)]
    assert np.array_equal(tex[0], tex[1]) and not np.array_equal(tex[0], tex[2])


def test_default_scene_is_textured_everywhere_and_not_aliased(scene):
    cam = Camera.default(320, 240)
    T = look_pose((-0.9, -0.3, 1.45), yaw=0.15, pitch=-0.3)
    g2 = render_layers(scene, cam, T, supersample=2).gray
    g4 = render_layers(scene, cam, T, supersample=4).gray
    # Band-limited textures: a 4x4 box filter changes the 2x2 image only at edges.
    diff = np.abs(g2 - g4)
    assert diff.mean() < 0.004 and np.percentile(diff, 99) < 0.03
    # Gradients everywhere: in (almost) every 16x16 block the intensity varies.
    gy, gx = np.gradient(g4 * 255.0)
    mag = np.hypot(gx, gy)
    blocks = mag[: 240 // 16 * 16, : 320 // 16 * 16].reshape(15, 16, 20, 16).mean(axis=(1, 3))
    assert np.mean(blocks > 1.0) > 0.95
    assert 0.2 < g4.mean() < 0.6


# -- noise ------------------------------------------------------------------------------------


@pytest.mark.parametrize("z", [1.0, 2.0, 3.0])
def test_depth_noise_std_follows_kinect_model(empty_room, z):
    cam = Camera.default(160, 120)
    clean = render_layers(empty_room, cam, look_pose((ROOM_HI[0] - z, 0.0, 1.5), 0.0, 0.0), supersample=1).depth
    np.testing.assert_allclose(clean, z, atol=1e-5)
    noisy = add_depth_noise(clean, np.random.default_rng(11), hole_fraction=0.0)
    err = noisy.astype(np.float64) - z
    assert np.all(noisy > 0)
    assert np.std(err) == pytest.approx(float(kinect_axial_sigma(z)), rel=0.10)
    assert abs(np.mean(err)) < 4 * float(kinect_axial_sigma(z)) / np.sqrt(err.size) + 1e-4
    steps = noisy.astype(np.float64) * 5000.0
    np.testing.assert_allclose(steps, np.rint(steps), atol=2e-3)  # 1/5000 m quantisation


def test_depth_holes_are_blobs_and_ranges_are_cut():
    rng = np.random.default_rng(2)
    depth = np.full((480, 640), 2.0)
    noisy = add_depth_noise(depth, rng)
    holes = noisy == 0
    assert 0.018 < holes.mean() < 0.026
    pad = np.pad(holes, 1)
    neighbour = pad[:-2, 1:-1] | pad[2:, 1:-1] | pad[1:-1, :-2] | pad[1:-1, 2:]
    assert np.mean(neighbour[holes]) > 0.8  # mostly blobs, not isolated pixels
    far = add_depth_noise(np.full((20, 20), 9.0), rng, hole_fraction=0.0)
    assert np.all(far == 0)
    cos = np.full((20, 20), np.cos(np.deg2rad(85.0)))
    cos[:, :10] = 1.0
    graze = add_depth_noise(np.full((20, 20), 2.0), rng, hole_fraction=0.0, cos_incidence=cos)
    assert np.all(graze[:, 10:] == 0) and np.all(graze[:, :10] > 0)
    assert hole_mask((100, 100), rng, 0.05).mean() == pytest.approx(0.05, abs=0.01)


def test_intensity_noise_and_quantisation():
    rng = np.random.default_rng(4)
    img = np.full((200, 300, 3), 0.5, np.float32)
    noisy = add_intensity_noise(img, rng)
    assert noisy.dtype == np.uint8
    assert np.std(noisy.astype(float) - 127.5) == pytest.approx(np.sqrt(2.0**2 + 1 / 12), rel=0.05)
    bright = add_intensity_noise(img, rng, sigma=0.0, gain=1.3, offset=-0.03)
    assert np.all(bright == np.rint((0.5 * 1.3 - 0.03) * 255))


# -- render_pair --------------------------------------------------------------------------------


def _warp_check(p):
    """Back-project reference pixels, move them by T_cur_ref, compare with the current frame."""
    cam = p["camera"]
    zr = p["ref_depth"].astype(np.float64)
    v, u = np.mgrid[0:cam.height, 0:cam.width]
    gy, gx = np.gradient(zr)
    ok = (zr > 0) & (np.hypot(gx, gy) < 0.01) & ~p["ref_moving_mask"]
    pts = np.stack([(u - cam.cx) / cam.fx * zr, (v - cam.cy) / cam.fy * zr, zr], -1)[ok]
    T = p["T_cur_ref"]
    pc = pts @ T[:3, :3].T + T[:3, 3]
    uc = cam.fx * pc[:, 0] / pc[:, 2] + cam.cx
    vc = cam.fy * pc[:, 1] / pc[:, 2] + cam.cy
    inside = (uc > 1) & (uc < cam.width - 2) & (vc > 1) & (vc < cam.height - 2)
    ui, vi = np.rint(uc[inside]).astype(int), np.rint(vc[inside]).astype(int)
    zc = p["cur_depth"][vi, ui]
    near = (np.abs(uc[inside] - ui) < 0.1) & (np.abs(vc[inside] - vi) < 0.1) & (zc > 0)
    dz = np.abs(zc[near] - pc[inside][near, 2])
    dg = np.abs(p["cur_gray"][vi, ui][near] - p["ref_gray"][v[ok][inside][near], u[ok][inside][near]])
    return dz, dg


def test_render_pair_static_geometry_and_photometry_agree_with_motion():
    xi = np.array([0.04, -0.02, 0.03, 0.02, -0.03, 0.01])
    p = render_pair(xi)
    np.testing.assert_allclose(p["T_cur_ref"], se3_exp(xi))
    np.testing.assert_allclose(p["T_world_cur"], p["T_world_ref"] @ inverse(se3_exp(xi)))
    assert p["ref_rgb"].dtype == np.uint8 and p["ref_rgb"].shape == (480, 640, 3)
    assert p["moving_coverage"] == (0.0, 0.0)
    dz, dg = _warp_check(p)
    assert dz.size > 5000
    assert np.median(dz) < 2e-4 and np.percentile(dz, 95) < 0.01  # occlusions make a few outliers
    assert np.median(dg) < 0.01


def test_render_pair_moving_object_covers_a_fifth():
    p = render_pair(np.array([0.03, -0.01, 0.02, 0.01, 0.03, -0.01]), moving_object=True)
    cov_ref, cov_cur = p["moving_coverage"]
    assert 0.15 <= cov_ref <= 0.25 and 0.15 <= cov_cur <= 0.25
    assert cov_ref == pytest.approx(p["ref_moving_mask"].mean())
    # The box moves on its own: the static motion does not explain its pixels.
    dz, _ = _warp_check(p)
    assert np.median(dz) < 2e-4
    both = p["ref_moving_mask"] & p["cur_moving_mask"]
    assert 0.5 * p["ref_moving_mask"].sum() < both.sum() < p["ref_moving_mask"].sum()


def test_render_pair_noise_and_arguments():
    p = render_pair(np.eye(4), noise=True)
    assert 0.01 < np.mean(p["ref_depth"] == 0) < 0.2
    assert not np.array_equal(p["ref_rgb"], p["cur_rgb"])  # independent noise, same pose
    luma_gain = np.linalg.norm([0.299, 0.587, 0.114])  # gray mixes independently noised channels
    sigma = (p["ref_gray"] - p["cur_gray"]).std() / np.sqrt(2) / luma_gain
    assert sigma == pytest.approx(2 / 255, rel=0.1)  # clipping at 0 and 1 is rare
    with pytest.raises(InputError):
        render_pair(np.zeros(5))
    with pytest.raises(InputError):
        render_pair(np.diag([2.0, 1.0, 1.0, 1.0]))


# -- motion ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("kind, v_range, w_range", [("slow", (0.2, 0.3), (10, 15)),
                                                     ("fast", (0.85, 1.15), (34, 46))])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_trajectories_stay_in_room_with_clearance(scene, kind, v_range, w_range, seed):
    traj = Trajectory(kind, seed)
    times = frame_times(300)
    assert min_clearance(scene, traj, times) >= 0.5
    lo, hi = traj.position_bounds()
    assert np.all(scene.signed_distance(np.array(np.meshgrid(*zip(lo, hi))).reshape(3, -1).T) > 0.5)
    stats = traj.speed_stats(times)
    assert v_range[0] < stats["mean_linear_speed"] < v_range[1]
    assert w_range[0] < stats["mean_angular_speed_deg"] < w_range[1]
    for t in (0.7, 4.2, 9.1):  # analytic velocities against central differences
        h = 1e-5
        Ta, Tb = traj.pose(t - h), traj.pose(t + h)
        v, w = traj.velocity(t)
        np.testing.assert_allclose(v, (Tb[:3, 3] - Ta[:3, 3]) / (2 * h), atol=1e-6)
        np.testing.assert_allclose(w, so3_log(Tb[:3, :3] @ Ta[:3, :3].T) / (2 * h), atol=1e-6)


def test_se3_exp_and_quaternions():
    from scipy.linalg import expm

    rng = np.random.default_rng(8)
    cases = [np.zeros(6), np.array([0.1, 0, 0, 1e-9, 0, 0]), np.array([0, 0.2, 0.1, np.pi, 0, 0])]
    cases += list(rng.normal(size=(5, 6)))
    for xi in cases:
        X = np.zeros((4, 4))
        X[:3, :3] = [[0, -xi[5], xi[4]], [xi[5], 0, -xi[3]], [-xi[4], xi[3], 0]]
        X[:3, 3] = xi[:3]
        np.testing.assert_allclose(se3_exp(xi), expm(X), atol=1e-12)
        R = se3_exp(xi)[:3, :3]
        q = rotation_to_quaternion(R)
        assert np.linalg.norm(q) == pytest.approx(1.0) and q[3] >= 0
        np.testing.assert_allclose(quaternion_to_rotation(q), R, atol=1e-12)
    for axis in np.eye(3):  # 180-degree rotations: qw = 0
        R = se3_exp(np.concatenate([np.zeros(3), np.pi * axis]))[:3, :3]
        np.testing.assert_allclose(np.abs(rotation_to_quaternion(R)), np.append(axis, 0.0), atol=1e-12)


# -- sequences ----------------------------------------------------------------------------------


def _read_list(path):
    lines = path.read_text().splitlines()
    header = [ln for ln in lines if ln.startswith("#")]
    return header, [ln.split() for ln in lines if ln and not ln.startswith("#")]


def test_write_sequence_writes_a_valid_tum_folder(tmp_path):
    out = tmp_path / "seq"
    summary = write_sequence(out, frames=5, motion="fast", dynamic=True, brightness_change=True,
                             width=320, height=240, seed=0)
    assert summary["frames"] == 5 and summary["min_clearance_m"] >= 0.5
    for name in ("rgb.txt", "depth.txt", "groundtruth.txt"):
        header, rows = _read_list(out / name)
        assert len(header) == 3 and len(rows) == 5
    _, rgb_rows = _read_list(out / "rgb.txt")
    _, assoc = _read_list(out / "associations.txt")
    assert len(assoc) == 5 and all(len(a) == 4 and a[0] == a[2] for a in assoc)
    stamps = np.array([float(r[0]) for r in rgb_rows])
    np.testing.assert_allclose(np.diff(stamps), 1 / 30, atol=1e-6)
    assert stamps[0] == 1000.0
    for row in assoc:
        rgb = Image.open(out / row[1])
        depth = Image.open(out / row[3])
        assert rgb.mode == "RGB" and rgb.size == (320, 240)
        assert depth.mode == "I;16" and depth.size == (320, 240)
        d = np.asarray(depth)
        assert d.dtype == np.uint16 and 0.01 < np.mean(d == 0) < 0.3 and d.max() < 8.0 * 5000 + 1
    _, gt = _read_list(out / "groundtruth.txt")
    gt = np.array(gt, float)
    np.testing.assert_allclose(np.linalg.norm(gt[:, 4:8], axis=1), 1.0, atol=1e-5)
    traj = Trajectory("fast", 0)
    for row in gt:
        T = traj.pose(row[0] - 1000.0)
        np.testing.assert_allclose(row[1:4], T[:3, 3], atol=1e-5)
        np.testing.assert_allclose(quaternion_to_rotation(row[4:8]), T[:3, :3], atol=1e-5)
    cam = [ln for ln in (out / "camera.txt").read_text().splitlines() if not ln.startswith("#")]
    np.testing.assert_allclose([float(x) for x in cam[0].split()], [262.5, 262.5, 159.5, 119.5, 320, 240])
    _, exposure = _read_list(out / "exposure.txt")
    assert [float(e[1]) for e in exposure] == pytest.approx([1.0, 1.075, 1.15, 1.225, 1.3])
    _, obj = _read_list(out / "moving_object.txt")
    assert len(obj) == 5
    assert 0.1 < summary["moving_coverage_mean"] < 0.3


def test_write_sequence_rejects_bad_arguments(tmp_path):
    with pytest.raises(InputError):
        write_sequence(tmp_path / "a", frames=0)
    with pytest.raises(InputError):
        write_sequence(tmp_path / "b", frames=2, motion="medium")
    with pytest.raises(InputError):
        write_sequence(tmp_path / "c", frames=2, width=4)
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "x").write_text("keep")
    with pytest.raises(InputError):
        write_sequence(tmp_path / "d", frames=1)


def test_render_rejects_bad_arguments(scene):
    cam = Camera.default(64, 48)
    with pytest.raises(InputError):
        render_layers(scene, cam, look_pose((10.0, 0.0, 1.0), 0.0, 0.0))  # outside the room
    with pytest.raises(InputError):
        render_layers(scene, cam, look_pose((0.0, 0.0, 1.0), 0.0, 0.0), supersample=0)
    with pytest.raises(InputError):
        render_layers(scene, cam, np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(InputError):
        Camera(-1.0, 1.0, 0.0, 0.0, 10, 10)
    with pytest.raises(InputError):
        to_gray(np.zeros((4, 4)))
    assert Camera.default(320, 240).as_tuple() == (262.5, 262.5, 159.5, 119.5, 320, 240)


def test_write_sequence_flicker_changes_the_exposure_every_frame(tmp_path):
    out = tmp_path / "flicker"
    write_sequence(out, frames=4, motion="slow", brightness_change="flicker", width=64, height=48,
                   seed=0, supersample=1)
    _, rows = _read_list(out / "exposure.txt")
    exposure = np.array(rows, float)
    assert exposure.shape == (4, 3)
    assert np.all(np.abs(exposure[:, 1] - 1.0) <= 0.1) and np.all(np.abs(exposure[:, 2]) <= 0.02)
    assert len(set(exposure[:, 1])) == 4  # a new gain every frame
    with pytest.raises(ValueError, match="brightness_change"):
        write_sequence(tmp_path / "bad", frames=2, brightness_change="strobe", width=64, height=48)
