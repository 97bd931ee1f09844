"""Tests of ``densevo batch``: plans, the job adapter, resuming, failures, Ray runs, the summary.

The Ray tests start a small local Ray (2 CPUs); they skip when Ray is not installed
(``pip install '.[batch]'``). Everything else runs without Ray.
"""

from __future__ import annotations

import csv
import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from densevo.batch import job as batch_job
from densevo.batch.plan import Plan, parse_grid_arg, read_plan
from densevo.batch.summary import write_summary
from densevo.cli import main

FRAMES = 8
pytestmark = pytest.mark.usefixtures("in_tmp")


@pytest.fixture(scope="module")
def sequences(tmp_path_factory) -> Path:
    """Two tiny synthetic sequences (8 frames, 160x120), ``seq_a`` and ``seq_b``."""
    synth = pytest.importorskip("densevo.synth")
    root = tmp_path_factory.mktemp("batch_data")
    for name, seed in (("seq_a", 1), ("seq_b", 2)):
        synth.write_sequence(root / name, frames=FRAMES, motion="slow", width=160, height=120,
                             seed=seed, supersample=1)
    return root


def serial_run(seq: Path, out: Path, config: dict, *extra) -> bytes:
    """The trajectory of a plain ``densevo run`` with ``config`` as its --config file."""
    cfg = out.with_suffix(".json")
    cfg.write_text(json.dumps(config))
    assert main(["run", str(seq), "--config", str(cfg), "-o", str(out), *map(str, extra)]) == 0
    return out.read_bytes()


def corrupt_first_png(seq: Path) -> Path:
    first = sorted((seq / "rgb").glob("*.png"))[0]
    first.write_bytes(b"\x89PNG\r\n\x1a\n" + b"not a png" * 20)
    return first


def summary_rows(path: Path):
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))


# ------------------------------------------------------------------------------------------------
# plans


def test_plan_expands_patterns_and_grid_with_readable_names(sequences, tmp_path):
    plan_file = tmp_path / "plans" / "sweep.toml"
    plan_file.parent.mkdir()
    plan_file.write_text(
        f'sequences = ["{sequences}/seq_*", "{sequences}/none_*", "../missing"]\n'
        'output = "out"\nmode = "keyframe"\nthreads = 2\nmax_frames = 5\n'
        '[config]\nuse_prior = true\n[config.align]\nweight = "student_t"\nlevels = 4\n'
        '[grid]\nweight = ["huber", "cauchy"]\n"align.levels" = [3, 4]\n'
    )
    plan = read_plan(plan_file)
    jobs = plan.jobs()
    assert plan.warnings == ["sequence pattern " + repr(f"{sequences}/none_*")
                             + " matched no folder or recording"]
    # Two matches of the pattern (sorted) and the missing folder, kept: its job will fail.
    assert [j.sequence_name for j in jobs[::4]] == ["seq_a", "seq_b", "missing"]
    assert jobs[8].sequence == str(tmp_path / "missing")
    assert [j.config_name for j in jobs[:4]] == [
        "weight=huber,align.levels=3", "weight=huber,align.levels=4",
        "weight=cauchy,align.levels=3", "weight=cauchy,align.levels=4",
    ]
    first = jobs[0]
    assert first.folder == str(tmp_path / "plans" / "out" / "seq_a" /
                               "weight=huber,align.levels=3")
    # The grid value is the only weight left (the base's [align] weight is removed), and the
    # plan-wide mode and threads are in the config.
    assert first.config == {"use_prior": True, "weight": "huber", "mode": "keyframe",
                            "align": {"levels": 3, "threads": 2}}
    assert first.threads == 2 and first.max_frames == 5
    from densevo.cli.config import build_options

    options = build_options(first.config)
    assert (options.align.weight, options.align.levels, options.mode) == ("huber", 3, "keyframe")


