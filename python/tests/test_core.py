"""The compiled core through its Python API: SE(3) against an independent implementation,
argument validation, known-motion recovery on rendered pairs (noise-free, noisy, with a
moving object), covariance consistency (NEES), and relative motion on real TUM data."""

from __future__ import annotations

import os
import signal
import threading
from pathlib import Path

import numpy as np
import pytest

import densevo
from densevo import synth
from densevo.synth import noise as synth_noise

scipy_linalg = pytest.importorskip("scipy.linalg")
from scipy.spatial.transform import Rotation, Slerp  # noqa: E402

DATA = Path(__file__).resolve().parents[3] / "shared" / "data" / "tum_fr1_xyz_first37"


# --------------------------------------------------------------------------- SE(3)

def hat6(xi):
    v, w = xi[:3], xi[3:]
    X = np.zeros((4, 4))
    X[:3, :3] = [[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]]
    X[:3, 3] = v
    return X


HARD_ANGLES = [0.0, 1e-12, 1e-8, 1e-6, 1e-4, 1e-2, 1.0, np.pi - 1e-6, np.pi]


def twists(rng, n=50):
    out = []
    for a in HARD_ANGLES:
        for axis in (np.array([1.0, 0, 0]), np.array([0, 0, 1.0]), rng.normal(size=3)):
            axis = axis / np.linalg.norm(axis)
            out.append(np.concatenate([rng.normal(size=3) * 0.5, a * axis]))
    for _ in range(n):
        w = rng.normal(size=3)
        w *= rng.uniform(0, np.pi) / np.linalg.norm(w)
        out.append(np.concatenate([rng.normal(size=3), w]))
    return out


def test_se3_exp_matches_matrix_exponential_and_log_inverts_it():
    rng = np.random.default_rng(1)
    for xi in twists(rng):
        T = densevo.se3_exp(xi)
        np.testing.assert_allclose(T, scipy_linalg.expm(hat6(xi)), atol=1e-12, rtol=0)
        np.testing.assert_allclose(densevo.se3_exp(densevo.se3_log(T)), T, atol=1e-12)
        if np.linalg.norm(xi[3:]) < np.pi - 1e-3:
            np.testing.assert_allclose(densevo.se3_log(T), xi, atol=1e-9)
        # Rotation part against scipy's rotation vector conversion.
        np.testing.assert_allclose(T[:3, :3], Rotation.from_rotvec(xi[3:]).as_matrix(), atol=1e-12)


def test_so3_log_against_scipy_including_pi():
    rng = np.random.default_rng(2)
    for _ in range(100):
        w = rng.normal(size=3)
        w *= rng.uniform(0, np.pi) / np.linalg.norm(w)
        R = Rotation.from_rotvec(w).as_matrix()
        np.testing.assert_allclose(densevo.so3_log(R), Rotation.from_matrix(R).as_rotvec(), atol=1e-9)
    R = Rotation.from_rotvec([0, np.pi, 0]).as_matrix()
    assert abs(np.linalg.norm(densevo.so3_log(R)) - np.pi) < 1e-12
    np.testing.assert_allclose(densevo.so3_exp(densevo.so3_log(R)), R, atol=1e-12)


def test_adjoint_identity():
    rng = np.random.default_rng(3)
    for xi in twists(rng, 20):
        T = densevo.se3_exp(xi)
        x = rng.normal(size=6) * 0.1
        lhs = densevo.se3_adjoint(T) @ x
        rhs = densevo.se3_log(T @ densevo.se3_exp(x) @ np.linalg.inv(T))
        if np.linalg.norm(rhs[3:]) < 3.0:
            np.testing.assert_allclose(lhs, rhs, atol=1e-9)
        # Against the hat form: Adj(T) x = vee(T hat(x) T^-1).
        M = T @ hat6(x) @ np.linalg.inv(T)
        np.testing.assert_allclose(lhs, np.r_[M[:3, 3], M[2, 1], M[0, 2], M[1, 0]], atol=1e-12)


