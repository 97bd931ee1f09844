"""Tests of the viewer: residual and weight images (numpy only) and ``densevo run --rerun``,
whose recording is read back headless with rerun's own reader (extra [viz]; skipped without)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

import densevo
from densevo.io import read_trajectory
from densevo.viz.residuals import photometric_residuals, student_t_scale, student_t_weights
from helpers import cli, write_room

FRAMES = 8


pytestmark = pytest.mark.usefixtures("in_tmp")


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory) -> Path:
    return write_room(tmp_path_factory, "viz", FRAMES, 160, 120, seed=2)


def chunks_of(path: Path):
    pytest.importorskip("rerun", reason="needs the optional extra [viz] (rerun-sdk)")
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        out.setdefault(chunk.entity_path.lstrip("/"), []).append(chunk)
    return out


def column(chunks, name):
    values = []
    for c in chunks:
        batch = c.to_record_batch()
        values += batch.column(name).to_pylist()
    return values


# ------------------------------------------------------------------------------------------------
# residuals (numpy only)


def test_student_t_scale_and_weights():
    rng = np.random.default_rng(1)
    r = 0.02 * rng.standard_t(5.0, size=200000)
    # For t-distributed residuals with nu = 5 the fixed point is the distribution's scale.
    assert student_t_scale(r) == pytest.approx(0.02, rel=0.02)
    w = student_t_weights(np.array([0.0, 0.02, np.nan]), 0.02)
    assert w[0] == pytest.approx(6.0 / 5.0) and w[1] == pytest.approx(1.0) and np.isnan(w[2])
    assert np.isnan(student_t_scale(np.array([np.nan])))
    assert student_t_scale(np.zeros(10)) == 0.0


def test_residuals_are_small_at_the_true_motion_and_large_elsewhere():
    from densevo import synth

    T_cur_ref = synth.se3_exp([0.03, -0.01, 0.02, 0.01, -0.02, 0.005])
    pair = synth.render_pair(T_cur_ref, camera=synth.Camera.default(320, 240))
    cam = densevo.PinholeCamera(*pair["camera"].as_tuple())
    ref = densevo.RgbdFrame(pair["ref_rgb"], pair["ref_depth"], cam)
    cur = densevo.RgbdFrame(pair["cur_rgb"], pair["cur_depth"], cam)
    K = np.asarray(cam.K)
    r_true, w_true, s_true = photometric_residuals(ref.intensity(0), ref.depth(0),
                                                    cur.intensity(0), K, T_cur_ref)
    r_id, w_id, s_id = photometric_residuals(ref.intensity(0), ref.depth(0), cur.intensity(0),
                                             K, np.eye(4))
    assert np.isfinite(r_true).sum() > 1000
    assert np.nanmedian(np.abs(r_true)) < 0.01
    assert np.nanmedian(np.abs(r_id)) > 3 * np.nanmedian(np.abs(r_true))
    assert s_id > s_true
    assert np.nanmax(w_true) <= 1.0 + 1e-6 and np.nanmin(w_true) > 0.0
    assert np.array_equal(np.isnan(r_true), np.isnan(w_true))


# ------------------------------------------------------------------------------------------------
# densevo run --rerun


def test_without_rerun_the_flag_names_the_extra_in_one_line(seq_dir, capsys, monkeypatch):
    monkeypatch.setitem(sys.modules, "rerun", None)  # "import rerun" raises ImportError
    code, out, err = cli(capsys, "run", seq_dir, "--rerun", "out.rrd")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("densevo: error: "), err
    assert "densevo[viz]" in lines[0]
    assert not Path("out.rrd").exists() and not Path("room.densevo.txt").exists()


def test_residual_flag_needs_rerun(seq_dir, capsys):
    code, _, err = cli(capsys, "run", seq_dir, "--rerun-residuals")
    assert code == 1 and "--rerun-residuals needs --rerun" in err


def test_recording_holds_images_depth_and_one_pose_per_frame(seq_dir, capsys):
    pytest.importorskip("rerun", reason="needs the optional extra [viz] (rerun-sdk)")
    code, out, err = cli(capsys, "run", seq_dir, "-o", "t.txt", "--rerun", "run.rrd",
                         "--rerun-residuals")
    assert code == 0, err
    chunks = chunks_of(Path("run.rrd"))
    for entity in ("world", "world/camera", "world/camera/image", "world/camera/image/rgb",
                   "world/camera/image/depth", "world/trajectory", "residuals/photometric",
                   "residuals/weight", "tracking/ms"):
        assert entity in chunks, (entity, sorted(chunks))
    # One pose per frame, on the frame timeline, equal to the written trajectory.
    cam = chunks["world/camera"]
    frames = column(cam, "frame")
    assert sorted(frames) == list(range(FRAMES))
    translations = np.array([t[0] for t in column(cam, "Transform3D:translation")])
    order = np.argsort(frames)
    traj = read_trajectory("t.txt")
    assert np.allclose(translations[order], traj.positions, atol=1e-6)
    # The Pinhole is static and carries the camera; depth and colour come every frame.
    pinhole = chunks["world/camera/image"]
    assert all(c.is_static for c in pinhole)
    K = np.array(column(pinhole, "Pinhole:image_from_camera")[0]).reshape(3, 3).T
    fx, fy, cx, cy = np.loadtxt(seq_dir / "camera.txt")[:4]
    assert np.allclose(K, [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    assert sorted(column(chunks["world/camera/image/depth"], "frame")) == list(range(FRAMES))
    assert sorted(column(chunks["world/camera/image/rgb"], "frame")) == list(range(FRAMES))
    # Residuals for every frame with a reference (all but the first).
    assert sorted(column(chunks["residuals/weight"], "frame")) == list(range(1, FRAMES))
    # The trajectory grows by one point per frame.
    strips = column(chunks["world/trajectory"], "LineStrips3D:strips")
    assert sorted(len(s[0]) for s in strips) == list(range(1, FRAMES + 1))
    # The time timeline holds the frames' timestamps.
    times = column(cam, "time")
    assert len(times) == FRAMES


def test_keyframe_mode_logs_keyframes_and_graphs_can_be_logged(seq_dir, tmp_path, capsys):
    pytest.importorskip("rerun", reason="needs the optional extra [viz] (rerun-sdk)")
    code, _, err = cli(capsys, "run", seq_dir, "-o", "k.txt", "--mode", "keyframe", "--rerun",
                       "kf.rrd")
    assert code == 0, err
    assert "world/keyframes" in chunks_of(Path("kf.rrd"))
    assert "residuals/weight" not in chunks_of(Path("kf.rrd"))

    from densevo.io import load_sequence
    from densevo.viz.rerun_log import RerunLogger

    seq = load_sequence(seq_dir)
    logger = RerunLogger(densevo.io.CameraSpec(*np.loadtxt(seq_dir / "camera.txt")[:4],
                                               160, 120), seq.read_frame,
                         save=tmp_path / "graph.rrd")
    poses = {k: np.eye(4) for k in (0, 3, 6)}
    for k, T in poses.items():
        T[0, 3] = 0.1 * k
    logger.set_time(6, 1000.2)
    logger.log_graph(poses, [(0, 6), (0, 3), (3, 99)])
    logger.close()
    chunks = chunks_of(tmp_path / "graph.rrd")
    edges = column(chunks["world/loop_edges"], "LineStrips3D:strips")[0]
    assert len(edges) == 2  # the edge to an unknown keyframe is left out
    points = column(chunks["world/keyframes"], "Points3D:positions")[0]
    assert np.allclose(np.array(points)[:, 0], [0.0, 0.3, 0.6])


def test_a_run_without_the_flags_imports_neither_rerun_nor_open3d(seq_dir, tmp_path):
    import os
    import subprocess

    code = (
        "import sys\n"
        "from densevo.cli import main\n"
        f"status = main(['run', {str(seq_dir)!r}, '--max-frames', '3', '-o', "
        f"{str(tmp_path / 't.txt')!r}])\n"
        "loaded = [m for m in ('rerun', 'open3d', 'densevo.viz', 'densevo.recon') "
        "if m in sys.modules]\n"
        "print(status, loaded)\n"
    )
    env = dict(os.environ)
    env["PYTHONPATH"] = str(Path(densevo.__file__).resolve().parents[1]) + os.pathsep + env.get(
        "PYTHONPATH", "")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True).stdout
    assert out.strip().splitlines()[-1] == "0 []", out


def test_rerun_without_file_display_or_viewer_fails_before_tracking(seq_dir, capsys, monkeypatch):
    pytest.importorskip("rerun", reason="needs the optional extra [viz] (rerun-sdk)")
    from densevo.cli import viewer_cmd

    monkeypatch.setattr(viewer_cmd, "viewer_listening", lambda port=9876: False)
    monkeypatch.setattr(viewer_cmd, "has_display", lambda: False)
    code, out, err = cli(capsys, "run", seq_dir, "--rerun")
    assert code == 1
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "give --rerun FILE.rrd" in lines[0], err
    assert not Path("room.densevo.txt").exists()