def test_plan_errors_name_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('sequences = ["a"]\nadress = "auto"\n')
    with pytest.raises(ValueError, match="unknown key 'adress'"):
        read_plan(bad)
    bad.write_text('sequences = ["a"]\n[grid]\nweight = "huber"\n')
    with pytest.raises(ValueError, match="grid axis 'weight'"):
        read_plan(bad)
    bad.write_text('sequences = []\n')
    with pytest.raises(ValueError, match="'sequences' must be a non-empty list"):
        read_plan(bad)
    (tmp_path / "base.toml").write_text('[align]\nlevels = 3\n')
    bad.write_text('sequences = "a"\nconfig = "base.toml"\n')
    (job,) = read_plan(bad).jobs()
    assert job.config == {"align": {"levels": 3}} and job.sequence == str(tmp_path / "a")
    assert parse_grid_arg("levels=3,4") == ("levels", [3, 4])
    assert parse_grid_arg("weight=huber,cauchy") == ("weight", ["huber", "cauchy"])
    with pytest.raises(ValueError, match="KEY=V1,V2"):
        parse_grid_arg("weight")


def test_no_grid_is_one_base_configuration(sequences):
    plan = Plan(sequences=[str(sequences / "seq_a")])
    (job,) = plan.jobs()
    assert job.config_name == "base" and job.config == {} and job.threads == 1
    # By default a job decodes in its own thread: it asks Ray for exactly its threads.
    assert job.prefetch == 0 and job.cpus == 1


def test_plan_input_flags_and_prefetch(sequences, tmp_path):
    plan_file = tmp_path / "plan.toml"
    (tmp_path / "rec.bag").write_bytes(b"")
    (tmp_path / "notes.txt").write_text("")
    plan_file.write_text(
        f'sequences = ["{sequences}/seq_a", "{tmp_path}/*"]\nthreads = 2\nprefetch = 2\n'
        'dataloader = "ros"\nrgb_topic = "/rgb"\ndepth_topic = "/depth"\n'
        'camera_info_topic = "/info"\n'
    )
    jobs = read_plan(plan_file).jobs()
    # A pattern matches folders and recordings (the .bag), not other files.
    assert [Path(j.sequence).name for j in jobs] == ["seq_a", "rec.bag"]
    job = jobs[0]
    assert (job.threads, job.prefetch, job.cpus) == (2, 2, 3)
    flags = {"dataloader": "ros", "rgb_topic": "/rgb", "depth_topic": "/depth",
             "camera_info_topic": "/info"}
    assert job.input_flags() == flags
    # The input flags change the results, so a finished job must have had the same ones; the
    # prefetch does not.
    assert {k: job.key()[k] for k in flags} == flags and "prefetch" not in job.key()
    plain = Plan(sequences=[str(sequences / "seq_a")], prefetch=0).jobs()[0]
    assert plain.key() == Plan(sequences=[str(sequences / "seq_a")], prefetch=3).jobs()[0].key()
    for text, match in (('prefetch = -1', "prefetch: expected an integer >= 0"),
                        ('frame_cache_mb = -1', "frame_cache_mb: expected an integer >= 0"),
                        ('frame_cache_mb = 1.5', "frame_cache_mb: expected an integer >= 0"),
                        ('dataloader = "png"', "dataloader 'png': expected one of tum")):
        plan_file.write_text(f'sequences = ["a"]\n{text}\n')
        with pytest.raises(ValueError, match=match):
            read_plan(plan_file)


# ------------------------------------------------------------------------------------------------
# one job, without Ray


