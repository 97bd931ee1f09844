"""Reliability guarantees of densevo (docs/errors.md), each with its test.

- Tracking failures: a black frame, a textureless wall, a frame without depth, a frame of
  another sequence and a teleport of the camera, injected into a rendered sequence, are each
  reported as failed (status and covariance in the per-frame sidecar), through ``densevo run``
  in a subprocess and through :class:`densevo.Odometry`; tracking recovers on the next good
  frames and the summary counts the failures. No failed frame is ever reported as ok.
- Long runs: 2000 frames in a subprocess keep the peak memory flat and the time per frame
  constant.
- Interruption: SIGTERM (and a second signal) during ``densevo run`` leave a valid, flushed
  partial trajectory and sidecar; ``--resume`` from any frame gives the uninterrupted result.
- Concurrency: alignments from several Python threads that share frames whose pyramids are
  built lazily on first use equal sequential calls.
"""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

import densevo
from densevo import synth
from densevo.cli import main
from densevo.io import (
    Trajectory,
    load_sequence,
    read_frames,
    read_trajectory,
    sidecar_path,
    write_trajectory,
)
from densevo.odometry import UNKNOWN_COVARIANCE, Odometry, OdometryOptions

PACKAGE_PARENT = str(Path(densevo.__file__).resolve().parents[1])
W, H = 160, 120
RATE = 30.0
FRAMES = 30
OK_STATUSES = ("converged", "max_iterations")

# Injected failures (frame index -> what the frame shows).
BLACK, WALL, NO_DEPTH, FOREIGN, JUMP = 5, 10, 15, 20, 25
INJECTED = {BLACK: "black", WALL: "wall", NO_DEPTH: "no depth", FOREIGN: "foreign", JUMP: "jump"}
# From JUMP on, the camera is where the trajectory is JUMP_DT seconds later: 1.26 m from the last
# frame before the jump, beyond AlignOptions.max_translation (1 m), so no estimate of that frame
# against its predecessor can be right and ok at once.
JUMP_DT = 5.5
# The foreign frame: another room's textures seen from another trajectory (1.4 m, 80 deg away).
FOREIGN_SEED, FOREIGN_TIME = 5, 2.0


def subprocess_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = PACKAGE_PARENT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def densevo_cli(*args, **kwargs) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "densevo", *[str(a) for a in args]],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=subprocess_env(), **kwargs,
    )


# ------------------------------------------------------------------------------------------------
# sequences


def write_tum_folder(folder: Path, rgbs, depths, poses, camera: synth.Camera) -> Path:
    """A TUM-layout folder (PNG images, list files, ground truth, camera.txt) from arrays."""
    (folder / "rgb").mkdir(parents=True)
    (folder / "depth").mkdir()
    stamps = 1000.0 + np.arange(len(rgbs)) / RATE
    lines = []
    for i, (rgb, depth) in enumerate(zip(rgbs, depths)):
        name = f"{i:05d}.png"
        Image.fromarray(rgb).save(folder / "rgb" / name, compress_level=1)
        Image.fromarray(synth.depth_to_png16(depth)).save(folder / "depth" / name, compress_level=1)
        lines.append(f"{stamps[i]:.6f} rgb/{name} {stamps[i]:.6f} depth/{name}\n")
    (folder / "associations.txt").write_text("".join(lines))
    write_trajectory(folder / "groundtruth.txt", Trajectory(stamps, np.stack(poses)))
    (folder / "camera.txt").write_text(
        f"{camera.fx!r} {camera.fy!r} {camera.cx!r} {camera.cy!r} {camera.width} {camera.height}\n"
    )
    return folder


