"""Tests of the results folder of ``densevo run``, ``densevo dump-config`` and the progress bar."""

from __future__ import annotations

import io
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from densevo.cli import main
from densevo.cli.config import build_options, read_config
from densevo.cli.progress import Progress
from densevo.cli.results import dump_toml, new_results_folder
from densevo.io import read_trajectory
from densevo.odometry import OdometryOptions
from helpers import cli as run
from helpers import write_room


pytestmark = pytest.mark.usefixtures("in_tmp")


@pytest.fixture(scope="module")
def seq_dir(tmp_path_factory) -> Path:
    return write_room(tmp_path_factory, "results", 6, 160, 120, seed=2)


def test_results_folder_holds_every_output_and_latest_follows(seq_dir, tmp_path, capsys):
    code, out, err = run(capsys, "run", seq_dir, "--max-frames", 4)
    assert code == 0, err
    base = tmp_path / "results"
    first = (base / "latest").resolve()
    assert first.parent == base and first.name.startswith("room_")
    names = {p.name for p in first.iterdir()}
    assert {"trajectory.txt", "trajectory.txt.frames.csv", "trajectory.npy", "timestamps.npy",
            "options.toml", "metrics.json", "trajectory.png",
            "trajectory_errors.png"} <= names, names
    traj = read_trajectory(first / "trajectory.txt")
    poses = np.load(first / "trajectory.npy")
    assert poses.shape == (4, 4, 4)
    np.testing.assert_allclose(poses, traj.poses, atol=1e-12)
    np.testing.assert_allclose(np.load(first / "timestamps.npy"), traj.timestamps)
    metrics = json.loads((first / "metrics.json").read_text())
    assert metrics["frames"] == 4 and metrics["has_groundtruth"] is True
    assert metrics["ate_rmse_m"] is not None and metrics["ate_rmse_m"] < 0.01
    assert metrics["fps"] > 0 and metrics["dataloader"] == "tum"
    # The options file is a config that gives the same options back.
    assert build_options(read_config(first / "options.toml")).to_dict() == \
        OdometryOptions().to_dict()

    # A second run gets its own folder; latest moves to it.
    code, out, err = run(capsys, "run", seq_dir, "--max-frames", 2, "--mode", "keyframe")
    assert code == 0, err
    second = (base / "latest").resolve()
    assert second != first and first.is_dir()
    assert read_config(second / "options.toml")["mode"] == "keyframe"
    # --json reports the folder and its files.
    code, out, err = run(capsys, "run", seq_dir, "--max-frames", 2, "--json")
    summary = json.loads(out)
    assert Path(summary["results"]) == (base / "latest").resolve()
    assert Path(summary["poses"]).name == "trajectory.npy"


def test_resume_without_output_continues_the_latest_folder(seq_dir, tmp_path, capsys):
    code, _, err = run(capsys, "run", seq_dir, "--resume")
    assert code == 1 and "results/latest" in err and "give -o" in err, err
    code, _, err = run(capsys, "run", seq_dir, "--max-frames", 3)
    assert code == 0, err
    folder = (tmp_path / "results" / "latest").resolve()
    code, _, err = run(capsys, "run", seq_dir, "--resume")
    assert code == 0, err
    assert (tmp_path / "results" / "latest").resolve() == folder
    assert len(read_trajectory(folder / "trajectory.txt")) == 6
    assert np.load(folder / "trajectory.npy").shape == (6, 4, 4)


def test_results_folder_names_are_unique_and_safe(tmp_path):
    a = new_results_folder(tmp_path, "my seq/1", now=0.0)
    b = new_results_folder(tmp_path, "my seq/1", now=0.0)
    assert a.name.startswith("my_seq_1_") and b.name == a.name + "_2"
    assert (tmp_path / "latest").resolve() == b


def test_output_flag_keeps_writing_where_told(seq_dir, tmp_path, capsys):
    code, _, err = run(capsys, "run", seq_dir, "--max-frames", 2, "-o", tmp_path / "t.txt")
    assert code == 0, err
    assert len(read_trajectory(tmp_path / "t.txt")) == 2
    assert not (tmp_path / "results").exists()


def test_dump_config_round_trip(tmp_path, capsys, seq_dir):
    code, out, err = run(capsys, "dump-config")
    assert code == 0 and out.startswith("# densevo run options"), err
    path = tmp_path / "defaults.toml"
    code, _, err = run(capsys, "dump-config", path)
    assert code == 0 and path.read_text() == out
    assert build_options(read_config(path)).to_dict() == OdometryOptions().to_dict()
    # An edited value takes effect, and the file drives a run.
    path.write_text(path.read_text().replace('mode = "frame"', 'mode = "keyframe"'))
    assert build_options(read_config(path)).mode == "keyframe"
    code, _, err = run(capsys, "run", seq_dir, "--config", path, "--max-frames", 2,
                       "-o", tmp_path / "k.txt")
    assert code == 0, err
    code, _, err = run(capsys, "dump-config", tmp_path / "no" / "such.toml")
    assert code == 1 and "does not exist" in err


def test_dump_toml_keeps_every_bit_of_floats():
    tomllib = pytest.importorskip("tomllib", reason="reading TOML needs Python 3.11")

    values = {"a": 0.1 + 0.2, "b": [1e-300, 5e-324, 1.7976931348623157e308], "c": True,
              "s": 'quote " and \\ backslash', "t": {"x": -0.0, "n": [[1, 2], [3, 4]]}}
    back = tomllib.loads(dump_toml(values))
    assert back == values


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_progress_draws_on_a_terminal_only():
    tty = _Terminal()
    bar = Progress(10, "tracking", stream=tty)
    for k in range(1, 11):
        bar.update(k, extra="0 failed", force=True)
    bar.note("densevo: warning: a message")
    bar.close("done")
    text = tty.getvalue()
    assert "tracking" in text and "10/10" in text and "0 failed" in text
    assert "densevo: warning: a message\n" in text and text.endswith("done\n")
    pipe = io.StringIO()
    bar = Progress(10, "tracking", stream=pipe)
    for k in range(1, 11):
        bar.update(k, force=True)
    bar.close("done")
    assert pipe.getvalue() == "done\n"


def test_run_json_draws_no_bar_even_on_a_terminal(seq_dir, tmp_path, monkeypatch, capsys):
    tty = _Terminal()
    monkeypatch.setattr(sys, "stderr", tty)
    code = main(["run", str(seq_dir), "--max-frames", "3", "--json", "-o", str(tmp_path / "j.txt")])
    assert code == 0
    assert "\r" not in tty.getvalue() and "tracking" not in tty.getvalue()
    json.loads(capsys.readouterr().out)