def test_job_equals_densevo_run_and_is_skipped_when_finished(sequences, tmp_path):
    plan = Plan(sequences=[str(sequences / "seq_a")], output=tmp_path / "out",
                grid=[("weight", ["huber"])], max_frames=6)
    (spec,) = plan.jobs()
    assert batch_job.finished(spec) is None
    result = batch_job.JobResult(**batch_job.run_job(spec))
    assert result.status == "ok", result.error
    folder = Path(spec.folder)
    for name in ("trajectory.txt", "trajectory.txt.frames.csv", "metrics.json", "options.json",
                 "job.json", "done.json"):
        assert (folder / name).is_file(), name
    expected = serial_run(sequences / "seq_a", tmp_path / "serial.txt", {"weight": "huber"},
                          "--max-frames", 6)
    assert (folder / "trajectory.txt").read_bytes() == expected
    # options.json is a complete densevo run config: it reproduces the job too.
    again = tmp_path / "again.txt"
    assert main(["run", str(sequences / "seq_a"), "--config", str(folder / "options.json"),
                 "--max-frames", "6", "-o", str(again)]) == 0
    assert again.read_bytes() == expected
    metrics = json.loads((folder / "metrics.json").read_text())
    assert metrics["frames"] == 6 and metrics["ate_rmse_m"] > 0
    assert result.metrics == metrics
    assert result.seconds > 0 and result.cpu_seconds > 0

    cached = batch_job.finished(spec)
    assert cached is not None and cached.status == "cached" and cached.metrics == metrics
    # A batch of finished jobs only reads their results: it needs no Ray.
    pytest.importorskip("tqdm", reason="the progress bar of densevo batch (the batch extra)")
    from densevo.batch.runner import run_jobs

    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(sys.modules, "ray", None)
        batch = run_jobs([spec])
    assert [(r.status, r.metrics) for r in batch.results] == [("cached", metrics)]
    # Other settings under the same name: not the same job, so it is not skipped.
    changed = Plan(sequences=[str(sequences / "seq_a")], output=tmp_path / "out",
                   grid=[("weight", ["huber"])], max_frames=5).jobs()[0]
    assert changed.folder == spec.folder and batch_job.finished(changed) is None
    # ... and running it starts over (a finished job is never continued with other settings).
    result = batch_job.JobResult(**batch_job.run_job(changed))
    assert result.status == "ok" and result.metrics["frames"] == 5
    assert (folder / "trajectory.txt").read_bytes() == serial_run(
        sequences / "seq_a", tmp_path / "serial5.txt", {"weight": "huber"}, "--max-frames", 5)


def test_jobs_of_one_sequence_share_its_decoded_frames(sequences, tmp_path, monkeypatch):
    """Jobs run in turn in one task decode each frame once, with the results of separate runs."""
    from densevo.io import tum

    decoded = []
    real = tum.read_frame_pair

    def counting(rgb_path, depth_path):
        decoded.append(Path(rgb_path).name)
        return real(rgb_path, depth_path)

    monkeypatch.setattr(tum, "read_frame_pair", counting)
    # One job alone reads every frame, and a few more while its input is opened.
    single = Plan(sequences=[str(sequences / "seq_a")], output=tmp_path / "single",
                  grid=[("weight", ["huber"])]).jobs()[0]
    assert batch_job.run_job(single)["status"] == "ok"
    alone = len(decoded)
    opening = alone - FRAMES
    assert 0 <= opening < FRAMES
    decoded.clear()

    plan = Plan(sequences=[str(sequences / "seq_a"), str(sequences / "seq_b")],
                output=tmp_path / "out", grid=[("weight", ["huber", "student_t"])])
    specs = plan.jobs()
    assert len({s.input_key() for s in specs}) == 2
    assert specs[0].input_key() == specs[1].input_key() != specs[2].input_key()

    results = batch_job.run_jobs_in_turn(specs, 1 << 30)
    assert [r["status"] for r in results] == ["ok"] * 4
    # Each sequence's frames were tracked from the decoding of its first job only.
    assert len(decoded) == 2 * (alone + opening)
    for spec in specs:
        weight = spec.config["weight"]
        expected = serial_run(Path(spec.sequence), tmp_path / f"{spec.sequence_name}_{weight}.txt",
                              {"weight": weight})
        assert (Path(spec.folder) / "trajectory.txt").read_bytes() == expected, spec.folder

    # A budget of one frame keeps one frame; without a budget every job decodes its own.
    first = tum.load_sequence(sequences / "seq_a")
    frame = sum(a.nbytes for a in real(first.rgb_paths[0], first.depth_paths[0]))
    for budget, decodes in ((frame, alone + opening + FRAMES - 1), (0, 2 * alone)):
        decoded.clear()
        shutil.rmtree(tmp_path / "out")
        results = batch_job.run_jobs_in_turn(specs[:2], budget)
        assert [r["status"] for r in results] == ["ok", "ok"] and len(decoded) == decodes
        assert (Path(specs[1].folder) / "trajectory.txt").read_bytes() == (
            tmp_path / "seq_a_student_t.txt").read_bytes()

    # A task run again (its worker was lost) does not run its finished jobs again.
    decoded.clear()
    again = batch_job.run_jobs_in_turn(specs[:2], 1 << 30)
    assert [r["status"] for r in again] == ["cached", "cached"] and decoded == []