def test_jacobians_against_central_differences():
    rng = np.random.default_rng(4)
    for _ in range(10):
        xi = rng.normal(size=6) * 0.5
        Jl, Jr = densevo.se3_left_jacobian(xi), densevo.se3_right_jacobian(xi)
        h = 1e-6
        Nl, Nr = np.zeros((6, 6)), np.zeros((6, 6))
        T = densevo.se3_exp(xi)
        for k in range(6):
            d = np.zeros(6)
            d[k] = h
            Nl[:, k] = (densevo.se3_log(densevo.se3_exp(xi + d) @ np.linalg.inv(T))
                        - densevo.se3_log(densevo.se3_exp(xi - d) @ np.linalg.inv(T))) / (2 * h)
            Nr[:, k] = (densevo.se3_log(np.linalg.inv(T) @ densevo.se3_exp(xi + d))
                        - densevo.se3_log(np.linalg.inv(T) @ densevo.se3_exp(xi - d))) / (2 * h)
        np.testing.assert_allclose(Jl, Nl, atol=1e-7)
        np.testing.assert_allclose(Jr, Nr, atol=1e-7)


# --------------------------------------------------------------------------- validation

CAM = dict(fx=525.0, fy=525.0, cx=319.5, cy=239.5, width=640, height=480)


def camera(**over):
    kw = dict(CAM, **over)
    return densevo.PinholeCamera(kw["fx"], kw["fy"], kw["cx"], kw["cy"], kw["width"], kw["height"])


def test_bad_arguments_raise_value_error_naming_them():
    cam = camera()
    rgb = np.zeros((480, 640, 3), np.uint8)
    depth = np.full((480, 640), 5000, np.uint16)
    cases = [
        (lambda: densevo.RgbdFrame(rgb.astype(np.float64), depth, cam), "image"),
        (lambda: densevo.RgbdFrame(rgb[..., :2], depth, cam), "image"),
        (lambda: densevo.RgbdFrame(rgb, depth.astype(np.uint8), cam), "depth"),
        (lambda: densevo.RgbdFrame(rgb, depth[:, :320], cam), "depth"),
        (lambda: densevo.RgbdFrame(rgb[:240, :320], depth[:240, :320], cam), "camera"),
        (lambda: densevo.RgbdFrame(rgb, depth, cam, depth_scale=0.0), "depth_scale"),
        (lambda: densevo.RgbdFrame([[1, 2]], depth, cam), "image"),
        (lambda: densevo.PinholeCamera(-1, 525, 319.5, 239.5, 640, 480), "fx"),
        (lambda: densevo.PinholeCamera(525, float("nan"), 319.5, 239.5, 640, 480), "fy"),
        (lambda: densevo.PinholeCamera(525, 525, 319.5, 239.5, 640, 480, distortion=[1, 2]), "distortion"),
        (lambda: densevo.AlignOptions(levels=0), "levels"),
        (lambda: densevo.AlignOptions(weight="square"), "weight"),
        (lambda: densevo.AlignOptions(solver="newton"), "solver"),
        (lambda: densevo.AlignOptions(prior_information=[1, 2, 3]), "prior_information"),
        (lambda: densevo.AlignOptions(nonsense=1), "nonsense"),
        (lambda: densevo.AlignOptions(max_iterations_per_level=[0, 5]), "max_iterations_per_level[0]"),
        (lambda: densevo.se3_exp([1, 2, 3]), "xi"),
        (lambda: densevo.se3_log(np.eye(3)), "T"),
    ]
    for make, name in cases:
        with pytest.raises(ValueError) as info:
            make()
        assert name in str(info.value), (name, str(info.value))
    frame = densevo.RgbdFrame(rgb, depth, cam)
    with pytest.raises(ValueError, match="initial"):
        densevo.align(frame, frame, initial=np.eye(3))
    with pytest.raises(ValueError, match="initial"):
        densevo.align(frame, frame, initial=np.diag([2.0, 1, 1, 1]))


def test_numerical_trouble_is_a_status_not_an_exception():
    cam = camera()
    black = np.zeros((480, 640), np.uint8)
    depth = np.full((480, 640), 5000, np.uint16)
    f = densevo.RgbdFrame(black, depth, cam)
    r = densevo.align(f, f)
    assert not r.ok and r.status == "too_few_residuals"
    nodepth = densevo.RgbdFrame(black, np.zeros_like(depth), cam)
    assert not densevo.align(nodepth, nodepth).ok
    assert f.valid_depth_ratio == 1.0 and nodepth.valid_depth_ratio == 0.0