def render_failure_sequence(folder: Path) -> dict:
    """FRAMES frames of the slow synthetic trajectory at 160x120 with the INJECTED frames."""
    cam = synth.Camera.default(W, H)
    scene, traj = synth.Scene.default(0), synth.Trajectory("slow", 0)
    rng = np.random.default_rng(2024)
    rgbs, depths, poses = [], [], []
    for i in range(FRAMES):
        t = i / RATE + (JUMP_DT if i >= JUMP else 0.0)
        if i == FOREIGN:
            sc, T = synth.Scene.default(FOREIGN_SEED), synth.Trajectory("slow", FOREIGN_SEED).pose(
                FOREIGN_TIME)
        else:
            sc, T = scene, traj.pose(t)
        r = synth.render_layers(sc, cam, T, supersample=1)
        rgb = synth.add_intensity_noise(r.rgb, rng)
        depth = synth.add_depth_noise(r.depth, rng, cos_incidence=r.cos_incidence)
        if i == BLACK:
            rgb = np.zeros_like(rgb)
        elif i == WALL:
            # A plain wall 1.2 m ahead: uniform grey with sensor noise, valid depth everywhere.
            rgb = synth.add_intensity_noise(np.full((H, W, 3), 0.55, np.float32), rng)
            depth = synth.add_depth_noise(np.full((H, W), 1.2, np.float32), rng)
        elif i == NO_DEPTH:
            depth = np.zeros_like(depth)
        rgbs.append(rgb)
        depths.append(depth)
        poses.append(T)
    write_tum_folder(folder, rgbs, depths, poses, cam)
    return {"folder": folder, "poses": np.stack(poses), "camera": cam}


@pytest.fixture(scope="module")
def failure_seq(tmp_path_factory) -> dict:
    seq = render_failure_sequence(tmp_path_factory.mktemp("failures") / "room")
    poses = seq["poses"]
    # The injected frames are what they claim to be (checked on the ground truth).
    jump = densevo.se3_log(np.linalg.inv(poses[JUMP]) @ poses[JUMP - 1])
    assert np.linalg.norm(jump[:3]) > 1.1
    foreign = densevo.se3_log(np.linalg.inv(poses[FOREIGN]) @ poses[FOREIGN - 1])
    assert np.linalg.norm(foreign[:3]) > 1.0 and np.degrees(np.linalg.norm(foreign[3:])) > 45
    return seq


@pytest.fixture(scope="module")
def cli_run(failure_seq, tmp_path_factory) -> dict:
    """``densevo run --json`` of the failure sequence in a subprocess (the uninterrupted run)."""
    out = tmp_path_factory.mktemp("cli_run") / "traj.txt"
    proc = densevo_cli("run", failure_seq["folder"], "-o", out, "--json")
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    settings, rows = read_frames(sidecar_path(out))
    return {"path": out, "summary": json.loads(stdout), "stderr": stderr, "rows": rows,
            "trajectory": read_trajectory(out)}


def prediction(rows, i) -> np.ndarray:
    """Constant-velocity prediction of frame i's pose from the two poses before it."""
    T_last, T_prev = rows[i - 1].T_world_cam, rows[i - 2].T_world_cam
    return T_last @ np.linalg.inv(T_prev) @ T_last


def motion_error(T_est: np.ndarray, T_true: np.ndarray):
    e = densevo.se3_log(np.linalg.inv(T_true) @ T_est)
    return float(np.linalg.norm(e[:3])), float(np.degrees(np.linalg.norm(e[3:])))