def test_cached_frames_are_read_only(sequences):
    from densevo.io import load_sequence

    cache = batch_job.FrameCache(1 << 30)
    seq = load_sequence(sequences / "seq_a")
    cache.attach(seq, "a", keep=True)
    rgb, depth = seq.read_frame(2)
    assert not rgb.flags.writeable and not depth.flags.writeable
    assert seq.read_frame(2)[0] is rgb and (cache.hits, cache.misses) == (1, 1)
    assert cache.bytes == rgb.nbytes + depth.nbytes
    cache.drop("a")
    assert cache.bytes == 0 and seq.read_frame(2)[0] is not rgb


def test_task_groups_share_inputs_without_idling_cpus(sequences):
    from densevo.batch.runner import task_groups

    two_by_two = Plan(sequences=[str(sequences / "seq_a"), str(sequences / "seq_b")],
                      grid=[("weight", ["huber", "student_t"])]).jobs()
    assert task_groups(two_by_two, 2) == [[0, 1], [2, 3]]
    assert task_groups(two_by_two, 1) == [[0, 1], [2, 3]]
    # More CPUs than inputs: the jobs of an input are split so that every CPU gets a task.
    assert task_groups(two_by_two, 3) == [[0], [1], [2, 3]]
    assert task_groups(two_by_two, 8) == [[0], [1], [2], [3]]
    assert task_groups(two_by_two, 2, share=False) == [[0], [1], [2], [3]]
    one_by_four = Plan(sequences=[str(sequences / "seq_a")],
                       grid=[("align.levels", [1, 2, 3, 4])]).jobs()
    assert task_groups(one_by_four, 2) == [[0, 1], [2, 3]]
    assert task_groups(one_by_four, 1) == [[0, 1, 2, 3]]


def to_frames_folder(seq: Path, out: Path) -> Path:
    """The frames of a TUM folder as 7-Scenes ships them (``frame-XXXXXX.color.png``, depth in
    millimetres, ``camera-intrinsics.txt``), read by the ``frames`` loader."""
    from PIL import Image

    from densevo.io import load_sequence

    tum = load_sequence(seq)
    out.mkdir()
    for k in range(len(tum)):
        shutil.copy(tum.rgb_paths[k], out / f"frame-{k:06d}.color.png")
        depth = tum.read_frame(k)[1]
        mm = np.round(depth.astype(np.float64) / 5.0).astype(np.uint16)  # 1/5000 m -> mm
        Image.fromarray(mm).save(out / f"frame-{k:06d}.depth.png")
    fx, fy, cx, cy = np.loadtxt(seq / "camera.txt")[:4]
    np.savetxt(out / "camera-intrinsics.txt", [[fx, 0, cx], [0, fy, cy], [0, 0, 1]])
    return out