def test_zero_copy_inputs_accept_strided_views():
    # A channel-last RGB view of a larger buffer and a transposed-back depth view work without
    # a copy on the caller's side and give the same frame as contiguous arrays.
    rng = np.random.default_rng(5)
    big = rng.integers(0, 255, (480, 640, 4), dtype=np.uint8)
    view = big[:, :, :3]
    depth = rng.integers(3000, 9000, (640, 480), dtype=np.uint16).T
    cam = camera()
    a = densevo.RgbdFrame(view, depth, cam)
    b = densevo.RgbdFrame(np.ascontiguousarray(view), np.ascontiguousarray(depth), cam)
    np.testing.assert_array_equal(a.intensity(0), b.intensity(0))
    np.testing.assert_array_equal(a.depth(1), b.depth(1))


# --------------------------------------------------------------------------- known motion

def error_of(T_est, T_true):
    x = densevo.se3_log(np.linalg.inv(T_true) @ T_est)
    return 1000 * np.linalg.norm(x[:3]), np.degrees(np.linalg.norm(x[3:]))


MOTIONS = {
    "translation": [0.04, -0.02, 0.03, 0, 0, 0],
    "rotation": [0, 0, 0, np.radians(3.0), np.radians(-2.0), np.radians(1.5)],
    "combined": [0.03, 0.02, -0.03, np.radians(-2.0), np.radians(2.5), np.radians(1.0)],
    "largest": [0.035, -0.02, 0.025, np.radians(3.0), np.radians(-3.0), np.radians(2.0)],  # 4.7 cm, 4.7 deg
}


def frames_of(pair, gray=False):
    c = pair["camera"]
    cam = densevo.PinholeCamera(c.fx, c.fy, c.cx, c.cy, c.width, c.height)
    key = "gray" if gray else "rgb"
    return (densevo.RgbdFrame(pair[f"ref_{key}"], pair["ref_depth"], cam),
            densevo.RgbdFrame(pair[f"cur_{key}"], pair["cur_depth"], cam))


@pytest.mark.parametrize("name", list(MOTIONS))
def test_known_motion_without_noise(name):
    pair = synth.render_pair(np.array(MOTIONS[name]), noise=False, seed=1)
    ref, cur = frames_of(pair, gray=True)
    for solver in ("gn", "lm"):
        r = densevo.align(ref, cur, densevo.AlignOptions(solver=solver))
        assert r.ok, r
        t_mm, r_deg = error_of(r.T_cur_ref, pair["T_cur_ref"])
        assert t_mm < 1.0 and r_deg < 0.05, (name, solver, t_mm, r_deg)


@pytest.mark.parametrize("name", list(MOTIONS))
def test_known_motion_with_realistic_noise(name):
    # Intensity noise sigma 2/255 and 8-bit quantisation, Kinect axial depth noise, 2 % holes.
    pair = synth.render_pair(np.array(MOTIONS[name]), noise=True, seed=2)
    ref, cur = frames_of(pair)
    r = densevo.align(ref, cur)
    assert r.ok, r
    t_mm, r_deg = error_of(r.T_cur_ref, pair["T_cur_ref"])
    assert t_mm < 2.0 and r_deg < 0.1, (name, t_mm, r_deg)


def test_moving_object_student_t_robust_l2_not():
    t_errors, l2_errors = [], []
    for name in ("translation", "rotation", "combined"):
        pair = synth.render_pair(np.array(MOTIONS[name]), noise=True, moving_object=True, seed=1)
        assert 0.15 < pair["moving_coverage"][0] < 0.25
        ref, cur = frames_of(pair)
        t = densevo.align(ref, cur, densevo.AlignOptions(weight="student_t"))
        l2 = densevo.align(ref, cur, densevo.AlignOptions(weight="l2"))
        t_errors.append(error_of(t.T_cur_ref, pair["T_cur_ref"])[0])
        l2_errors.append(error_of(l2.T_cur_ref, pair["T_cur_ref"])[0])
    assert max(t_errors) < 5.0, t_errors
    # L2 is clearly worse: every case at least 3x the Student-t error, millimetres on average
    # (2.7 mm with the adaptive selection, whose points spread beyond the moving box's edges;
    # above 3 mm with the fixed threshold).
    for t_mm, l2_mm in zip(t_errors, l2_errors):
        assert l2_mm > 3 * t_mm, (t_errors, l2_errors)
    assert np.mean(l2_errors) > 2.0, l2_errors