def check_failure_reports(rows, gt_poses, label):
    """The guarantees on the per-frame results of the failure sequence."""
    assert [r.index for r in rows] == list(range(FRAMES)), label
    by_index = {r.index: r for r in rows}
    for k, what in INJECTED.items():
        r = by_index[k]
        # The central guarantee: a bad frame is never reported as ok.
        assert not r.ok and r.status not in OK_STATUSES + ("first",), (label, what, r.status)
    expected_status = {NO_DEPTH: "no_depth"}
    for k, status in expected_status.items():
        assert by_index[k].status == status, (label, by_index[k].status)
    failed = [r.index for r in rows if not r.ok]
    for i in failed:
        # A frame fails only when it is bad itself: a failed frame never becomes the
        # reference, the next frame is aligned against the last good one (or, after a jump,
        # against the first frame of the new place).
        assert i in INJECTED, (label, i, failed)
    for r in rows[1:]:
        if r.index not in INJECTED and r.reference_index not in INJECTED:
            assert r.ok, (label, r.index, r.status)
    for k in INJECTED:
        if k + 1 < FRAMES and k + 1 not in INJECTED:
            assert by_index[k + 1].ok, (label, "no recovery after", INJECTED[k])
            # No bad frame is a reference, except the jump frame (the first view of the new
            # place, with its predicted pose).
            if k != JUMP:
                assert by_index[k + 1].reference_index != k, (label, INJECTED[k])
    # After the teleport the frames are consistent with each other again: the first one after
    # the jump is tracked against the jump frame at once.
    assert by_index[JUMP + 1].ok and by_index[JUMP + 1].reference_index == JUMP, label

    for r in rows[1:]:
        cov = np.asarray(r.covariance)
        if r.ok:
            assert np.all(np.isfinite(cov)) and np.min(np.linalg.eigvalsh(cov)) > 0, label
            assert np.max(np.diag(cov)) < 1e-3, (label, r.index)  # under 3 cm / 1.8 deg
        else:
            # Nothing is known about a failed frame's pose, and the sidecar says so.
            np.testing.assert_array_equal(cov, UNKNOWN_COVARIANCE, err_msg=f"{label} {r.index}")
            if r.index >= 2:
                np.testing.assert_allclose(r.T_world_cam, prediction(rows, r.index), atol=1e-9,
                                           err_msg=f"{label}: failed frame {r.index}")
    # The motion of every frame tracked against a genuine view is right (the frame without
    # depth and the jump frame are genuine views; black, wall and foreign frames are not).
    not_views = (BLACK, WALL, FOREIGN)
    for r in rows[1:]:
        j = r.reference_index
        if r.ok and j not in not_views:
            est = np.linalg.inv(r.T_world_cam) @ by_index[j].T_world_cam
            true = np.linalg.inv(gt_poses[r.index]) @ gt_poses[j]
            dt, dr = motion_error(est, true)
            assert dt < 0.01 and dr < 0.5, (label, r.index, j, dt, dr)
    return failed


# ------------------------------------------------------------------------------------------------
# tracking failures


def test_cli_reports_each_bad_frame_as_failed_and_recovers(failure_seq, cli_run):
    rows = cli_run["rows"]
    failed = check_failure_reports(rows, failure_seq["poses"], "densevo run")
    summary = cli_run["summary"]
    assert summary["failures"] == len(failed) and summary["frames"] == FRAMES
    assert summary["skipped"] == 0
    assert f"{len(failed)} failed" in cli_run["stderr"]
    # The trajectory holds a pose for every frame, failed or not, in the sidecar's order.
    traj = cli_run["trajectory"]
    np.testing.assert_allclose(traj.timestamps, [r.timestamp for r in rows], rtol=0, atol=1e-9)
    np.testing.assert_allclose(traj.poses, np.stack([r.T_world_cam for r in rows]), atol=1e-9)


@pytest.mark.parametrize("mode", ["frame", "keyframe"])
def test_odometry_reports_each_bad_frame_as_failed_and_recovers(failure_seq, cli_run, mode):
    folder = failure_seq["folder"]
    seq = load_sequence(folder)
    c = failure_seq["camera"]
    odo = Odometry(densevo.PinholeCamera(c.fx, c.fy, c.cx, c.cy, c.width, c.height),
                   OdometryOptions(mode=mode))
    rows = []
    for i in range(len(seq)):
        rgb, depth = seq.read_frame(i)
        predicted = odo.predict()
        r = odo.track(rgb, depth, seq.timestamps[i], index=i)
        if not r.ok:
            np.testing.assert_array_equal(r.T_world_cam, predicted)
        rows.append(r)
    failed = check_failure_reports(rows, failure_seq["poses"], f"Odometry {mode}")
    assert odo.failures == len(failed) and odo.frames == FRAMES
    if mode == "frame":
        # The library and the command line agree frame by frame.
        cli_rows = cli_run["rows"]
        assert [r.status for r in rows] == [r.status for r in cli_rows]
        np.testing.assert_array_equal(np.stack([r.T_world_cam for r in rows]),
                                      np.stack([r.T_world_cam for r in cli_rows]))