def test_job_reads_its_input_with_the_loaders_of_densevo_run(sequences, tmp_path, capsys):
    """A 7-Scenes frames folder: the job picks the loader, camera and depth scale (1000/m) as
    densevo run does, and its trajectory is the run's, byte for byte; so is a job with
    --dataloader set and one that decodes ahead (prefetch)."""
    frames = to_frames_folder(sequences / "seq_a", tmp_path / "frames_a")
    expected = serial_run(frames, tmp_path / "serial.txt", {"weight": "huber"})
    for i, (dataloader, prefetch) in enumerate(((None, 0), ("frames", 2))):
        plan = Plan(sequences=[str(frames)], output=tmp_path / f"out{i}",
                    grid=[("weight", ["huber"])], dataloader=dataloader, prefetch=prefetch)
        (spec,) = plan.jobs()
        result = batch_job.JobResult(**batch_job.run_job(spec))
        assert result.status == "ok", result.error
        folder = Path(spec.folder)
        assert (folder / "trajectory.txt").read_bytes() == expected
        job = json.loads((folder / "job.json").read_text())
        assert job["dataloader"] == "frames" and result.metrics["dataloader"] == "frames"
        assert json.loads((folder / "options.json").read_text())["depth_scale"] == 1000
    # The loader flag is the run's: forcing the TUM loader on a frames folder fails as
    # densevo run does (no rgb.txt), as a failed job with one line.
    plan = Plan(sequences=[str(frames)], output=tmp_path / "out_tum", dataloader="tum")
    result = batch_job.JobResult(**batch_job.run_job(plan.jobs()[0]))
    assert result.status == "failed" and "\n" not in result.error
    assert main(["run", str(frames), "--dataloader", "tum", "-o", str(tmp_path / "x.txt")]) == 1
    assert f"densevo: error: {result.error}\n" in capsys.readouterr().err


def test_interrupted_job_is_resumed_exactly(sequences, tmp_path):
    plan = Plan(sequences=[str(sequences / "seq_b")], output=tmp_path / "out")
    (spec,) = plan.jobs()
    folder = Path(spec.folder)
    folder.mkdir(parents=True)
    # What an interrupted job leaves: the first frames of the same run, no done.json.
    assert main(["run", str(sequences / "seq_b"), "--max-frames", "3",
                 "-o", str(folder / "trajectory.txt")]) == 0
    result = batch_job.JobResult(**batch_job.run_job(spec))
    assert result.status == "resumed", result.error
    assert result.metrics["resumed_from"] == 3 and result.metrics["frames"] == FRAMES
    full = serial_run(sequences / "seq_b", tmp_path / "full.txt", {})
    assert (folder / "trajectory.txt").read_bytes() == full

    # A partial run with other settings cannot be resumed: the job starts over.
    other = Plan(sequences=[str(sequences / "seq_b")], output=tmp_path / "out2",
                 grid=[("weight", ["huber"])]).jobs()[0]
    Path(other.folder).mkdir(parents=True)
    assert main(["run", str(sequences / "seq_b"), "--max-frames", "3",
                 "-o", str(Path(other.folder) / "trajectory.txt")]) == 0
    result = batch_job.JobResult(**batch_job.run_job(other))
    assert result.status == "ok", result.error
    assert "starting over" in (Path(other.folder) / "job.log").read_text()
    assert (Path(other.folder) / "trajectory.txt").read_bytes() == serial_run(
        sequences / "seq_b", tmp_path / "huber.txt", {"weight": "huber"})


def test_bad_input_is_a_failed_result_with_one_line(sequences, tmp_path):
    bad = shutil.copytree(sequences / "seq_a", tmp_path / "bad")
    png = corrupt_first_png(bad)
    plan = Plan(sequences=[str(bad), str(tmp_path / "missing")], output=tmp_path / "out",
                grid=[("levels", [3]), ("nonsense_option", [1])])
    with pytest.raises(ValueError, match="unknown option 'nonsense_option'"):
        from densevo.cli.config import build_options

        build_options(plan.jobs()[0].config)
    plan.grid = [("levels", [3])]
    corrupt, missing = (batch_job.JobResult(**batch_job.run_job(s)) for s in plan.jobs())
    for r in (corrupt, missing):
        assert r.status == "failed" and "\n" not in r.error and r.error
        assert not (Path(r.folder) / "done.json").exists()
    assert png.name in corrupt.error
    assert "input not found" in missing.error  # the message of densevo run
    assert "densevo: error:" in (Path(corrupt.folder) / "job.log").read_text()


