"""Tests of densevo.odometry: options, tracking, failures, keyframes, sequences and resuming."""

from __future__ import annotations

import math
import shutil
import warnings
from pathlib import Path

import numpy as np
import pytest

import densevo
from densevo.errors import InputError
from densevo.eval import ate
from densevo.io import load_sequence
from densevo.odometry import (
    FrameResult,
    FrameSkippedWarning,
    Odometry,
    OdometryOptions,
    align_options_from_dict,
    align_options_to_dict,
    differential_entropy,
    run_sequence,
)
from helpers import write_room

REPO = Path(__file__).resolve().parents[2]
FR1_DIR = REPO.parent / "shared" / "data" / "tum_fr1_xyz_first37"
FRAMES = 20


@pytest.fixture(scope="module")
def synth_dir(tmp_path_factory) -> Path:
    """20 frames at 320x240 of the synthetic room (slow motion, with noise)."""
    return write_room(tmp_path_factory, "odometry", FRAMES, 320, 240, seed=3, folder="seq")


@pytest.fixture(scope="module")
def synth_seq(synth_dir):
    return load_sequence(synth_dir)


def camera_of(seq_dir: Path) -> densevo.PinholeCamera:
    fx, fy, cx, cy, w, h = (float(v) for v in
                            (seq_dir / "camera.txt").read_text().splitlines()[-1].split())
    return densevo.PinholeCamera(fx, fy, cx, cy, int(w), int(h))


@pytest.fixture(scope="module")
def frame_run(synth_seq, synth_dir):
    return run_sequence(synth_seq, OdometryOptions(mode="frame"), camera=camera_of(synth_dir))


def poses(results):
    return np.stack([r.T_world_cam for r in results])


# ------------------------------------------------------------------------------------------------
# options


def test_options_defaults_validate_and_copy():
    o = OdometryOptions()
    o.validate()
    assert o.mode in ("frame", "keyframe") and o.use_prior is False
    c = o.copy()
    c.align.levels = 2
    assert o.align.levels == 4, "copy() must not share the AlignOptions"
    eff = OdometryOptions(use_prior=True, prior_information=[1, 2, 3, 4, 5, 6]).effective_align()
    np.testing.assert_array_equal(eff.prior_information, np.diag([1.0, 2, 3, 4, 5, 6]))
    no_prior = OdometryOptions(use_prior=False, prior_information=[1, 2, 3, 4, 5, 6])
    assert not np.any(no_prior.effective_align().prior_information)


@pytest.mark.parametrize(
    "kwargs, word",
    [
        (dict(mode="sliding"), "mode"),
        (dict(use_prior="yes"), "use_prior"),
        (dict(prior_information=[1, 2, 3]), "prior_information"),
        (dict(prior_information=-np.eye(6)), "positive semi-definite"),
        (dict(keyframe_max_translation=0.0), "keyframe_max_translation"),
        (dict(keyframe_max_rotation_deg=float("nan")), "keyframe_max_rotation_deg"),
        (dict(keyframe_min_entropy_ratio=1.0), "keyframe_min_entropy_ratio"),
        (dict(depth_scale=-1.0), "depth_scale"),
        (dict(min_depth=2.0, max_depth=1.0), "min_depth"),
    ],
)
def test_options_reject_bad_values(kwargs, word):
    with pytest.raises(InputError, match=word):
        OdometryOptions(**kwargs).validate()
    with pytest.raises(ValueError):
        Odometry(densevo.PinholeCamera(500, 500, 160, 120, 320, 240), OdometryOptions(**kwargs))


