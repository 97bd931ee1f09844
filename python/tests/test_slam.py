"""Tests of densevo.slam: the g2o file, the GTSAM conventions, SLAM on the synthetic loop
sequence (accuracy, a wrong loop edge), and ``densevo run --mode slam`` on bad input,
interruption and --resume."""

from __future__ import annotations

import builtins
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from densevo import se3_exp
from densevo.io import load_sequence, read_trajectory
from densevo.odometry import Odometry, OdometryOptions
from densevo.slam import Edge, PoseGraph, SlamOptions, format_g2o, read_g2o, write_g2o
from densevo.slam.graph import distance_angle, relative
from helpers import assert_one_line_error, cli

gtsam = pytest.importorskip("gtsam", reason="SLAM needs the optional extra densevo[slam] (gtsam)")

from densevo.cli.report import evaluate  # noqa: E402
from densevo.slam.optimizer import optimize_poses  # noqa: E402
from densevo.slam.runner import run_slam  # noqa: E402

LOOP_FRAMES = 120
pytestmark = pytest.mark.usefixtures("in_tmp")


def _random_pose(rng, scale=1.0):
    return se3_exp(np.concatenate([rng.normal(0, scale, 3), rng.normal(0, 0.5, 3)]))


def _random_covariance(rng):
    A = rng.normal(size=(6, 6))
    return (A @ A.T + 6 * np.eye(6)) * 1e-6


def _random_graph(seed=0, n=6):
    rng = np.random.default_rng(seed)
    g = PoseGraph()
    poses = [np.eye(4)] + [_random_pose(rng) for _ in range(n - 1)]
    for k, T in enumerate(poses):
        g.add_keyframe(10 * k, 1000.0 + k / 3.0, T)
    for k in range(1, n):
        g.add_edge(Edge(k - 1, k, _random_pose(rng, 0.1), _random_covariance(rng), "odometry"))
    g.add_edge(Edge(0, n - 1, _random_pose(rng, 0.1), _random_covariance(rng), "loop"))
    g.add_edge(Edge(1, n - 2, _random_pose(rng, 0.1), _random_covariance(rng), "loop"))
    g.add_edge(Edge(2, 3, _random_pose(rng, 0.1), _random_covariance(rng), "prediction"))
    return g


# ------------------------------------------------------------------------------------------------
# g2o


def test_g2o_round_trip(tmp_path):
    g = _random_graph()
    path = tmp_path / "graph.g2o"
    write_g2o(path, g)
    back = read_g2o(path)
    assert back.same_as(g, atol=1e-12)
    assert [e.kind for e in back.edges] == [e.kind for e in g.edges]
    assert [k.index for k in back.keyframes] == [k.index for k in g.keyframes]
    text = path.read_text()
    assert text.count("VERTEX_SE3:QUAT") == 6 and text.count("EDGE_SE3:QUAT") == 8
    assert "FIX 0" in text
    # Writing the read graph and reading it again gives the same graph once more.
    path2 = tmp_path / "again.g2o"
    write_g2o(path2, back)
    assert read_g2o(path2).same_as(g, atol=1e-12)
    # A changed measurement is not the same graph.
    other = _random_graph(seed=1)
    assert not back.same_as(other)


def test_g2o_information_is_in_g2o_error_coordinates(tmp_path):
    """g2o's EDGE_SE3:QUAT error is [t; q_xyz] of inv(meas) inv(X_i) X_j. For a small
    perturbation ``T_true = T_cur_ref exp(delta)`` the g2o error is ``D delta`` with
    D = diag(1,1,1,1/2,1/2,1/2), so the written information must be D^-1 C^-1 D^-1."""
    rng = np.random.default_rng(3)
    g = PoseGraph()
    g.add_keyframe(0, 0.0, np.eye(4))
    g.add_keyframe(1, 1.0, np.eye(4))
    C = _random_covariance(rng)
    T = _random_pose(rng, 0.2)
    g.add_edge(Edge(0, 1, T, C))
    fields = format_g2o(g).splitlines()[-1].split()
    assert fields[:3] == ["EDGE_SE3:QUAT", "1", "0"]
    info = np.zeros((6, 6))
    info[np.triu_indices(6)] = [float(x) for x in fields[10:]]
    info = info + np.triu(info, 1).T
    delta = rng.normal(size=6) * 1e-4
    from densevo.io import rotation_to_quaternion

    E = np.linalg.inv(T) @ (T @ se3_exp(delta))
    q = rotation_to_quaternion(E[:3, :3])
    e_g2o = np.concatenate([E[:3, 3], q[:3]])
    cost_g2o = e_g2o @ info @ e_g2o
    cost = delta @ np.linalg.inv(C) @ delta
    assert cost_g2o == pytest.approx(cost, rel=1e-3)