def test_wrong_motion_is_never_reported_as_ok():
    """Jumps of every size and frames of other scenes, after three good frames: the frame is
    reported as failed, or its estimate is right. Some of these cases pass the photometric
    consistency test of the alignment with a wrong pose (a jump of 1 s and the frame of
    scene 3, with the alignment of this writing); the odometry's depth check catches them."""
    cam = synth.Camera.default(W, H)
    pin = densevo.PinholeCamera(*cam.as_tuple())
    scene, traj = synth.Scene.default(0), synth.Trajectory("slow", 0)
    rng = np.random.default_rng(11)
    cases = [("jump", dt, 0) for dt in (0.6, 1.0, 1.5, 2.0, 3.0, 4.0)]
    cases += [("foreign", t, seed) for t, seed in ((1.0, 1), (3.0, 2), (5.0, 3), (7.0, 4))]
    for kind, value, seed in cases:
        start = 1.0 + value
        poses = [traj.pose(start + k / RATE) for k in range(3)]
        if kind == "jump":
            sc, T_bad = scene, traj.pose(start + 2 / RATE + value)
        else:
            sc, T_bad = synth.Scene.default(seed), synth.Trajectory("slow", seed).pose(value)
        odo = Odometry(pin)
        result = None
        for k, (s, T) in enumerate([(scene, p) for p in poses] + [(sc, T_bad)]):
            r = synth.render_layers(s, cam, T, supersample=1)
            result = odo.track(synth.add_intensity_noise(r.rgb, rng),
                               synth.add_depth_noise(r.depth, rng, cos_incidence=r.cos_incidence),
                               k / RATE)
            if k < 3:
                assert result.ok, (kind, value, k)
        if not result.ok:
            continue
        assert kind == "jump", f"a frame of another scene reported as ok ({result.status})"
        est = result.T_cur_ref
        true = np.linalg.inv(T_bad) @ poses[-1]
        dt, dr = motion_error(est, true)
        assert dt < 0.01 and dr < 0.5, (kind, value, result.status, dt, dr)


# ------------------------------------------------------------------------------------------------
# long runs

LONG_RUN_CHILD = r"""
import json, resource, sys, time
import numpy as np
import densevo
from densevo import synth

data = np.load(sys.argv[1])
frames, mark = int(sys.argv[2]), int(sys.argv[3])
fx, fy, cx, cy, w, h = data["camera"].tolist()
odo = densevo.Odometry(densevo.PinholeCamera(fx, fy, cx, cy, int(w), int(h)))
rng = np.random.default_rng(7)
grays, depths, cosines = data["gray"], data["depth"], data["cos"]
views = len(grays)
# Fresh intensity and axial depth noise for every frame; the depth holes (the slow part of the
# depth noise model) come from a pool of masks.
holes = [synth.hole_mask(depths[0].shape, rng) for _ in range(16)]

def peak_kib():
    try:
        with open("/proc/self/status") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1])
    except OSError:
        pass
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)  # KiB on Linux

results = []   # kept, as run_sequence keeps them
cpu_ms = []
peak_mark = None
for i in range(frames):
    k = i % views
    gray = synth.add_intensity_noise(grays[k], rng)
    depth = synth.add_depth_noise(depths[k], rng, cos_incidence=cosines[k], hole_fraction=0.0)
    depth[holes[(7 * i) % len(holes)]] = 0.0
    t0 = time.thread_time()
    results.append(odo.track(gray, depth, i / 30.0))
    cpu_ms.append(1000.0 * (time.thread_time() - t0))
    if i + 1 == mark:
        peak_mark = peak_kib()
print(json.dumps({"peak_mark_kib": peak_mark, "peak_end_kib": peak_kib(), "cpu_ms": cpu_ms,
                  "wall_ms": [r.ms for r in results], "failures": odo.failures,
                  "frames": odo.frames}))
"""