def test_options_from_dict_flat_and_nested():
    o = OdometryOptions.from_dict(
        {"mode": "keyframe", "levels": 3, "align": {"weight": "huber", "weight_param": 0.1},
         "odometry": {"use_prior": True}, "depth_scale": 1000}
    )
    assert (o.mode, o.align.levels, o.align.weight, o.use_prior) == ("keyframe", 3, "huber", True)
    assert o.depth_scale == 1000.0 and isinstance(o.depth_scale, float)
    assert math.isclose(o.align.weight_param, 0.1, rel_tol=1e-6)  # stored as float32
    with pytest.raises(InputError, match="unknown option 'levles' \\(did you mean 'levels'"):
        OdometryOptions.from_dict({"levles": 3})
    # The prior's information is the odometry's, wherever it is written.
    o = OdometryOptions.from_dict({"align": {"prior_information": [7] * 6}, "use_prior": True})
    np.testing.assert_array_equal(o.effective_align().prior_information, 7 * np.eye(6))
    with pytest.raises(InputError, match="unknown option \\[align\\] 'mode'"):
        OdometryOptions.from_dict({"align": {"mode": "frame"}})
    with pytest.raises(InputError, match="levels"):
        OdometryOptions.from_dict({"levels": 0})
    with pytest.raises(InputError, match="levels: expected int"):
        OdometryOptions.from_dict({"levels": "four"})
    with pytest.raises(InputError, match="levels: expected a number"):
        OdometryOptions.from_dict({"levels": True})


def test_align_options_dict_round_trip():
    a = densevo.AlignOptions(levels=3, weight="tukey", solver="lm", max_iterations_per_level=[5, 6])
    d = align_options_to_dict(a)
    b = align_options_from_dict(d)
    assert align_options_to_dict(b) == d
    assert d["levels"] == 3 and d["weight"] == "tukey" and d["max_iterations_per_level"] == [5, 6]


def test_differential_entropy_closed_form():
    sig = np.array([1e-3, 2e-3, 3e-3, 1e-4, 2e-4, 3e-4])
    C = np.diag(sig**2)
    expected = 0.5 * (6 * (1 + math.log(2 * math.pi)) + float(np.sum(np.log(sig**2))))
    assert math.isclose(differential_entropy(C), expected, rel_tol=1e-12)
    # A more uncertain estimate has a larger (less negative) entropy.
    assert differential_entropy(4 * C) > differential_entropy(C)
    assert math.isnan(differential_entropy(np.zeros((6, 6))))


# ------------------------------------------------------------------------------------------------
# tracking


def test_frame_mode_tracks_synthetic_sequence(frame_run, synth_seq):
    results = frame_run.results
    assert [r.index for r in results] == list(range(FRAMES))
    first = results[0]
    assert first.status == "first" and first.ok and first.keyframe
    np.testing.assert_array_equal(first.T_world_cam, np.eye(4))
    assert all(r.ok for r in results), [r.status for r in results]
    assert all(r.reference_index == r.index - 1 for r in results[1:])
    for r in results[1:]:
        assert r.iterations > 0 and r.ms > 0
        assert r.covariance.shape == (6, 6) and np.all(np.linalg.eigvalsh(r.covariance) > 0)
        # Chaining: T_world_cur = T_world_ref @ T_cur_ref^-1.
        np.testing.assert_allclose(
            results[r.index - 1].T_world_cam @ np.linalg.inv(r.T_cur_ref), r.T_world_cam,
            atol=1e-12,
        )
    np.testing.assert_allclose(
        [r.timestamp for r in results], synth_seq.timestamps[:FRAMES], rtol=0, atol=0
    )
    err = ate(synth_seq.groundtruth, frame_run.trajectory)
    assert err.rmse < 0.005, err.rmse
    assert frame_run.failures == 0 and frame_run.tracked == FRAMES and not frame_run.skipped
    assert frame_run.fps > 0 and frame_run.median_ms > 0
    assert frame_run.odometry.frames == FRAMES and frame_run.odometry.failures == 0


