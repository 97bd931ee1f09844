"""Tests of the densevo command line: every command, bad input, interruption and resuming."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

import densevo
from densevo.cli import main
from densevo.io import load_sequence, read_trajectory
from helpers import assert_one_line_error, cli, write_room

REPO = Path(__file__).resolve().parents[2]
FR1_DIR = REPO.parent / "shared" / "data" / "tum_fr1_xyz_first37"
FRAMES = 20
PACKAGE_PARENT = str(Path(densevo.__file__).resolve().parents[1])


pytestmark = pytest.mark.usefixtures("in_tmp")


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory) -> Path:
    """20 frames at 320x240 of the synthetic room, with camera.txt and groundtruth.txt."""
    return write_room(tmp_path_factory, "cli", FRAMES, 320, 240, seed=1)


def subprocess_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = PACKAGE_PARENT + os.pathsep + env.get("PYTHONPATH", "")
    return env


def copy_seq(seq_dir: Path, dst: Path) -> Path:
    shutil.copytree(seq_dir, dst)
    return dst


def frames_rows(path: Path):
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# densevo frames v1 ")
    header = lines[1].split(",")
    return header, [dict(zip(header, line.split(","))) for line in lines[2:]]


@pytest.fixture(scope="module")
def full_run(seq_dir, tmp_path_factory):
    """An uninterrupted ``densevo run`` of the whole synthetic sequence."""
    out = tmp_path_factory.mktemp("full") / "full.txt"
    assert main(["run", str(seq_dir), "-o", str(out)]) == 0
    return out


# ------------------------------------------------------------------------------------------------
# run


def test_run_json_plot_and_sidecar(seq_dir, tmp_path, capsys):
    traj = tmp_path / "traj.txt"
    plot = tmp_path / "run.png"
    code, out, err = cli(capsys, "run", seq_dir, "-o", traj, "--json", "--plot", plot)
    assert code == 0, err
    lines = out.strip().splitlines()
    assert len(lines) == 1, "--json prints exactly one object on stdout"
    obj = json.loads(lines[0])
    for key in ("frames", "failures", "skipped", "ate_rmse_m", "rpe_trans_m_per_s",
                "rpe_rot_deg_per_s", "rpe_trans_m_per_frame", "fps", "median_ms_per_frame",
                "trajectory"):
        assert key in obj, key
    assert obj["frames"] == FRAMES and obj["failures"] == 0 and obj["skipped"] == 0
    assert 0 < obj["ate_rmse_m"] < 0.005
    assert obj["rpe_trans_m_per_frame"] < 0.002 and obj["rpe_rot_deg_per_s"] < 1.0
    assert obj["fps"] > 0 and obj["median_ms_per_frame"] > 0
    assert Path(obj["trajectory"]) == traj and obj["camera_source"].endswith("camera.txt")
    assert plot.stat().st_size > 10_000 and (tmp_path / "run_errors.png").stat().st_size > 10_000
    est = read_trajectory(traj)
    assert len(est) == FRAMES
    np.testing.assert_allclose(est.timestamps, load_sequence(seq_dir).timestamps)
    header, rows = frames_rows(Path(str(traj) + ".frames.csv"))
    assert header[:7] == ["index", "timestamp", "status", "ok", "iterations", "ms", "keyframe"]
    assert sum(h.startswith("c") for h in header) == 21
    assert [int(r["index"]) for r in rows] == list(range(FRAMES))
    assert rows[0]["status"] == "first" and all(r["ok"] == "1" for r in rows)
    # The final summary line on stderr (stderr is not a terminal here: no bar).
    assert "tracked 20 frames" in err and "fps" in err and "\r" not in err


def test_run_text_output_and_default_results_folder(seq_dir, tmp_path, capsys):
    code, out, err = cli(capsys, "run", seq_dir, "--max-frames", 5)
    assert code == 0, err
    folders = [p for p in (tmp_path / "results").iterdir() if p.name != "latest"]
    assert len(folders) == 1 and folders[0].name.startswith("room_")
    assert len(read_trajectory(folders[0] / "trajectory.txt")) == 5
    assert "ATE RMSE:" in out and "RPE per frame:" in out and "mm" in out
    assert f"results: {folders[0]}" in out
    assert not any(p.name.endswith(".txt") and "densevo" in p.name for p in seq_dir.iterdir())


def test_run_config_and_overrides(seq_dir, tmp_path, capsys):
    cfg = tmp_path / "kf.toml"
    cfg.write_text('mode = "keyframe"\nkeyframe_max_translation = 0.02\n[align]\nlevels = 3\n')
    code, out, err = cli(capsys, "run", seq_dir, "-o", tmp_path / "a.txt", "--config", cfg,
                         "--max-frames", 10, "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["mode"] == "keyframe" and 1 < obj["keyframes"] < 10
    code, out, err = cli(capsys, "run", seq_dir, "-o", tmp_path / "b.txt", "--config", cfg,
                         "--max-frames", 4, "--mode", "frame", "--threads", 2, "--json")
    assert code == 0, err
    assert json.loads(out)["mode"] == "frame"
    js = tmp_path / "c.json"
    js.write_text(json.dumps({"use_prior": True, "align": {"weight": "huber",
                                                           "weight_param": 0.05}}))
    code, out, err = cli(capsys, "run", seq_dir, "-o", tmp_path / "c.txt", "--config", js,
                         "--max-frames", 4, "--json")
    assert code == 0, err
    assert json.loads(out)["use_prior"] is True


def test_run_prefetch_changes_nothing_but_the_threads(seq_dir, tmp_path, capsys, full_run):
    """--prefetch 0 decodes in the tracking thread (no second thread); the trajectory and the
    frames file (but for the timings) are those of the default read-ahead."""
    traj = tmp_path / "p0.txt"
    code, _, err = cli(capsys, "run", seq_dir, "-o", traj, "--prefetch", 0)
    assert code == 0, err
    assert traj.read_bytes() == full_run.read_bytes()
    untimed = [{k: v for k, v in r.items() if k != "ms"}
               for r in frames_rows(Path(str(traj) + ".frames.csv"))[1]]
    assert untimed == [{k: v for k, v in r.items() if k != "ms"}
                       for r in frames_rows(Path(str(full_run) + ".frames.csv"))[1]]
    code, _, err = cli(capsys, "run", seq_dir, "--prefetch", -1)
    assert code == 2 and "expected an integer >= 0" in err


def test_run_camera_sources(seq_dir, tmp_path, capsys, full_run):
    folder = copy_seq(seq_dir, tmp_path / "plain")
    (folder / "camera.txt").unlink()
    (folder / "groundtruth.txt").unlink()
    # The camera written by synth, given on the command line: the same trajectory.
    code, out, err = cli(capsys, "run", folder, "-o", tmp_path / "cam.txt", "--max-frames", 6,
                         "--camera", "262.5,262.5,159.5,119.5", "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["ate_rmse_m"] is None and obj["has_groundtruth"] is False
    a = read_trajectory(tmp_path / "cam.txt")
    b = read_trajectory(full_run)
    np.testing.assert_array_equal(a.poses, b.poses[:6])
    # No camera.txt, no --camera: the ROS preset of the folder name, scaled to 320x240 (the
    # same intrinsics as synth's), with a warning.
    code, out, err = cli(capsys, "run", folder, "-o", tmp_path / "preset.txt", "--max-frames", 6)
    assert code == 0, err
    assert "warning" in err and "scaled" in err and "not evaluated" in out
    np.testing.assert_allclose(read_trajectory(tmp_path / "preset.txt").poses, b.poses[:6],
                               atol=1e-12)


def test_corrupt_frame_in_the_middle_is_skipped(seq_dir, tmp_path, capsys):
    folder = copy_seq(seq_dir, tmp_path / "seq")
    bad = load_sequence(folder).rgb_paths[3]
    bad.write_bytes(bad.read_bytes()[:100])
    code, out, err = cli(capsys, "run", folder, "-o", tmp_path / "t.txt", "--max-frames", 7,
                         "--json")
    assert code == 0, err
    assert "warning: skipping frame 3" in err and bad.name in err
    obj = json.loads(out)
    assert obj["skipped"] == 1 and obj["frames"] == 6 and obj["failures"] == 0


def test_unexpected_error_is_one_line_and_debug_shows_traceback(seq_dir, tmp_path, capsys,
                                                                 monkeypatch):
    import densevo.cli.run as run_module

    def boom(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(run_module, "record_sequence", boom)
    code, out, err = cli(capsys, "run", seq_dir, "-o", tmp_path / "t.txt")
    assert_one_line_error(code, err, match="unexpected RuntimeError: boom")
    assert "(run with --debug for a traceback)" in err
    code, out, err = cli(capsys, "--debug", "run", seq_dir, "-o", tmp_path / "t.txt")
    assert code == 1 and "Traceback" in err and "boom" in err
    code, out, err = cli(capsys, "run", seq_dir, "-o", tmp_path / "t.txt", "--debug")
    assert code == 1 and "Traceback" in err


# ------------------------------------------------------------------------------------------------
# bad input


def _png(path: Path, array: np.ndarray) -> None:
    from PIL import Image

    Image.fromarray(array).save(path)


def case_missing_folder(seq, tmp):
    return ["run", tmp / "does_not_exist"], "not found"


def case_empty_folder(seq, tmp):
    (tmp / "empty").mkdir()
    return ["run", tmp / "empty"], "empty"


def case_no_rgb_txt(seq, tmp):
    f = copy_seq(seq, tmp / "s")
    (f / "associations.txt").unlink()
    (f / "rgb.txt").unlink()
    return ["run", f], "rgb.txt"


def case_no_depth_txt(seq, tmp):
    f = copy_seq(seq, tmp / "s")
    (f / "associations.txt").unlink()
    (f / "depth.txt").unlink()
    return ["run", f], "depth.txt"


def case_malformed_line(seq, tmp):
    f = copy_seq(seq, tmp / "s")
    (f / "associations.txt").unlink()
    with open(f / "rgb.txt", "a") as fh:
        fh.write("not_a_time rgb/x.png\n")
    return ["run", f], "rgb.txt:"


def case_corrupt_png(seq, tmp):
    f = copy_seq(seq, tmp / "s")
    p = load_sequence(f).rgb_paths[0]
    p.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 20)
    return ["run", f], "cannot read image"


def case_8bit_depth(seq, tmp):
    f = copy_seq(seq, tmp / "s")
    p = load_sequence(f).depth_paths[0]
    _png(p, np.full((240, 320), 100, dtype=np.uint8))
    return ["run", f], "16-bit"


def case_size_mismatch(seq, tmp):
    f = copy_seq(seq, tmp / "s")
    p = load_sequence(f).depth_paths[0]
    _png(p, np.full((120, 160), 5000, dtype=np.uint16))
    return ["run", f], "sizes differ"


def case_bad_camera_string(seq, tmp):
    return ["run", seq, "--camera", "525,525,x,239.5"], "invalid camera"


def case_bad_camera_file(seq, tmp):
    f = copy_seq(seq, tmp / "s")
    (f / "camera.txt").write_text("525 525 319.5\n")
    return ["run", f], "camera.txt:1"


def case_camera_file_wrong_size(seq, tmp):
    f = copy_seq(seq, tmp / "s")
    (f / "camera.txt").write_text("525 525 319.5 239.5 640 480\n")
    return ["run", f], "640x480"


def case_camera_file_bad_focal(seq, tmp):
    f = copy_seq(seq, tmp / "s")
    (f / "camera.txt").write_text("# fx fy cx cy width height\n-262.5 262.5 159.5 119.5 320 240\n")
    return ["run", f], "camera.txt:2: camera focal lengths must be positive"


def case_plot_folder_missing(seq, tmp):
    return ["run", seq, "--plot", tmp / "no_dir" / "p.png"], "cannot write plot"


def case_eval_fractional_frames(seq, tmp):
    gt = seq / "groundtruth.txt"
    return ["eval", gt, gt, "--delta", "1.5", "--delta-unit", "f"], "whole number"


def run_with_config(seq, tmp, text):
    """``densevo run seq --config c.toml`` with ``text`` written to ``tmp/c.toml``."""
    (tmp / "c.toml").write_text(text)
    return ["run", seq, "--config", tmp / "c.toml"]


def case_unknown_config_key(seq, tmp):
    return run_with_config(seq, tmp, "levles = 3\n"), "'levles' (did you mean 'levels'?)"


def case_bad_config_value(seq, tmp):
    return run_with_config(seq, tmp, "[align]\nlevels = 0\n"), "levels"


def case_bad_config_type(seq, tmp):
    return run_with_config(seq, tmp, 'levels = "four"\n'), "levels"


def case_bad_odometry_value(seq, tmp):
    return run_with_config(seq, tmp, 'mode = "sliding"\n'), "mode"


def case_invalid_toml(seq, tmp):
    return run_with_config(seq, tmp, "levels = = 3\n"), "invalid TOML"


def case_missing_config(seq, tmp):
    return ["run", seq, "--config", tmp / "none.toml"], "config file not found"


def case_unwritable_output(seq, tmp):
    return ["run", seq, "-o", tmp / "no_such_dir" / "t.txt"], "cannot write"


def case_eval_missing_file(seq, tmp):
    return ["eval", seq / "groundtruth.txt", tmp / "none.txt"], "not found"


def case_eval_malformed(seq, tmp):
    (tmp / "bad.txt").write_text("1000.0 1 2 3\n")
    return ["eval", seq / "groundtruth.txt", tmp / "bad.txt"], "bad.txt:1"


def case_eval_no_overlap(seq, tmp):
    (tmp / "far.txt").write_text("5.0 0 0 0 0 0 0 1\n6.0 0 0 0 0 0 0 1\n")
    return ["eval", seq / "groundtruth.txt", tmp / "far.txt"], "within"


def case_synth_not_empty(seq, tmp):
    return ["synth", seq, "--frames", 1, "--size", "16x16"], "not empty"


BAD_CASES = [v for k, v in sorted(globals().items()) if k.startswith("case_")]


@pytest.mark.parametrize("case", BAD_CASES, ids=[c.__name__[5:] for c in BAD_CASES])
def test_bad_input_is_one_line_exit_1(case, seq_dir, tmp_path, capsys):
    argv, match = case(seq_dir, tmp_path)
    if argv[0] == "run" and "-o" not in argv:
        argv += ["-o", tmp_path / "out.txt", "--max-frames", 3]
    code, out, err = cli(capsys, *argv)
    assert_one_line_error(code, err, match=match)


@pytest.mark.parametrize(
    "argv",
    [[], ["bogus"], ["run"], ["run", "x", "--mode", "sliding"], ["run", "x", "--max-frames", "0"],
     ["run", "x", "--depth-scale", "-1"], ["synth", "x", "--size", "big"],
     ["eval", "a", "b", "--delta-unit", "h"]],
)
def test_usage_errors_exit_2(argv, capsys):
    code, out, err = cli(capsys, *argv)
    assert code == 2 and "usage:" in err and "Traceback" not in err


def test_help_and_module_entry_point():
    proc = subprocess.run([sys.executable, "-m", "densevo", "--help"], capture_output=True,
                          text=True, env=subprocess_env(), timeout=60)
    assert proc.returncode == 0
    for command in ("run", "eval", "synth", "demo"):
        assert command in proc.stdout


def test_library_names_stay_importable_from_the_command_modules():
    """The camera file, resume files, config files and evaluation moved out of ``densevo.cli``
    (which parses and prints) into ``densevo.io``, ``densevo.eval`` and ``densevo.options``; the
    old import paths name the same objects, so code written against them keeps working."""
    import densevo.odometry as odometry
    from densevo import eval as dev
    from densevo import io, options, runner
    from densevo.cli import config, report, sidecar
    from densevo.cli import run as run_module

    same = [
        (run_module.read_camera_file, io.read_camera_file),
        (run_module.resolve_camera, io.resolve_camera),
        (run_module.camera_list, io.camera_list),
        (run_module.run_settings, io.run_settings),
        (run_module.load_resume_state, io.load_resume_state),
        (sidecar.read_frames, io.read_frames),
        (sidecar.FramesWriter, io.FramesWriter),
        (sidecar.sidecar_path, io.sidecar_path),
        (config.read_config, io.read_config),
        (config.build_options, options.build_options),
        (report.Evaluation, dev.Evaluation),
        (report.evaluate, dev.evaluate),
        (report.metrics_dict, dev.metrics_dict),
        (odometry.OdometryOptions, options.OdometryOptions),
        (odometry.align_options_from_dict, options.align_options_from_dict),
        (odometry.run_sequence, runner.run_sequence),
        (odometry.SequenceRun, runner.SequenceRun),
        (odometry.FrameSkippedWarning, runner.FrameSkippedWarning),
        (densevo.run_sequence, runner.run_sequence),
        (densevo.OdometryOptions, options.OdometryOptions),
    ]
    for old, new in same:
        assert old is new, (old, new)
    with pytest.raises(AttributeError):
        odometry.no_such_name  # noqa: B018 - the lazy re-export must not invent names


# ------------------------------------------------------------------------------------------------
# eval, synth, demo


def test_eval_text_json_and_plot(seq_dir, full_run, tmp_path, capsys):
    gt = seq_dir / "groundtruth.txt"
    code, out, err = cli(capsys, "eval", gt, full_run)
    assert code == 0, err
    assert "ATE RMSE:" in out and "RPE over 1 s:" in out
    plot = tmp_path / "eval.png"
    code, out, err = cli(capsys, "eval", gt, full_run, "--json", "--plot", plot,
                         "--delta", 2, "--delta-unit", "f")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["delta_unit"] == "frames" and obj["delta"] == 2 and obj["poses"] == FRAMES
    assert 0 < obj["ate_rmse_m"] < 0.005 and obj["rpe_pairs"] == FRAMES - 2
    assert obj["rpe_trans_rmse_m"] > 0
    assert plot.is_file() and (tmp_path / "eval_errors.png").is_file()
    # Evaluating the ground truth against itself gives zero error.
    code, out, err = cli(capsys, "eval", gt, gt, "--json")
    assert code == 0 and json.loads(out)["ate_rmse_m"] < 1e-9


def test_synth_writes_a_sequence(tmp_path, capsys):
    out_dir = tmp_path / "tiny"
    code, out, err = cli(capsys, "synth", out_dir, "--frames", 3, "--size", "64x48", "--seed", 2,
                         "--motion", "fast", "--brightness", "--dynamic")
    assert code == 0, err
    assert "wrote 3 frames" in out
    seq = load_sequence(out_dir)
    assert len(seq) == 3 and seq.groundtruth is not None and len(seq.groundtruth) == 3
    rgb, depth = seq.read_frame(0)
    assert rgb.shape == (48, 64, 3) and depth.dtype == np.uint16
    assert (out_dir / "camera.txt").read_text().splitlines()[-1].split()[4:] == ["64", "48"]
    assert (out_dir / "exposure.txt").is_file() and (out_dir / "moving_object.txt").is_file()


def test_synth_smooth_low_contrast_texture(tmp_path, capsys):
    out_dir = tmp_path / "smooth"
    code, out, err = cli(capsys, "synth", out_dir, "--frames", 1, "--size", "64x48", "--texture", "smooth",
                         "--contrast", 0.3, "--json")
    assert code == 0, err
    summary = json.loads(out)
    assert summary["texture"] == "smooth" and summary["contrast"] == 0.3
    assert load_sequence(out_dir).read_frame(0)[0].shape == (48, 64, 3)
    code, out, err = cli(capsys, "synth", tmp_path / "bad", "--contrast", 0)
    assert code != 0 and "contrast" in err


def test_demo_passes_and_writes_plot(tmp_path, capsys):
    plot = tmp_path / "demo.png"
    code, out, err = cli(capsys, "demo", "--frames", 6, "--size", "160x120", "--plot", plot,
                         "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["passed"] is True and obj["ate_rmse_m"] < 0.01 and obj["frames"] == 6
    assert obj["fps"] > 0 and obj["trajectory"] is None
    assert plot.is_file() and (tmp_path / "demo_errors.png").is_file()
    # The rendered sequence lived in a temporary folder that is removed afterwards.
    rendered = Path(obj["camera_source"]).parent
    assert rendered.name == "sequence" and not rendered.exists()


def test_demo_keeps_out_folder_and_fails_above_limit(tmp_path, capsys, monkeypatch):
    import densevo.cli.demo as demo_module

    monkeypatch.setattr(demo_module, "ATE_LIMIT", 1e-9)
    out_dir = tmp_path / "kept"
    code, out, err = cli(capsys, "demo", "--frames", 4, "--size", "160x120", "--out", out_dir,
                         "--plot", tmp_path / "d.png")
    assert_one_line_error(code, err.splitlines()[-1] + "\n", match="exceeds the limit")
    assert "ATE RMSE:" in out
    assert len(load_sequence(out_dir / "sequence")) == 4
    assert len(read_trajectory(out_dir / "densevo_estimate.txt")) == 4


# ------------------------------------------------------------------------------------------------
# interruption and resuming


def start_run(seq_dir: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "densevo", "run", str(seq_dir), "-o", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=subprocess_env(),
    )


def wait_for_poses(path: Path, count: int, proc: subprocess.Popen, timeout: float = 60.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.is_file():
            poses = [l for l in path.read_text().splitlines() if l and not l.startswith("#")]
            if len(poses) >= count:
                return
        if proc.poll() is not None:
            pytest.fail(f"run ended before {count} poses were written: {proc.stderr.read()}")
        time.sleep(0.01)
    proc.kill()
    pytest.fail("no poses written in time")


@pytest.mark.parametrize("signum, status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_stops_cleanly_and_resume_matches(seq_dir, full_run, tmp_path, capsys, signum,
                                                 status):
    out = tmp_path / "part.txt"
    proc = start_run(seq_dir, out)
    wait_for_poses(out, 3, proc)
    proc.send_signal(signum)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == status, stderr
    assert "Traceback" not in stderr
    assert f"of {FRAMES} frames" in stderr and "interrupted after" in stderr
    partial = read_trajectory(out)
    assert 3 <= len(partial) < FRAMES
    _, rows = frames_rows(Path(str(out) + ".frames.csv"))
    assert len(rows) == len(partial)

    code, text, err = cli(capsys, "run", seq_dir, "-o", out, "--resume", "--json")
    assert code == 0, err
    obj = json.loads(text)
    assert obj["frames"] == FRAMES and obj["resumed_from"] == len(partial)
    resumed, full = read_trajectory(out), read_trajectory(full_run)
    np.testing.assert_array_equal(resumed.timestamps, full.timestamps)
    assert np.max(np.abs(resumed.poses - full.poses)) < 1e-9
    _, rows = frames_rows(Path(str(out) + ".frames.csv"))
    assert [int(r["index"]) for r in rows] == list(range(FRAMES))


def test_resume_edge_cases(seq_dir, tmp_path, capsys):
    out = tmp_path / "r.txt"
    # Nothing to resume: start from the first frame.
    code, text, err = cli(capsys, "run", seq_dir, "-o", out, "--resume", "--max-frames", 3)
    assert code == 0 and "nothing to resume" in err and len(read_trajectory(out)) == 3
    # Continue a shorter run to a longer one.
    code, text, err = cli(capsys, "run", seq_dir, "-o", out, "--resume", "--max-frames", 5)
    assert code == 0 and len(read_trajectory(out)) == 5
    # Already complete.
    code, text, err = cli(capsys, "run", seq_dir, "-o", out, "--resume", "--max-frames", 5)
    assert code == 0 and "already holds all 5 frames" in err and len(read_trajectory(out)) == 5
    # Other settings: refused.
    code, text, err = cli(capsys, "run", seq_dir, "-o", out, "--resume", "--mode", "keyframe")
    assert_one_line_error(code, err, match="other settings")
    # A trajectory without its frames file cannot be continued exactly.
    Path(str(out) + ".frames.csv").unlink()
    code, text, err = cli(capsys, "run", seq_dir, "-o", out, "--resume")
    assert_one_line_error(code, err, match="no frames file")


# ------------------------------------------------------------------------------------------------
# real data


def test_run_on_real_tum_frames(tmp_path, capsys):
    if not (FR1_DIR / "rgb.txt").is_file():
        pytest.skip(f"real TUM fr1/xyz chunk not available at {FR1_DIR}")
    code, out, err = cli(capsys, "run", FR1_DIR, "-o", tmp_path / "fr1.txt", "--max-frames", 8,
                         "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["camera_source"].startswith("preset fr1") and obj["frames"] == 8
    assert obj["ate_rmse_m"] < 0.01


def test_run_on_the_whole_real_chunk_meets_the_accuracy_target(tmp_path, capsys):
    """Acceptance: `densevo run` on the 37 real frames of fr1/xyz reaches ATE RMSE <= 5.0 mm
    (OpenCV's cv.Odometry reaches 5.4-6.8 mm and Open3D 6.4-7.4 mm on these frames)."""
    if not (FR1_DIR / "rgb.txt").is_file():
        pytest.skip(f"real TUM fr1/xyz chunk not available at {FR1_DIR}")
    code, out, err = cli(capsys, "run", FR1_DIR, "-o", tmp_path / "fr1.txt", "--json")
    assert code == 0, err
    obj = json.loads(out)
    assert obj["frames"] == 37 and obj["failures"] == 0
    assert obj["ate_rmse_m"] <= 0.005, obj["ate_rmse_m"]