def test_long_run_memory_flat_and_no_slowdown(tmp_path):
    """2000 frames at 160x120: 40 views of a closed loop (a 5 cm circle with a small yaw sway),
    each reused with fresh sensor noise, tracked in a subprocess that reports its peak resident
    memory (VmHWM) after 200 and after 2000 frames and the time of every frame.

    Bounds, chosen wide so that a loaded machine cannot fail them: the peak after 2000 frames
    is within 25 % of the peak after 200 (a leak of one 160x120 frame pyramid per frame would
    add over 300 MB), and the median time per frame of the last 200 frames is below twice that
    of the first 200. The time is the CPU time of the tracking thread (the alignment runs in it
    with the default ``threads=1``), not the wall time: other processes on a shared machine
    change the wall time of a frame by more than a factor of two between one minute and the
    next, but not the work the frame takes. The wall times are reported when the test fails."""
    frames, mark, views = 2000, 200, 40
    cam = synth.Camera.default(W, H)
    scene = synth.Scene.default(0)
    gray, depth, cos = [], [], []
    centre = np.array(synth.PAIR_T_WORLD_REF[:3, 3])
    for k in range(views):
        a = 2.0 * np.pi * k / views
        T = synth.look_pose(centre + 0.05 * np.array([np.cos(a), np.sin(a), 0.0]),
                            yaw=0.12 + 0.03 * np.sin(a), pitch=-0.28)
        r = synth.render_layers(scene, cam, T, supersample=1)
        gray.append(synth.to_gray(r.rgb))
        depth.append(r.depth)
        cos.append(r.cos_incidence)
    npz = tmp_path / "views.npz"
    np.savez(npz, gray=np.stack(gray), depth=np.stack(depth), cos=np.stack(cos),
             camera=np.array(cam.as_tuple(), dtype=np.float64))
    proc = subprocess.run([sys.executable, "-c", LONG_RUN_CHILD, str(npz), str(frames), str(mark)],
                          capture_output=True, text=True, env=subprocess_env(), timeout=600)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["frames"] == frames and out["failures"] == 0
    growth = out["peak_end_kib"] / out["peak_mark_kib"]
    assert growth < 1.25, (out["peak_mark_kib"], out["peak_end_kib"])
    cpu = np.array(out["cpu_ms"][1:])  # the first frame is not aligned
    wall = np.array(out["wall_ms"][1:])
    first, last = float(np.median(cpu[:mark])), float(np.median(cpu[-mark:]))
    assert last / first < 2.0, {
        "cpu_ms_first_200": first, "cpu_ms_last_200": last,
        "wall_ms_first_200": float(np.median(wall[:mark])),
        "wall_ms_last_200": float(np.median(wall[-mark:]))}


# ------------------------------------------------------------------------------------------------
# interruption


def pose_lines(path: Path) -> int:
    if not path.is_file():
        return 0
    return sum(1 for line in path.read_text().splitlines() if line and not line.startswith("#"))


def start_and_signal(folder: Path, out: Path, signals, after: int) -> subprocess.CompletedProcess:
    """Start ``densevo run``, wait for ``after`` poses, then deliver ``signals`` together.

    The process is stopped (SIGSTOP) while the signals are queued and continued afterwards, so
    they arrive in the middle of the run however fast the machine is, and all at once."""
    proc = densevo_cli("run", folder, "-o", out)
    deadline = time.monotonic() + 120
    while pose_lines(out) < after:
        if proc.poll() is not None:
            pytest.fail(f"run ended before {after} poses: {proc.stderr.read()}")
        if time.monotonic() > deadline:
            proc.kill()
            pytest.fail("no poses written in time")
        time.sleep(0.005)
    proc.send_signal(signal.SIGSTOP)
    assert pose_lines(out) < FRAMES, "the run must still be going when the signals arrive"
    for s in signals:
        proc.send_signal(s)
    proc.send_signal(signal.SIGCONT)
    stdout, stderr = proc.communicate(timeout=120)
    return subprocess.CompletedProcess(proc.args, proc.returncode, stdout, stderr)