def test_keyframe_mode_keeps_keyframes(synth_seq, synth_dir):
    opts = OdometryOptions(mode="keyframe", keyframe_max_translation=0.03)
    run = run_sequence(synth_seq, opts, camera=camera_of(synth_dir))
    results = run.results
    keyframes = [r.index for r in results if r.keyframe]
    assert keyframes[0] == 0 and 1 < len(keyframes) < FRAMES
    current = 0
    for r in results[1:]:
        assert r.reference_index == current, "each frame is aligned against the last keyframe"
        assert r.ok and (math.isnan(r.entropy_ratio) or r.entropy_ratio > 0)
        if r.keyframe:
            current = r.index
    # The translation threshold is what made keyframes here: each keyframe is > 3 cm from the
    # previous one, non-keyframes within it.
    for r in results[1:]:
        moved = np.linalg.norm(r.T_cur_ref[:3, 3])
        assert (moved > 0.03) == r.keyframe or r.entropy_ratio < 0.9
    assert ate(synth_seq.groundtruth, run.trajectory).rmse < 0.005
    assert run.odometry.keyframes == len(keyframes)


def test_entropy_ratio_and_thresholds_decide_keyframes(synth_seq, synth_dir):
    cam = camera_of(synth_dir)
    loose = dict(keyframe_max_translation=10.0, keyframe_max_rotation_deg=90.0)
    never = run_sequence(synth_seq, OdometryOptions(mode="keyframe", keyframe_min_entropy_ratio=0,
                                                    **loose), max_frames=8, camera=cam)
    assert [r.keyframe for r in never.results] == [True] + [False] * 7
    assert all(r.reference_index == 0 for r in never.results[1:])
    assert never.results[1].entropy_ratio == 1.0
    eager = run_sequence(synth_seq, OdometryOptions(mode="keyframe",
                                                    keyframe_min_entropy_ratio=0.9999, **loose),
                         max_frames=FRAMES, camera=cam)
    # With a threshold just below 1 any growth of the uncertainty starts a new keyframe. Over a
    # few slow frames the entropy need not grow (it varies by a few 0.1 % from frame to frame),
    # so the whole sequence is tracked.
    ratios = [r.entropy_ratio for r in eager.results[2:] if not math.isnan(r.entropy_ratio)]
    assert sum(r.keyframe for r in eager.results) > 1
    for r in eager.results[1:]:
        if r.entropy_ratio != 1.0:
            assert r.keyframe == (r.entropy_ratio < 0.9999)
    assert ratios


def test_track_arrays_and_initial_pose(synth_seq, synth_dir):
    cam = camera_of(synth_dir)
    T0 = np.eye(4)
    T0[:3, :3] = densevo.so3_exp(np.array([0.1, -0.2, 0.3]))
    T0[:3, 3] = [1.0, 2.0, 3.0]
    odo = Odometry(cam, OdometryOptions(mode="frame"), initial_pose=T0)
    plain = Odometry(cam)
    out, ref = [], []
    for i in range(4):
        rgb, depth = synth_seq.read_frame(i)
        out.append(odo.track(rgb, depth, synth_seq.timestamps[i]))
        ref.append(plain.track(rgb, depth, synth_seq.timestamps[i]))
    assert isinstance(out[0], FrameResult) and out[0].status == "first"
    np.testing.assert_array_equal(out[0].T_world_cam, T0)
    assert [r.index for r in out] == [0, 1, 2, 3]
    # A different world frame, the same relative motion.
    for a, b in zip(out, ref):
        np.testing.assert_allclose(a.T_world_cam, T0 @ b.T_world_cam, atol=1e-9)
    with pytest.raises(InputError, match="RgbdFrame"):
        odo.track_frame(np.zeros((240, 320)), 0.0)
    with pytest.raises(InputError, match="initial_pose"):
        Odometry(cam, initial_pose=np.ones((4, 4)))