def test_g2o_reports_malformed_lines(tmp_path):
    path = tmp_path / "bad.g2o"
    path.write_text("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\nEDGE_SE3:QUAT 0 1 0 0\n")
    with pytest.raises(ValueError, match=r"bad\.g2o:2: EDGE_SE3:QUAT needs"):
        read_g2o(path)
    path.write_text("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n" + "EDGE_SE3:QUAT 0 7 " + "0 " * 6 + "1 "
                    + "1 0 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0 0 1 0 1\n")
    with pytest.raises(ValueError, match="no keyframe with id 7"):
        read_g2o(path)


def test_write_g2o_to_a_missing_folder_names_the_file(tmp_path):
    with pytest.raises(ValueError, match="cannot write graph file .*nowhere"):
        write_g2o(tmp_path / "nowhere" / "g.g2o", _random_graph())


# ------------------------------------------------------------------------------------------------
# optimiser conventions


def test_optimizer_recovers_consistent_graph():
    rng = np.random.default_rng(5)
    truth = [np.eye(4)] + [_random_pose(rng, 0.3) for _ in range(4)]
    kfs_graph = PoseGraph()
    for k, T in enumerate(truth):
        noisy = T if k == 0 else T @ se3_exp(rng.normal(0, 0.02, 6))
        kfs_graph.add_keyframe(k, float(k), noisy)
    for a, b, kind in ((0, 1, "odometry"), (1, 2, "odometry"), (2, 3, "odometry"),
                       (3, 4, "odometry"), (0, 4, "loop"), (1, 3, "loop")):
        kfs_graph.add_edge(Edge(a, b, relative(truth[a], truth[b]), np.eye(6) * 1e-6, kind))
    res = optimize_poses(kfs_graph.keyframes, kfs_graph.edges)
    for k, T in enumerate(truth):
        assert np.allclose(res.poses[k], T, atol=1e-6)


def test_optimizer_uses_densevo_covariance_order():
    """Two edges between the same keyframes disagree; one is confident in translation (the
    first three of densevo's [v; w]), the other in rotation. The optimum takes each part from
    the edge that is confident in it, which fails if the [v; w] -> [w; v] swap is wrong."""
    g = PoseGraph()
    g.add_keyframe(0, 0.0, np.eye(4))
    g.add_keyframe(1, 1.0, np.eye(4))
    A = se3_exp([0.1, 0, 0, 0, 0, 0.0])   # T_cur_ref: 10 cm along x, no rotation
    B = se3_exp([0.0, 0, 0, 0, 0, 0.2])   # no translation, 0.2 rad about z
    tight, loose = 1e-8, 1e2
    g.add_edge(Edge(0, 1, A, np.diag([tight] * 3 + [loose] * 3)))
    g.add_edge(Edge(0, 1, B, np.diag([loose] * 3 + [tight] * 3)))
    res = optimize_poses(g.keyframes, g.edges)
    T_cur_ref = relative(res.poses[0], res.poses[1])
    # rotation from B; translation from A: in the right perturbation T = A exp(delta) the
    # translation part of delta is ~0
    assert distance_angle(T_cur_ref)[1] == pytest.approx(np.degrees(0.2), abs=1e-3)
    delta = np.linalg.inv(A) @ T_cur_ref
    assert np.linalg.norm(delta[:3, 3]) < 1e-4


def test_optimizer_process_gives_the_in_process_result():
    from densevo.slam.worker import OptimizerProcess

    g = _random_graph(seed=3, n=8)
    kwargs = dict(covariance_scale=400.0, loop_covariance_scale=10.0, kernel="cauchy",
                  kernel_width=4.0, max_iterations=50)
    here = optimize_poses(g.keyframes, g.edges, **kwargs)
    worker = OptimizerProcess(nice=5)
    try:
        there = worker.optimize(g.keyframes, g.edges, **kwargs)
        assert there.iterations == here.iterations
        for k in here.poses:
            assert np.allclose(there.poses[k], here.poses[k], atol=1e-12)
        with pytest.raises(ValueError, match="unknown kernel"):  # errors come back as such
            optimize_poses(g.keyframes, g.edges, kernel="tukey")
        from densevo.slam.worker import WorkerError

        with pytest.raises(WorkerError, match="unknown kernel"):
            worker.optimize(g.keyframes, g.edges, kernel="tukey")
        assert worker.alive  # a failed request does not end it
    finally:
        worker.close()
    assert not worker.alive