def check_partial_files(out: Path, full_rows, stderr: str):
    """The partial trajectory and sidecar are valid, agree with each other and with the
    uninterrupted run, and the message says how far the run got."""
    settings, rows = read_frames(sidecar_path(out))
    traj = read_trajectory(out, allow_empty=True)
    n = len(rows)
    assert 0 < n < FRAMES
    # A second signal may stop the run between the two writes of one frame: the trajectory then
    # has the frame and the sidecar not yet (--resume rewrites both from the sidecar).
    assert n <= len(traj) <= n + 1
    match = re.search(r"interrupted after (\d+) of (\d+) frames", stderr)
    assert match and int(match.group(2)) == FRAMES, stderr
    assert int(match.group(1)) in (n, len(traj)), stderr
    np.testing.assert_allclose(traj.timestamps[:n], [r.timestamp for r in rows], atol=1e-9)
    np.testing.assert_allclose(traj.poses[:n], np.stack([r.T_world_cam for r in rows]), atol=1e-9)
    for a, b in zip(rows, full_rows):
        assert (a.index, a.status, a.ok) == (b.index, b.status, b.ok)
        np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
        np.testing.assert_array_equal(a.covariance, b.covariance)
    return n


def check_same_as_full(out: Path, full):
    _, rows = read_frames(sidecar_path(out))
    traj = read_trajectory(out)
    np.testing.assert_array_equal(traj.timestamps, full["trajectory"].timestamps)
    assert np.max(np.abs(traj.poses - full["trajectory"].poses)) < 1e-9
    assert [(r.index, r.status, r.ok, r.keyframe, r.reference_index) for r in rows] == [
        (r.index, r.status, r.ok, r.keyframe, r.reference_index) for r in full["rows"]]
    for a, b in zip(rows, full["rows"]):
        np.testing.assert_array_equal(a.T_world_cam, b.T_world_cam)
        np.testing.assert_array_equal(a.covariance, b.covariance)


def test_sigterm_leaves_valid_partial_files_and_resume_matches(failure_seq, cli_run, tmp_path):
    out = tmp_path / "part.txt"
    done = start_and_signal(failure_seq["folder"], out, [signal.SIGTERM], after=BLACK + 2)
    assert done.returncode == 143, done.stderr
    assert "Traceback" not in done.stderr and "Traceback" not in done.stdout
    n = check_partial_files(out, cli_run["rows"], done.stderr)
    assert n >= BLACK + 2, "the cut lies after the first failure"
    proc = densevo_cli("run", failure_seq["folder"], "-o", out, "--resume", "--json")
    stdout, stderr = proc.communicate(timeout=300)
    assert proc.returncode == 0, stderr
    summary = json.loads(stdout)
    assert summary["resumed_from"] == n and summary["frames"] == FRAMES
    assert summary["failures"] == cli_run["summary"]["failures"]
    check_same_as_full(out, cli_run)


def test_second_signal_still_leaves_resumable_files(failure_seq, cli_run, tmp_path):
    out = tmp_path / "part.txt"
    # Both arrive together: the first asks for a clean stop, the second interrupts at once.
    done = start_and_signal(failure_seq["folder"], out, [signal.SIGTERM, signal.SIGINT], after=3)
    assert done.returncode == 130, done.stderr
    assert "Traceback" not in done.stderr
    check_partial_files(out, cli_run["rows"], done.stderr)
    code = main(["run", str(failure_seq["folder"]), "-o", str(out), "--resume"])
    assert code == 0
    check_same_as_full(out, cli_run)