def test_constant_velocity_prediction_is_the_initial_guess(synth_seq, synth_dir):
    cam = camera_of(synth_dir)
    odo = Odometry(cam)
    assert odo.predict() is None
    frames = [odo.make_frame(*synth_seq.read_frame(i)) for i in range(3)]
    r0 = odo.track_frame(frames[0], 0.0)
    np.testing.assert_array_equal(odo.predict(), r0.T_world_cam)  # no motion yet
    r1 = odo.track_frame(frames[1], 1.0)
    predicted = odo.predict()
    # Constant velocity: the next pose repeats the last relative motion.
    np.testing.assert_allclose(predicted, r1.T_world_cam @ np.linalg.inv(r0.T_world_cam)
                               @ r1.T_world_cam, atol=1e-12)
    r2 = odo.track_frame(frames[2], 2.0)
    # The prediction is close to the estimate for this smooth motion.
    assert np.linalg.norm(predicted[:3, 3] - r2.T_world_cam[:3, 3]) < 0.002


def test_failed_frame_takes_prediction_and_tracking_recovers(synth_seq, synth_dir):
    cam = camera_of(synth_dir)
    odo = Odometry(cam, OdometryOptions(mode="frame"))
    bad = 8
    results = []
    for i in range(14):
        rgb, depth = synth_seq.read_frame(i)
        if i == bad:
            rgb = np.zeros_like(rgb)  # a black image: no gradients, nothing to align
            predicted = odo.predict()
        results.append(odo.track(rgb, depth, synth_seq.timestamps[i], index=i))
    failed = results[bad]
    assert not failed.ok and failed.status in ("too_few_residuals", "degenerate", "inconsistent")
    np.testing.assert_allclose(failed.T_world_cam, predicted, atol=1e-12)
    assert not failed.keyframe, "a failed frame is not chained as if it were good"
    # The next frame is aligned against the last good frame, with the prediction.
    assert results[bad + 1].reference_index == bad - 1 and results[bad + 1].ok
    assert odo.failures >= 1 and odo.failures == sum(not r.ok for r in results)
    assert all(r.ok for r in results[bad + 2:]), "tracking recovers after the failure"
    from densevo.io import Trajectory

    est = Trajectory(np.array([r.timestamp for r in results]), poses(results))
    assert ate(synth_seq.groundtruth, est).rmse < 0.01


def test_failed_frame_in_keyframe_mode_keeps_the_keyframe(synth_seq, synth_dir):
    cam = camera_of(synth_dir)
    odo = Odometry(cam, OdometryOptions(mode="keyframe"))
    for i in range(6):
        rgb, depth = synth_seq.read_frame(i)
        before = odo.reference_index
        r = odo.track(np.zeros_like(rgb) if i == 3 else rgb, depth, float(i))
        if i == 3:
            assert not r.ok and not r.keyframe and odo.reference_index == before
        if i == 4:
            assert r.ok and r.reference_index != 3
    assert odo.failures == 1


def test_joint_depth_term_runs_and_stays_accurate(synth_seq, synth_dir):
    options = OdometryOptions.from_dict({"align": {"joint_depth": True,
                                                   "joint_depth_information": 0.1}})
    assert options.align.joint_depth and options.align.joint_depth_information == 0.1
    run = run_sequence(synth_seq, options, max_frames=10, camera=camera_of(synth_dir))
    assert all(r.ok for r in run.results)
    assert ate(synth_seq.groundtruth, run.trajectory).rmse < 0.005


def test_joint_depth_term_rejects_a_geometric_weight(synth_seq, synth_dir):
    cam = camera_of(synth_dir)
    odo = Odometry(cam)
    frame = odo.make_frame(*synth_seq.read_frame(0))
    options = densevo.AlignOptions()
    options.joint_depth = True
    options.geometric_weight = 0.1
    with pytest.raises(ValueError, match="geometric_weight"):
        densevo.align(frame, frame, options)