# --------------------------------------------------------------------------- covariance

def test_covariance_is_consistent_nees():
    """Mean NEES of 120 noisy realisations of one rendered pair about their own mean lies in
    [3, 12] (6 is perfect); the mean error (bias from rendering and interpolation) is
    reported beside it."""
    cam_s = synth.Camera.default(320, 240)
    pair = synth.render_pair(np.array([0.02, -0.01, 0.015, 0.01, -0.02, 0.015]), noise=False,
                             camera=cam_s, seed=3)
    cam = densevo.PinholeCamera(cam_s.fx, cam_s.fy, cam_s.cx, cam_s.cy, cam_s.width, cam_s.height)
    rgb = {k: pair[f"{k}_rgb"].astype(np.float32) / 255.0 for k in ("ref", "cur")}
    rng = np.random.default_rng(0)
    errors, covs = [], []
    for _ in range(120):
        frames = {}
        for k in ("ref", "cur"):
            img = synth_noise.add_intensity_noise(rgb[k], rng)
            depth = synth_noise.add_depth_noise(pair[f"{k}_depth"], rng)
            frames[k] = densevo.RgbdFrame(img, depth, cam)
        r = densevo.align(frames["ref"], frames["cur"])
        assert r.ok, r
        errors.append(densevo.se3_log(np.linalg.inv(pair["T_cur_ref"]) @ r.T_cur_ref))
        covs.append(r.covariance)
    errors = np.array(errors)
    bias = errors.mean(axis=0)
    nees = np.mean([(e - bias) @ np.linalg.solve(C, e - bias) for e, C in zip(errors, covs)])
    print(f"mean NEES {nees:.2f}; bias {1000 * np.linalg.norm(bias[:3]):.3f} mm, "
          f"{np.degrees(np.linalg.norm(bias[3:])):.4f} deg")
    assert 3.0 <= nees <= 12.0, nees
    # Left covariance is the adjoint transport of the right one.
    A = densevo.se3_adjoint(r.T_cur_ref)
    np.testing.assert_allclose(r.covariance_left, A @ r.covariance @ A.T, rtol=1e-9, atol=1e-18)


# --------------------------------------------------------------------------- concurrency

def test_threads_give_the_same_results_as_sequential_calls():
    pairs = [synth.render_pair(np.array(MOTIONS[n]), noise=True, seed=4, camera=synth.Camera.default(320, 240))
             for n in ("translation", "rotation", "combined")]
    frames = [frames_of(p) for p in pairs]
    sequential = [densevo.align(a, b).T_cur_ref for a, b in frames]
    out = [None] * (3 * len(frames))

    def work(i):
        a, b = frames[i % len(frames)]
        out[i] = densevo.align(a, b).T_cur_ref

    threads = [threading.Thread(target=work, args=(i,)) for i in range(len(out))]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    for i, T in enumerate(out):
        np.testing.assert_array_equal(T, sequential[i % len(frames)])


@pytest.mark.skipif(not hasattr(os, "fork"), reason="needs os.fork")
def test_a_forked_child_aligns_with_threads():
    # Python's multiprocessing forks on Linux: a child must not wait for the worker threads of
    # the pools the parent made (it has none of them). A hanging child is killed by its alarm.
    a, b = frames_of(synth.render_pair(np.array(MOTIONS["combined"]), noise=True, seed=4,
                                       camera=synth.Camera.default(320, 240)))
    options = densevo.AlignOptions(threads=2)
    expected = densevo.align(a, b, options).T_cur_ref  # the parent's pool of 2 exists now
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child reports through its exit code
        code = 1
        try:
            signal.alarm(30)
            same = np.array_equal(densevo.align(a, b, options).T_cur_ref, expected)
            code = 0 if same else 2
        finally:
            os._exit(code)
    _, status = os.waitpid(pid, 0)
    assert os.WIFEXITED(status), f"the child hung or crashed (status {status})"
    assert os.WEXITSTATUS(status) == 0
    np.testing.assert_array_equal(densevo.align(a, b, options).T_cur_ref, expected)


# --------------------------------------------------------------------------- real data