@pytest.mark.parametrize("cut", [BLACK, BLACK + 1, NO_DEPTH + 1, FOREIGN + 1, JUMP, JUMP + 1])
def test_resume_after_any_frame_matches_uninterrupted(failure_seq, cli_run, tmp_path, cut,
                                                      capsys):
    """An interruption after ``cut`` frames, made exact: the files of the uninterrupted run cut
    to their first ``cut`` frames, the last line half written. The cuts lie on and right after
    failed frames, where the restored state (reference, velocity, counters) is the hardest."""
    out = tmp_path / "cut.txt"
    full_traj = cli_run["path"].read_text().splitlines(keepends=True)
    header = [line for line in full_traj if line.startswith("#")]
    poses = [line for line in full_traj if not line.startswith("#")]
    out.write_text("".join(header + poses[:cut]) + poses[cut][:20])
    frames_lines = sidecar_path(cli_run["path"]).read_text().splitlines(keepends=True)
    sidecar_path(out).write_text("".join(frames_lines[: 2 + cut]) + frames_lines[2 + cut][:30])
    code = main(["run", str(failure_seq["folder"]), "-o", str(out), "--resume", "--json"])
    stdout, stderr = capsys.readouterr()
    assert code == 0, stderr
    summary = json.loads(stdout)
    assert summary["resumed_from"] == cut
    assert summary["failures"] == cli_run["summary"]["failures"]
    check_same_as_full(out, cli_run)


# ------------------------------------------------------------------------------------------------
# concurrency


def test_threads_sharing_lazily_built_frames_equal_sequential_calls():
    """Eight threads align four current frames against one reference frame that nobody has used
    yet (its pyramid, gradients and point sets are built by whichever thread comes first), two
    threads per current frame; and a chain a -> b -> c where b is the current frame of one
    thread and the reference of another at the same time. Repeated with fresh frames, with one
    and with two threads inside each alignment; every result must equal the sequential one
    bit for bit."""
    cam = synth.Camera.default(W, H)
    pin = densevo.PinholeCamera(*cam.as_tuple())
    scene, traj = synth.Scene.default(0), synth.Trajectory("slow", 0)
    rng = np.random.default_rng(5)
    arrays = []
    for k in range(5):
        r = synth.render_layers(scene, cam, traj.pose(0.5 + 0.05 * k), supersample=1)
        arrays.append((synth.add_intensity_noise(r.rgb, rng),
                       synth.add_depth_noise(r.depth, rng, cos_incidence=r.cos_incidence)))

    def frames():
        return [densevo.RgbdFrame(rgb, depth, pin) for rgb, depth in arrays]

    def key(res):
        return (res.status, res.iterations, res.T_cur_ref.tobytes(), res.covariance.tobytes(),
                res.cost, res.inlier_ratio)

    # jobs: (reference index, current index)
    jobs = [(0, c) for c in (1, 2, 3, 4) for _ in range(2)] + [(1, 2), (2, 3), (3, 4)]
    for threads in (1, 2):
        options = densevo.AlignOptions(threads=threads)
        expected = {}
        for a, b in set(jobs):
            f = frames()  # fresh frames: nothing shared, nothing built before
            expected[(a, b)] = key(densevo.align(f[a], f[b], options))
        for _ in range(3):
            f = frames()
            out = [None] * len(jobs)
            barrier = threading.Barrier(len(jobs))

            def work(i):
                a, b = jobs[i]
                barrier.wait()
                out[i] = key(densevo.align(f[a], f[b], options))

            workers = [threading.Thread(target=work, args=(i,)) for i in range(len(jobs))]
            for t in workers:
                t.start()
            for t in workers:
                t.join()
            for i, (a, b) in enumerate(jobs):
                assert out[i] == expected[(a, b)], (threads, a, b)
        assert all(v[0] in OK_STATUSES for v in expected.values())