def test_failed_frames_in_a_row_keep_rotations(synth_seq, synth_dir):
    # Predictions of predictions (frames failing in a row) stay rigid motions: the writer
    # rejects a pose whose rotation block is not a rotation.
    cam = camera_of(synth_dir)
    odo = Odometry(cam)
    for i in range(40):
        rgb, depth = synth_seq.read_frame(min(i, 3))
        r = odo.track(np.zeros_like(rgb) if i >= 3 else rgb, depth, float(i))
        R = r.T_world_cam[:3, :3]
        assert np.abs(R @ R.T - np.eye(3)).max() < 1e-12 and np.linalg.det(R) > 0
    assert odo.failures == 37 and odo.reference_index == 2


def test_motion_prior_option_runs_and_stays_accurate(synth_seq, synth_dir):
    run = run_sequence(synth_seq, OdometryOptions(use_prior=True), max_frames=10,
                       camera=camera_of(synth_dir))
    assert all(r.ok for r in run.results)
    assert ate(synth_seq.groundtruth, run.trajectory).rmse < 0.005


# ------------------------------------------------------------------------------------------------
# sequences


def test_prefetch_does_not_change_results(synth_seq, synth_dir, frame_run):
    cam = camera_of(synth_dir)
    sync = run_sequence(synth_seq, OdometryOptions(mode="frame"), max_frames=6, prefetch=0,
                        camera=cam)
    np.testing.assert_array_equal(poses(sync.results), poses(frame_run.results[:6]))
    with pytest.raises(InputError, match="prefetch"):
        run_sequence(synth_seq, prefetch=-1)
    with pytest.raises(InputError, match="max_frames"):
        run_sequence(synth_seq, max_frames=0)


def test_on_frame_and_should_stop(synth_seq, synth_dir):
    seen = []
    run = run_sequence(synth_seq, max_frames=10, camera=camera_of(synth_dir),
                       on_frame=seen.append, should_stop=lambda: len(seen) >= 3)
    assert run.interrupted and run.tracked == 3 and run.next_index == 3 and run.total == 10
    assert [r.index for r in seen] == [0, 1, 2]


def corrupt_copy(src: Path, dst: Path, index: int) -> Path:
    shutil.copytree(src, dst)
    seq = load_sequence(dst)
    path = seq.rgb_paths[index]
    path.write_bytes(path.read_bytes()[:200])  # a truncated PNG
    return dst


def test_corrupt_frame_in_the_middle_is_skipped_with_warning(synth_dir, tmp_path):
    folder = corrupt_copy(synth_dir, tmp_path / "seq", 4)
    seq = load_sequence(folder)
    with pytest.warns(FrameSkippedWarning, match="frame 4"):
        run = run_sequence(seq, max_frames=8, camera=camera_of(folder))
    assert [i for i, _ in run.skipped] == [4]
    assert [r.index for r in run.results] == [0, 1, 2, 3, 5, 6, 7]
    assert all(r.ok for r in run.results)
    assert run.results[4].reference_index == 3
    calls = []
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        run_sequence(seq, max_frames=6, camera=camera_of(folder),
                     on_skip=lambda i, msg: calls.append((i, msg)))
    assert len(calls) == 1 and calls[0][0] == 4 and "cannot read image" in calls[0][1]


def test_unreadable_first_frame_is_an_error(synth_dir, tmp_path):
    folder = corrupt_copy(synth_dir, tmp_path / "seq", 0)
    with pytest.raises(InputError, match="cannot read image"):
        run_sequence(load_sequence(folder), max_frames=3, camera=camera_of(folder))


def test_camera_size_mismatch_is_an_error(synth_seq):
    with pytest.raises(InputError, match="does not match"):
        run_sequence(synth_seq, max_frames=2)  # default camera: the 640x480 preset


