"""The Targets section of the benchmark report (bench/report.py) on a hand-made results dict.

No benchmark is run: the per-frame lists are made up so that every ratio is known exactly.
Needs neither OpenCV, Open3D nor the data folder.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def report():
    sys.path.insert(0, str(BENCH))  # report.py imports peers and sequences from bench/
    try:
        spec = importlib.util.spec_from_file_location("bench_report_under_test", BENCH / "report.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.path.remove(str(BENCH))


def row(method, seq, threads, prep, align, ate=None, cpu_scale=1.0, run=0, **extra):
    """A results.json row as the benchmark writes it (per-frame lists plus their metrics)."""
    prep = [float(x) for x in prep]
    align = [float(x) for x in align]
    assert len(prep) == len(align) + 1
    per_frame = np.array(prep[1:]) + np.array(align)
    metrics = {"ms_total_median": float(np.median(per_frame)),
               "cpu_ms_total_median": float(np.median(per_frame * cpu_scale)),
               "pairs": len(align), "failures": 0}
    if ate is not None:
        metrics["ate_rmse_m"] = ate
    out = {"method": method, "sequence": seq, "threads": threads, "status": "ok",
           "frames": len(prep), "prep_ms": prep, "align_ms": align,
           "prep_cpu_ms": [x * cpu_scale for x in prep],
           "align_cpu_ms": [x * cpu_scale for x in align],
           "ok": [True] * len(align), "metrics": metrics, "run": run, "peak_mb": 50.0}
    out.update(extra)
    return out


def results_dict():
    """Sequence A (6 frames) with every row; sequence B (5 frames) without OpenCV RGB.

    1-thread densevo L0 on A: per-frame 10, 12, 30, 30, 30 ms (prep 1 + align 9, 11, 29, ...);
    its 2-thread job times the first 3 frames (pairs 1, 2): 5 and 7 ms.
    """
    seqs = [{"name": "A", "frames": 6, "description": "seq A"},
            {"name": "B", "frames": 5, "description": "seq B"}]
    r = [
        row("densevo_photo_l0", "A", 1, [1] * 6, [9, 11, 29, 29, 29], ate=0.010, cpu_scale=0.5),
        row("densevo_photo_l1", "A", 1, [1] * 6, [3, 3, 3, 3, 3], ate=0.020),
        row("opencv_rgb", "A", 1, [5] * 6, [85, 85, 85, 85, 85], ate=0.030, cpu_scale=0.5),
        row("opencv_icp", "A", 1, [5] * 6, [95] * 5, ate=0.008),
        row("densevo_photo_l0", "A", 2, [1, 1, 1], [4, 6]),
        row("densevo_photo_l0", "B", 1, [1] * 5, [19] * 4, ate=0.004),
        row("opencv_icp", "B", 1, [5] * 5, [95] * 4, ate=0.005),
        row("densevo_photo_l0", "B", 2, [1, 1, 1], [9, 9]),
    ]
    baselines = [row("densevo_photo_l0", "A", 1, [1, 1, 1], [11, 13], baseline_for_threads=2)]
    return {"sequences": seqs, "results": r, "scaling_baselines": baselines,
            "arguments": {"timing_frames": 3, "threads": [1, 2]},
            "runs": [{"arguments": {"timing_frames": 3}}],
            "memory": {"status": "ok", "sequence": "synth_slow", "frames": 200, "every": 50,
                       "source_frames": 30, "width": 640, "height": 480,
                       "rss_samples_mb": [[0, 30.0], [50, 70.0], [100, 80.0], [150, 81.0],
                                          [200, 82.0]]}}


def test_speed_ratios_and_accuracy(report):
    t = report.compute_targets(report.validate_rows(results_dict())[0])
    a, b = t["l0"][0], t["l0"][1]
    # densevo median 30 ms vs OpenCV 90 ms -> exactly 1/3: passes (<=).
    assert a["ratio_wall"] == pytest.approx(30.0 / 90.0)
    assert a["ratio_cpu"] == pytest.approx(15.0 / 45.0)
    assert a["pass_wall"] and a["pass_cpu"] and a["same_run"]
    # Best peer row is OpenCV ICP (8 mm) < densevo L0 (10 mm): accuracy target missed.
    assert a["best_peer"] == "opencv_icp" and a["ate_ok"] is False
    assert a["best_densevo"] == "densevo_photo_l0"
    # On B OpenCV RGB was not run: no ratio, the row says so, ATE still compared.
    assert "ratio_wall" not in b and any("OpenCV RGB" in m and "not run" in m for m in b["missing"])
    assert b["ate_ok"] is True
    l1 = t["l1"][0]
    assert l1["ratio_wall"] == pytest.approx(4.0 / 90.0) and l1["pass_wall"]


def test_two_thread_speedup_uses_the_same_frames(report):
    t = report.compute_targets(report.validate_rows(results_dict())[0])
    a = t["threads"][0]
    # Frames 1-2 of the 1-thread job: 10 and 12 ms (median 11), not the whole-run median 30.
    assert a["frames_timed"] == 3
    assert a["ms_1"] == pytest.approx(11.0)
    assert a["ms_n"] == pytest.approx(6.0)
    assert a["speedup"] == pytest.approx(11.0 / 6.0) and a["pass"]
    assert a["cpu_ms_1"] == pytest.approx(5.5) and a["pass_cpu"] is False
    # The baseline run alone: 12 and 14 ms -> 13 / 6.
    assert a["speedup_alone"] == pytest.approx(13.0 / 6.0)
    assert "speedup_alone" not in t["threads"][1]  # no baseline for B
    assert t["threads"][1]["speedup"] == pytest.approx(20.0 / 10.0)


def test_memory_growth(report):
    m = report.compute_targets(results_dict())["memory"]
    assert m["rss_100_mb"] == 80.0 and m["rss_last_mb"] == 82.0
    assert m["ratio"] == pytest.approx(82.0 / 80.0) and m["flat"]
    assert m["slope_mb_per_1000"] == pytest.approx(20.0)


def test_rows_of_another_sequence_length_are_dropped(report):
    data = results_dict()
    # A row of a 4-frame run of A (as if merged from a shorter run) and a cross-run 2-thread row.
    data["results"][1] = row("densevo_photo_l1", "A", 1, [1] * 4, [3, 3, 3], ate=0.02)
    data["results"][7]["run"] = 1
    data["runs"].append({"arguments": {"timing_frames": 3}})
    clean, problems = report.validate_rows(data)
    assert not any(r["method"] == "densevo_photo_l1" for r in clean["results"])
    assert len(problems) == 1 and "4 frames" in problems[0] and "6 frames" in problems[0]
    t = report.compute_targets(clean)
    assert "ratio_wall" not in t["l1"][0]
    assert t["threads"][1]["same_run"] is False and t["threads"][1]["pass"] is False
    text = report._targets(clean)
    assert "not same run" in text and "densevo photometric, level 1 (1 thr) not run" in text
    table = report._table(clean, "B")
    assert "other run" in table


def test_markdown_section(report, tmp_path):
    data = results_dict()
    text = report._targets(report.validate_rows(data)[0])
    assert "| `A` | 30.0 (15.0) | 90.0 (45.0) | 0.333 | 0.333 | pass / pass |" in text
    assert "1.83" in text and "2.17" in text
    assert "After 100 frames **80.0 MB**, after 200 **82.0 MB**" in text


def test_repeated_scaling_pairs_give_the_median_speedup(report):
    data = results_dict()
    # Repeats 1 and 2 of the pair on A: alone 10/12 ms (median 11) vs 2-thread 5/5 (5), and
    # alone 16/16 vs 2-thread 10/10. Pair speed-ups 13/6, 11/5, 16/10 -> median 13/6.
    data["scaling_baselines"] += [
        row("densevo_photo_l0", "A", 1, [1, 1, 1], [9, 11], baseline_for_threads=2, repeat=1),
        row("densevo_photo_l0", "A", 1, [1, 1, 1], [15, 15], baseline_for_threads=2, repeat=2)]
    data["scaling_repeats"] = [
        row("densevo_photo_l0", "A", 2, [1, 1, 1], [4, 4], repeat=1),
        row("densevo_photo_l0", "A", 2, [1, 1, 1], [9, 9], repeat=2),
        # A repeat without its baseline does not count.
        row("densevo_photo_l0", "A", 2, [1, 1, 1], [1, 1], repeat=3)]
    clean, problems = report.validate_rows(data)
    assert problems == []
    a = report.compute_targets(clean)["threads"][0]
    assert sorted(a["speedups_alone"]) == pytest.approx(sorted([13.0 / 6.0, 11.0 / 5.0, 1.6]))
    assert a["speedup_alone"] == pytest.approx(13.0 / 6.0) and a["pass_alone"]
    assert a["ms_alone"] == pytest.approx(13.0) and a["ms_n_pairs"] == pytest.approx(6.0)
    assert "2.17 / 2.20 / 1.60" in report._targets(clean)
    # A repeated run over the wrong number of frames is left out, with a message.
    data["scaling_repeats"][0] = row("densevo_photo_l0", "A", 2, [1, 1], [4], repeat=1)
    clean, problems = report.validate_rows(data)
    assert len(problems) == 1 and "repeated 2-thread run" in problems[0]
    assert len(report.compute_targets(clean)["threads"][0]["speedups_alone"]) == 2


def interleaved_row(seq, one, two, passes, frames=3, run=0, diff=0.0):
    """An interleaved scaling run: per thread count, per-frame (prep, align) pairs pooled over
    the passes; the 2-thread calls kept 1.5 cores busy."""
    def rec(times, cores):
        prep = [float(p) for p, _ in times]
        align = [float(a) for _, a in times]
        return {"prep_ms": prep, "align_ms": align, "prep_cpu_ms": [x * cores for x in prep],
                "align_cpu_ms": [x * cores for x in align], "failures": 0}
    return {"method": "densevo_photo_l0", "sequence": seq, "threads": 2, "status": "ok",
            "frames": frames, "passes": passes, "interleave": [1, 2], "run": run,
            "per_threads": {"1": rec(one, 1.0), "2": rec(two, 1.5)},
            "max_pose_difference": {"2": diff}}


def test_interleaved_scaling_decides_the_target(report):
    data = results_dict()
    # Two passes over frames 1-2 of A: 1 thread 10, 12 | 20, 18 ms (median of all 15),
    # 2 threads 5, 7 | 11, 9 ms (median 8): speed-up 15 / 8; per pass 11/6 and 19/10.
    data["scaling_interleaved"] = [interleaved_row(
        "A", [(1, 9), (1, 11), (1, 19), (1, 17)], [(1, 4), (1, 6), (1, 10), (1, 8)], passes=2)]
    clean, problems = report.validate_rows(data)
    assert problems == []
    t = report.compute_targets(clean)["threads"]
    a = t[0]
    assert a["il_ms_1"] == pytest.approx(15.0) and a["il_ms_n"] == pytest.approx(8.0)
    assert a["il_speedup"] == pytest.approx(15.0 / 8.0) and a["il_pass"]
    assert a["il_speedups"] == pytest.approx([11.0 / 6.0, 19.0 / 10.0])
    assert a["il_cores_busy"] == pytest.approx(1.5) and a["il_pose_diff"] == 0.0
    assert "il_speedup" not in t[1]  # B has no interleaved run
    text = report._targets(clean)
    assert "| `A` | 3 x 2 | 15.00 | 8.00 | 1.88 | 1.83 / 1.90 | pass | 0.0e+00 | 1.50 |" in text
    assert "interleaved, on **1 of 1** sequences" in text
    # Below the target: 1 thread 12 ms against 2 threads 8 ms is 1.5x.
    data["scaling_interleaved"] = [interleaved_row(
        "A", [(1, 11)] * 4, [(1, 7)] * 4, passes=2)]
    a = report.compute_targets(report.validate_rows(data)[0])["threads"][0]
    assert a["il_speedup"] == pytest.approx(1.5) and a["il_pass"] is False
    assert "interleaved, on **0 of 1** sequences" in report._targets(report.validate_rows(data)[0])
    # A run that timed the wrong number of frames is left out, with a message.
    data["scaling_interleaved"] = [interleaved_row("A", [(1, 11)] * 3, [(1, 7)] * 3, passes=2)]
    clean, problems = report.validate_rows(data)
    assert len(problems) == 1 and "interleaved scaling run" in problems[0]
    assert "il_speedup" not in report.compute_targets(clean)["threads"][0]
    # So is one of another run than the 2-thread row's.
    data["scaling_interleaved"] = [interleaved_row("A", [(1, 11)] * 4, [(1, 7)] * 4, passes=2,
                                                   run=1)]
    assert "il_speedup" not in report.compute_targets(report.validate_rows(data)[0])["threads"][0]


def test_the_report_says_which_jobs_ran_alone(report):
    data = results_dict()
    assert "ran alone, one at a time" not in report._targets(report.validate_rows(data)[0])
    data["runs"][0]["alone_methods"] = ["densevo_photo_l0", "opencv_rgb"]
    text = report._targets(report.validate_rows(data)[0])
    assert ("The 1-thread jobs of `densevo_photo_l0`, `opencv_rgb` ran alone, one at a time; the "
            "other 1-thread jobs ran two at a time") in text
    assert "its job of this method also ran alone" in text
    # A method that ran alone in one run but not in the other does not count.
    data["runs"].append({"arguments": {"timing_frames": 3}, "alone_methods": ["opencv_rgb"]})
    assert report._alone(data) == ["opencv_rgb"]
    data["runs"][1]["alone_methods"] = data["runs"][0]["alone_methods"] = sorted(
        {r["method"] for r in data["results"]})
    assert "Every 1-thread job ran alone" in report._targets(report.validate_rows(data)[0])


def test_default_configuration_targets(report):
    """(e): the default's time against OpenCV RGB (<= 1/6) and level 1's (<= 1/15), the ATE
    bounds on fr1 and the best-peer comparison on a synthetic variant."""
    seqs = [{"name": "fr1_rpy", "frames": 6, "description": "rpy"},
            {"name": "synth_exposure", "frames": 6, "description": "exposure"}]
    failed_twice = row("densevo_odometry_frame", "fr1_rpy", 1, [1] * 6, [9] * 5, ate=0.030)
    failed_twice["ok"] = [True, False, True, False, True]
    failed_twice["metrics"]["failures"] = 2
    r = [
        failed_twice,
        row("densevo_photo_l1", "fr1_rpy", 1, [1] * 6, [5] * 5, ate=0.040),
        row("opencv_rgb", "fr1_rpy", 1, [5] * 6, [85] * 5, ate=0.050),
        row("densevo_odometry_frame", "synth_exposure", 1, [1] * 6, [19] * 5, ate=0.004),
        row("densevo_photo_l1", "synth_exposure", 1, [1] * 6, [5] * 5, ate=0.004),
        row("opencv_rgb", "synth_exposure", 1, [5] * 6, [85] * 5, ate=0.003),
    ]
    data = {"sequences": seqs, "results": r, "arguments": {"threads": [1]}, "runs": [{}]}
    t = report.compute_targets(report.validate_rows(data)[0])
    rpy, exposure = t["default"]
    # 10 ms against 90 ms: within 1/6; level 1 at 6/90 = 1/15 exactly: met (<=).
    assert rpy["ratio_wall"] == pytest.approx(10.0 / 90.0) and rpy["pass_wall"]
    assert rpy["l1_ratio_wall"] == pytest.approx(6.0 / 90.0) and rpy["l1_pass_wall"]
    # 30 mm <= 34 mm, but two failed frames where at most one is allowed.
    assert rpy["ate_ok"] is True and rpy["failures"] == 2 and rpy["failed_ok"] is False
    # 20 ms against 90 ms misses 1/6; 4 mm is worse than OpenCV RGB's 3 mm.
    assert exposure["pass_wall"] is False and exposure["ate_ok"] is False
    text = report._targets(data)
    assert "(e) The default configuration" in text and "accuracy targets met on 0 of 2" in text