def test_slam_falls_back_when_the_optimizer_process_dies(loop_dir):
    from densevo.slam import Slam
    from densevo.slam.worker import WorkerError

    seq = load_sequence(loop_dir)
    with Slam(_camera(seq), SlamOptions()) as slam:
        assert slam._worker is not None and slam._worker.alive
        slam._worker._proc.kill()
        slam._worker._proc.wait()
        with pytest.raises(WorkerError):
            slam._worker.optimize([], [])
        for i in range(40):
            rgb, depth = seq.read_frame(i)
            slam.track(rgb, depth, float(seq.timestamps[i]))
        slam.optimize()
        assert len(slam.keyframes) >= 2
        assert slam.stats.optimizations > 0
        assert slam.stats.process_failures >= 1


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="per-thread niceness is Linux's")
def test_backend_thread_priority_is_lowered():
    import threading

    from densevo.slam.system import _lower_thread_priority

    seen = {}

    def body():
        tid = threading.get_native_id()
        before = os.getpriority(os.PRIO_PROCESS, tid)
        _lower_thread_priority(3)
        seen["delta"] = os.getpriority(os.PRIO_PROCESS, tid) - before
        seen["main"] = os.getpriority(os.PRIO_PROCESS, main_tid)

    main_tid = threading.get_native_id()
    main_before = os.getpriority(os.PRIO_PROCESS, main_tid)
    t = threading.Thread(target=body)
    t.start()
    t.join()
    assert seen["delta"] == min(3, 19 - main_before)
    assert seen["main"] == main_before  # the tracking thread keeps its priority


def test_slam_options_validate():
    with pytest.raises(ValueError, match="odometry.mode must be 'keyframe'"):
        SlamOptions(odometry=OdometryOptions(mode="frame")).validate()
    with pytest.raises(ValueError, match="loop_kernel"):
        SlamOptions(loop_kernel="tukey").validate()
    with pytest.raises(ValueError, match="loop_max_distance"):
        SlamOptions(loop_max_distance=-1.0).validate()
    with pytest.raises(ValueError, match="unknown SLAM option 'loop_radius'"):
        SlamOptions.from_dict({"loop_radius": 1.0})
    with pytest.raises(ValueError, match="backend_nice"):
        SlamOptions(backend_nice=20).validate()
    with pytest.raises(ValueError, match="backend_process"):
        SlamOptions(backend_process="yes").validate()


# ------------------------------------------------------------------------------------------------
# the synthetic loop


@pytest.fixture(scope="module")
def loop_dir(tmp_path_factory) -> Path:
    synth = pytest.importorskip("densevo.synth")
    out = tmp_path_factory.mktemp("slam") / "loop"
    synth.write_sequence(out, frames=LOOP_FRAMES, motion="loop", width=160, height=120, seed=0,
                         supersample=1)
    return out


def _camera(seq):
    from densevo.cli.run import _image_size, resolve_camera

    return resolve_camera(seq, None, _image_size(seq.rgb_paths[0]))[0]


@pytest.fixture(scope="module")
def loop_run(loop_dir):
    seq = load_sequence(loop_dir)
    run = run_slam(seq, SlamOptions(), camera=_camera(seq))
    yield seq, run
    run.slam.close()


def _ate(seq, traj) -> float:
    return float(evaluate(seq.groundtruth, traj).ate.rmse)