@pytest.mark.skipif(not DATA.is_dir(), reason=f"real TUM data not found at {DATA}")
def test_real_pairs_against_interpolated_ground_truth():
    """Each consecutive pair of fr1/xyz (first 37 frames) against the ground truth
    interpolated at the colour timestamps. The bound (7 mm, 0.5 deg RMSE) is set by the data,
    not the tracker: mocap ground truth and colour images are not synchronised to better than
    ~10 ms (the rotation error is smallest with the ground truth shifted by -20 ms), and the
    Kinect's depth is taken ~15 ms before the colour at ~0.3 m/s, which leaves a
    frame-to-frame disagreement of a few mm that no tracker can remove. The test also
    requires a clear gain over assuming no motion."""
    seq = densevo.io.load_sequence(DATA)
    spec = seq.camera
    cam = densevo.PinholeCamera(spec.fx, spec.fy, spec.cx, spec.cy, spec.width, spec.height,
                                distortion=spec.distortion)
    frames = [densevo.RgbdFrame(*seq.read_frame(i), cam) for i in range(len(seq))]
    gt = seq.groundtruth
    slerp = Slerp(gt.timestamps, Rotation.from_matrix(gt.poses[:, :3, :3]))

    def gt_at(t):
        T = np.eye(4)
        T[:3, :3] = slerp([t]).as_matrix()[0]
        T[:3, 3] = [np.interp(t, gt.timestamps, gt.poses[:, a, 3]) for a in range(3)]
        return T

    poses = [gt_at(t) for t in seq.rgb_stamps]
    prev = np.eye(4)
    errs, zero = [], []
    for k in range(1, len(frames)):
        r = densevo.align(frames[k - 1], frames[k], initial=prev)
        assert r.ok, (k, r)
        prev = r.T_cur_ref
        T_true = np.linalg.inv(poses[k]) @ poses[k - 1]
        errs.append(error_of(r.T_cur_ref, T_true))
        zero.append(error_of(np.eye(4), T_true))
    errs, zero = np.array(errs), np.array(zero)
    rmse = np.sqrt(np.mean(errs ** 2, axis=0))
    rmse_zero = np.sqrt(np.mean(zero ** 2, axis=0))
    print(f"per-pair RMSE {rmse[0]:.2f} mm {rmse[1]:.3f} deg (no motion: {rmse_zero[0]:.2f} mm {rmse_zero[1]:.3f} deg)")
    assert rmse[0] < 7.0 and rmse[1] < 0.5
    assert rmse[0] < 0.75 * rmse_zero[0] and rmse[1] < 0.75 * rmse_zero[1]


# --------------------------------------------------------------------------- parallel policy

def test_thread_pool_spin_is_an_option_with_a_documented_default():
    before = densevo.thread_pool_spin_us()
    env = os.environ.get("DENSEVO_SPIN_US")
    if env is None:
        assert before == 30000
    try:
        densevo.set_thread_pool_spin_us(0)
        assert densevo.thread_pool_spin_us() == 0
        # Workers that sleep at once still give the same result, bit for bit.
        a, b = frames_of(synth.render_pair(np.array(MOTIONS["combined"]), noise=True, seed=4,
                                           camera=synth.Camera.default(320, 240)))
        options = densevo.AlignOptions(threads=2)
        sleeping = densevo.align(a, b, options).T_cur_ref
        densevo.set_thread_pool_spin_us(30000)
        np.testing.assert_array_equal(densevo.align(a, b, options).T_cur_ref, sleeping)
        for bad in (-1, 10_000_001):
            with pytest.raises(ValueError, match="spin_us"):
                densevo.set_thread_pool_spin_us(bad)
    finally:
        densevo.set_thread_pool_spin_us(before)


def test_buffer_cache_limits_are_configurable():
    before = densevo.buffer_cache_limits()
    assert before == (64 << 20, 128)
    try:
        densevo.set_buffer_cache_limits(max_bytes=0)
        assert densevo.buffer_cache_limits() == (0, 128)
        assert densevo.cached_buffer_bytes() == 0
        pair = synth.render_pair(np.array(MOTIONS["combined"]), noise=False, seed=1,
                                 camera=synth.Camera.default(320, 240))
        a, b = frames_of(pair)
        densevo.align(a, b)
        del a, b
        assert densevo.cached_buffer_bytes() == 0  # nothing kept
    finally:
        densevo.set_buffer_cache_limits(*before)
    assert densevo.buffer_cache_limits() == before