@pytest.mark.parametrize("mode", ["frame", "keyframe"])
def test_resume_gives_the_uninterrupted_result(synth_seq, synth_dir, mode):
    cam = camera_of(synth_dir)
    opts = OdometryOptions(mode=mode, keyframe_max_translation=0.02)
    full = run_sequence(synth_seq, opts, max_frames=14, camera=cam)
    cut = 7
    if mode == "keyframe":
        # Cut two frames after a keyframe, so the restored state needs the keyframe's images,
        # its pose and the entropy of the first frame tracked against it.
        flags = [r.keyframe for r in full.results]
        starts = [k for k in range(1, 11) if flags[k] and not flags[k + 1] and not flags[k + 2]]
        assert starts and sum(flags) >= 3, flags
        cut = starts[-1] + 2
    part = run_sequence(synth_seq, opts, max_frames=cut + 1, camera=cam)
    np.testing.assert_array_equal(poses(part.results), poses(full.results[: cut + 1]))
    rest = run_sequence(synth_seq, opts, max_frames=14, camera=cam, resume=part.results)
    assert rest.tracked == 14 - cut - 1 and len(rest.results) == 14
    np.testing.assert_array_equal(poses(rest.results), poses(full.results))
    assert [r.keyframe for r in rest.results] == [r.keyframe for r in full.results]
    assert rest.odometry.keyframes == full.odometry.keyframes
    for a, b in zip(rest.results[cut + 1:], full.results[cut + 1:]):
        assert a.status == b.status and a.iterations == b.iterations
        np.testing.assert_array_equal(a.covariance, b.covariance)


def test_record_sequence_writes_files_that_resume_exactly(synth_seq, synth_dir, tmp_path,
                                                          frame_run):
    """The library path of ``densevo run``: the trajectory and the per-frame resume file are
    written as the frames are tracked, and a run cut short continues from them to the result of
    the uninterrupted run."""
    from densevo.io import CameraSpec, load_resume_state, read_frames, read_trajectory
    from densevo.io import run_settings, sidecar_path
    from densevo.runner import record_sequence

    cam = camera_of(synth_dir)
    spec = CameraSpec(cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height)
    opts = OdometryOptions(mode="frame")
    settings = run_settings(synth_seq, spec, opts)
    traj = tmp_path / "est.txt"
    seen = []
    part = record_sequence(synth_seq, opts, traj, camera=spec, settings=settings, max_frames=8,
                           on_frame=lambda r: seen.append(len(read_frames(sidecar_path(traj))[1])))
    assert seen == list(range(1, 9))  # each row is on disk when on_frame runs
    stored, rows = read_frames(sidecar_path(traj))
    assert stored == settings and len(rows) == 8 and len(read_trajectory(traj)) == 8
    np.testing.assert_array_equal(poses(rows), poses(part.results))

    history, note = load_resume_state(traj, sidecar_path(traj), settings)
    assert note is None and len(history) == 8
    rest = record_sequence(synth_seq, opts, traj, camera=spec, settings=settings,
                           history=history)
    assert rest.tracked == FRAMES - 8
    np.testing.assert_array_equal(poses(rest.results), poses(frame_run.results))
    _, rows = read_frames(sidecar_path(traj))
    np.testing.assert_array_equal(poses(rows), poses(frame_run.results))
    assert len(read_trajectory(traj)) == FRAMES

    other = OdometryOptions(mode="keyframe")
    with pytest.raises(InputError, match="other settings"):
        load_resume_state(traj, sidecar_path(traj), run_settings(synth_seq, spec, other))


def test_restore_checks_its_input(synth_dir):
    odo = Odometry(camera_of(synth_dir))
    with pytest.raises(InputError, match="empty history"):
        odo.reference_position([])
    with pytest.raises(InputError, match="RgbdFrame"):
        odo.restore([], None)


# ------------------------------------------------------------------------------------------------
# real data


def test_real_tum_frames_track_accurately():
    if not (FR1_DIR / "rgb.txt").is_file():
        pytest.skip(f"real TUM fr1/xyz chunk not available at {FR1_DIR}")
    seq = load_sequence(FR1_DIR)
    run = run_sequence(seq, OdometryOptions(), max_frames=10)
    assert all(r.ok for r in run.results)
    err = ate(seq.groundtruth, run.trajectory)
    assert err.rmse < 0.01, err.rmse