def test_summary_csv_markdown_and_plot(tmp_path):
    def res(seq, cfg, status, ate=None, error=""):
        metrics = {} if ate is None else {"frames": 10, "failures": 1, "skipped": 0,
                                          "ate_rmse_m": ate, "rpe_trans_m_per_s": 0.02,
                                          "rpe_rot_deg_per_s": 1.5, "fps": 30.0, "seconds": 0.3}
        return batch_job.JobResult(sequence=f"/d/{seq}", sequence_name=seq, config_name=cfg,
                                   folder=f"/o/{seq}/{cfg}", status=status, error=error,
                                   metrics=metrics, seconds=0.5, cpu_seconds=0.25)

    results = [res("a", "w=huber", "ok", 0.004), res("a", "w=t", "cached", 0.003),
               res("b", "w=huber", "ok", 0.010), res("b", "w=t", "failed", error="x | y")]
    files = write_summary(results, tmp_path / "s")
    assert [f.name for f in files] == ["summary.csv", "summary.md", "ate.png"]
    rows = summary_rows(tmp_path / "s" / "summary.csv")
    assert len(rows) == 4
    assert rows[0]["ate_rmse_mm"] == "4.0" and rows[0]["failed_frames"] == "1"
    assert rows[3]["status"] == "failed" and rows[3]["ate_rmse_mm"] == ""
    assert (rows[0]["job_seconds"], rows[0]["job_cpu_seconds"]) == ("0.5", "0.25")
    assert rows[1]["job_seconds"] == "" and rows[1]["job_cpu_seconds"] == ""  # cached
    md = (tmp_path / "s" / "summary.md").read_text().splitlines()
    assert len(md) == 2 + 4
    assert md[1].startswith("|---|---|---|")
    assert "| a | w=huber | ok | 10 | 1 | 0 | 4.00 | 20.00 | 1.500 | 30.0 | 0.3 | 0.5 | 0.2 |  |" == md[2]
    assert "x \\| y" in md[5]
    assert (tmp_path / "s" / "ate.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_without_ray_the_command_names_the_extra(sequences, monkeypatch, capsys, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    code = main(["batch", str(sequences / "seq_a"), "-o", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1, err
    assert err[0].startswith("densevo: error: ") and "pip install 'densevo[batch]'" in err[0]
    assert not (tmp_path / "out").exists()


# ------------------------------------------------------------------------------------------------
# Ray


def test_local_ray_batch_equals_serial_runs_bit_for_bit(sequences, tmp_path, capsys):
    """Acceptance: 2 sequences x 2 configurations on a local Ray that the command starts."""
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install '.[batch]'")
    was_running = ray.is_initialized()
    plan_file = tmp_path / "plan.toml"
    plan_file.write_text(
        f'sequences = ["{sequences}/seq_*"]\noutput = "out"\naddress = ""\nnum_cpus = 2\n'
        'threads = 1\n[config]\nmode = "frame"\n[grid]\nweight = ["huber", "student_t"]\n'
    )
    code = main(["batch", str(plan_file)])
    out, err = capsys.readouterr()
    assert code == 0, err
    assert "4 jobs (2 sequences x 2 configurations), 0 finished before, 4 to run" in err
    if not was_running:
        assert not ray.is_initialized()  # the command shut down the Ray it started
    rows = summary_rows(tmp_path / "out" / "summary.csv")
    assert len(rows) == 4
    assert [(r["sequence"], r["config"], r["status"]) for r in rows] == [
        ("seq_a", "weight=huber", "ok"), ("seq_a", "weight=student_t", "ok"),
        ("seq_b", "weight=huber", "ok"), ("seq_b", "weight=student_t", "ok"),
    ]
    assert all(float(r["ate_rmse_mm"]) > 0 and r["frames"] == str(FRAMES) for r in rows)
    md = (tmp_path / "out" / "summary.md").read_text().splitlines()
    assert len(md) == 2 + 4
    assert (tmp_path / "out" / "ate.png").is_file()
    for seq in ("seq_a", "seq_b"):
        for weight in ("huber", "student_t"):
            batch = tmp_path / "out" / seq / f"weight={weight}" / "trajectory.txt"
            serial = serial_run(sequences / seq, tmp_path / f"{seq}_{weight}.txt",
                                {"mode": "frame", "weight": weight}, "--threads", 1)
            assert batch.read_bytes() == serial, (seq, weight)


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray", reason="Ray is an optional extra: pip install '.[batch]'")
    from densevo.batch import runner

    started = runner.connect(ray, "", 2)
    yield ray
    if started:
        ray.shutdown()


def test_failing_job_is_isolated_and_second_run_skips_finished_jobs(
    sequences, tmp_path, capsys, local_ray
):
    """Acceptance: a corrupt PNG fails one job, the others complete; the next run skips them."""
    bad = shutil.copytree(sequences / "seq_b", tmp_path / "seq_bad")
    png = corrupt_first_png(bad)
    good_png = (sequences / "seq_b" / "rgb" / png.name).read_bytes()
    args = ["batch", str(sequences / "seq_a"), str(bad), str(sequences / "seq_b"),
            "--grid", "weight=huber", "-o", "out"]

    code = main(args)
    _, err = capsys.readouterr()
    assert code == 1
    lines = err.strip().splitlines()
    assert lines[-1].startswith("densevo: error: 1 of 3 jobs did not finish"), err
    failure = [line for line in lines if "job seq_bad/weight=huber failed" in line]
    assert len(failure) == 1 and png.name in failure[0], err
    rows = summary_rows(Path("out") / "summary.csv")
    assert [(r["sequence"], r["status"]) for r in rows] == [
        ("seq_a", "ok"), ("seq_bad", "failed"), ("seq_b", "ok")]
    assert png.name in rows[1]["error"]
    finished = {}
    for seq in ("seq_a", "seq_b"):
        folder = Path("out") / seq / "weight=huber"
        assert len((folder / "trajectory.txt").read_text().splitlines()) == 1 + FRAMES
        assert len((folder / "trajectory.txt.frames.csv").read_text().splitlines()) == 2 + FRAMES
        assert json.loads((folder / "metrics.json").read_text())["frames"] == FRAMES
        finished[seq] = {p.name: (p.stat().st_mtime_ns, p.read_bytes())
                         for p in folder.iterdir()}
    assert not (Path("out") / "seq_bad" / "weight=huber" / "done.json").exists()

    # Second run: the two finished jobs are skipped (their files untouched), the failed one
    # is tried again; with its image repaired it now finishes.
    png.write_bytes(good_png)
    code = main(args)
    _, err = capsys.readouterr()
    assert code == 0, err
    assert "3 jobs (3 sequences x 1 configuration), 2 finished before, 1 to run" in err
    rows = summary_rows(Path("out") / "summary.csv")
    assert [(r["sequence"], r["status"]) for r in rows] == [
        ("seq_a", "cached"), ("seq_bad", "ok"), ("seq_b", "cached")]
    assert rows[0]["ate_rmse_mm"] and rows[0]["frames"] == str(FRAMES)
    for seq, files in finished.items():
        folder = Path("out") / seq / "weight=huber"
        assert {p.name: (p.stat().st_mtime_ns, p.read_bytes())
                for p in folder.iterdir()} == files
    assert (Path("out") / "seq_bad" / "weight=huber" / "trajectory.txt").read_bytes() == (
        Path("out") / "seq_b" / "weight=huber" / "trajectory.txt").read_bytes()