def test_loop_sequence_returns_to_its_start(loop_dir):
    gt = read_trajectory(loop_dir / "groundtruth.txt")
    assert len(gt) == LOOP_FRAMES
    assert np.allclose(gt.poses[0], gt.poses[-1], atol=1e-6)
    d, a = distance_angle(relative(gt.poses[0], gt.poses[LOOP_FRAMES // 2]))
    assert d > 0.3  # it does go somewhere


def test_slam_on_loop_beats_frame_odometry_by_three(loop_run):
    seq, run = loop_run
    odo = Odometry(_camera(seq), OdometryOptions(mode="frame"))
    poses = []
    for i in range(len(seq)):
        rgb, depth = seq.read_frame(i)
        poses.append(odo.track(rgb, depth, float(seq.timestamps[i])).T_world_cam)
    from densevo.io import Trajectory

    frame_ate = _ate(seq, Trajectory(np.asarray(seq.timestamps), np.stack(poses)))
    slam_ate = _ate(seq, run.trajectory)
    assert run.slam.stats.loops > 0
    assert slam_ate <= frame_ate / 3.0, (slam_ate, frame_ate)
    first, last = run.trajectory.poses[0], run.trajectory.poses[-1]
    assert np.linalg.norm(last[:3, 3] - first[:3, 3]) < 0.01
    assert distance_angle(relative(first, last))[1] < 1.0


def test_slam_with_the_joint_term_closes_the_loop(loop_dir):
    # The loop alignments use the odometry's joint term as it is (no geometric_weight with it).
    seq = load_sequence(loop_dir)
    options = SlamOptions()
    options.odometry.align.joint_depth = True
    options.odometry.align.joint_depth_stride = 4
    run = run_slam(seq, options, camera=_camera(seq))
    try:
        assert run.slam.stats.loops > 0
        first, last = run.trajectory.poses[0], run.trajectory.poses[-1]
        assert np.linalg.norm(last[:3, 3] - first[:3, 3]) < 0.02
    finally:
        run.slam.close()


def test_run_slam_times_every_tracking_call(loop_run):
    seq, run = loop_run
    assert len(run.track_ms) == run.tracked == len(run.results)
    aligned = [t for r, t in zip(run.results, run.track_ms) if r.status != "first"]
    assert run.median_ms == pytest.approx(float(np.median(aligned)))
    # the call's wall time includes the alignment's
    assert all(t >= r.ms for r, t in zip(run.results, run.track_ms))


def test_every_frame_is_relative_to_its_optimised_keyframe(loop_run):
    seq, run = loop_run
    poses = {kf.index: kf.T_world_kf for kf in run.slam.keyframes}
    for r in run.results:
        if r.index in poses:
            assert np.allclose(r.T_world_cam, poses[r.index])
        else:
            assert np.allclose(r.T_world_cam, poses[r.reference_index] @ np.linalg.inv(r.T_cur_ref))


def test_wrong_loop_edge_barely_changes_the_ate(loop_run):
    seq, run = loop_run
    slam = run.slam
    before = _ate(seq, slam.trajectory())
    kfs = slam.keyframes
    a, b = kfs[1].id, kfs[len(kfs) // 2].id
    T_true = relative(kfs[a].T_world_kf, kfs[b].T_world_kf)
    wrong = T_true @ se3_exp([0.5, 0.0, 0.0, 0.0, 0.0, np.radians(20.0)])
    confident = min((e.covariance for e in slam.graph.edges), key=lambda C: np.trace(C))
    slam.add_loop_edge(a, b, wrong, confident)
    slam._optimize_graph()
    after = _ate(seq, slam.trajectory())
    assert abs(after - before) < 0.1 * before, (before, after)


def test_slam_api_tracks_arrays(loop_dir):
    from densevo.slam import Slam

    seq = load_sequence(loop_dir)
    with Slam(_camera(seq), SlamOptions(background=False)) as slam:
        for i in range(12):
            rgb, depth = seq.read_frame(i)
            r = slam.track(rgb, depth, float(seq.timestamps[i]))
            assert r.index == i
        slam.optimize()
        traj = slam.trajectory()
        assert len(traj) == 12 and len(slam.keyframes) >= 2
        assert len(slam.graph.edges) >= len(slam.keyframes) - 1
        assert _ate(seq, traj) < 0.01


# ------------------------------------------------------------------------------------------------
# the command line


def test_cli_slam_writes_trajectory_frames_and_graph(loop_dir, tmp_path, capsys):
    out = tmp_path / "loop.txt"
    code, stdout, err = cli(capsys, "run", loop_dir, "--mode", "slam", "-o", out,
                            "--max-frames", 40)
    assert code == 0, err
    traj = read_trajectory(out)
    assert len(traj) == 40
    graph = read_g2o(tmp_path / "loop.txt.g2o")
    assert len(graph) >= 2
    assert (tmp_path / "loop.txt.frames.csv").is_file()
    assert "keyframes" in err and "ATE RMSE" in stdout
    # keyframe poses in the trajectory are the graph's (to the file's rounding)
    for index, T in ((k.index, k.T_world_kf) for k in graph.keyframes):
        assert np.allclose(traj.poses[index], T, atol=1e-5)


def test_cli_slam_one_frame(loop_dir, tmp_path, capsys):
    out = tmp_path / "one.txt"
    code, stdout, err = cli(capsys, "run", loop_dir, "--mode", "slam", "-o", out,
                            "--max-frames", 1)
    assert code == 0, err
    assert "only one frame" in err
    assert len(read_trajectory(out)) == 1
    assert len(read_g2o(tmp_path / "one.txt.g2o")) == 1


def test_cli_slam_tracking_fails_throughout(loop_dir, tmp_path, capsys):
    import shutil

    from PIL import Image

    seq_dir = tmp_path / "nodepth"
    shutil.copytree(loop_dir, seq_dir)
    for p in sorted((seq_dir / "depth").iterdir())[1:20]:
        Image.fromarray(np.zeros((120, 160), np.uint16)).save(p)
    out = tmp_path / "fail.txt"
    code, stdout, err = cli(capsys, "run", seq_dir, "--mode", "slam", "-o", out,
                            "--max-frames", 20)
    assert code == 0, err
    assert "tracking failed on all 19 frames after the first" in err
    assert len(read_trajectory(out)) == 20
    # A failed frame is never chained nor made a keyframe (it is tracked again from the last
    # good reference), so the graph keeps the first keyframe only, and it is still written.
    assert len(read_g2o(tmp_path / "fail.txt.g2o")) == 1


def test_cli_slam_unwritable_graph_fails_before_tracking(loop_dir, tmp_path, capsys):
    out = tmp_path / "keep.txt"
    out.write_text("# an earlier trajectory\n")
    code, _, err = cli(capsys, "run", loop_dir, "--mode", "slam", "-o", out,
                       "--graph", tmp_path / "missing" / "g.g2o")
    assert_one_line_error(code, err, match="cannot write graph file")
    assert out.read_text() == "# an earlier trajectory\n"
    (tmp_path / "adir").mkdir()
    code, _, err = cli(capsys, "run", loop_dir, "--mode", "slam", "-o", out,
                       "--graph", tmp_path / "adir")
    assert_one_line_error(code, err, match="it is a folder")


def test_cli_slam_graph_write_failure_keeps_the_trajectory(loop_dir, tmp_path, capsys,
                                                          monkeypatch):
    import densevo.slam as dslam

    def fail(path, graph):
        raise dslam.g2o.InputError(f"cannot write graph file {path}: disk full")

    monkeypatch.setattr(dslam, "write_g2o", fail)
    out = tmp_path / "t.txt"
    code, _, err = cli(capsys, "run", loop_dir, "--mode", "slam", "-o", out, "--max-frames", 8)
    assert_one_line_error(code, err, match="the trajectory is written")
    assert len(read_trajectory(out)) == 8


def test_cli_slam_resume_refuses_in_one_line(loop_dir, tmp_path, capsys):
    code, _, err = cli(capsys, "run", loop_dir, "--mode", "slam", "-o", tmp_path / "r.txt",
                       "--resume")
    assert_one_line_error(code, err, match="cannot resume a --mode slam run")


def test_cli_slam_interrupted_leaves_valid_files(loop_dir, tmp_path, capsys, monkeypatch):
    import densevo.cli.run as run_mod

    calls = {"n": 0}

    def stop_after(self):
        calls["n"] += 1
        if calls["n"] > 15:
            self.signum = 2
        return self.signum is not None

    monkeypatch.setattr(run_mod.StopSignals, "__call__", stop_after)
    out = tmp_path / "int.txt"
    code, _, err = cli(capsys, "run", loop_dir, "--mode", "slam", "-o", out)
    assert code == 130, err
    assert "interrupted after 15 of" in err
    traj = read_trajectory(out)
    assert len(traj) == 15
    graph = read_g2o(tmp_path / "int.txt.g2o")
    kf = {k.index: k.T_world_kf for k in graph.keyframes}
    for i, T in kf.items():
        assert np.allclose(traj.poses[i], T, atol=1e-5)
    assert not list(tmp_path.glob("*.tmp"))


def test_cli_slam_without_gtsam_names_the_extra(loop_dir, tmp_path, capsys, monkeypatch):
    real_import = builtins.__import__

    def no_gtsam(name, *args, **kwargs):
        if name == "gtsam" or name.startswith("gtsam."):
            raise ImportError("No module named 'gtsam'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_gtsam)
    code, _, err = cli(capsys, "run", loop_dir, "--mode", "slam", "-o", tmp_path / "x.txt")
    assert_one_line_error(code, err, match="pip install 'densevo[slam]'")


FR1_DIR = Path(__file__).resolve().parents[3] / "shared" / "data" / "tum_fr1_xyz_first37"


def test_fr1_xyz_37_slam_no_worse_than_odometry():
    if not FR1_DIR.is_dir():
        pytest.skip(f"real TUM fr1/xyz chunk not available at {FR1_DIR}")
    from densevo.odometry import run_sequence

    seq = load_sequence(FR1_DIR)
    odo = run_sequence(seq, OdometryOptions(mode="frame"))
    run = run_slam(seq, SlamOptions())
    run.slam.close()
    assert _ate(seq, run.trajectory) <= _ate(seq, odo.trajectory)
