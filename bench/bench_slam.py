"""Benchmark of ``densevo run --mode slam`` (densevo.slam) against densevo's odometry.

Runs SLAM, and odometry in frame and keyframe mode, on

- full TUM fr1/rpy: ``--rpy PATH``, else ``$DENSEVO_DATA/rgbd_dataset_freiburg1_rpy``
  (skipped with a note when neither is there);
- the 37-frame fr1/xyz chunk at ``../shared/data/tum_fr1_xyz_first37`` beside the repository
  (or ``--xyz PATH``);
- the synthetic loop sequence (``densevo synth --motion loop``, 120 frames at 160x120, rendered
  into a temporary folder),

and prints per run the ATE RMSE, the median tracking time per frame, and how far the back end
lagged (keyframes waiting to be optimised: maximum and mean over the keyframes), plus the
acceptance checks of issue 14.

Tracking time per frame is the wall time of the tracking call, measured around it with
``time.perf_counter``: ``Slam.track_frame`` for SLAM (``SlamRun.track_ms``; its back end runs
alongside), ``Odometry.track_frame`` for the odometry rows; 1 alignment thread. Reading and
decoding the frame is not counted (for SLAM it runs ahead in a prefetch thread, for odometry
before the call). The median is over the aligned frames. ``slam (thread)`` is SLAM with the
back end's optimisation in its thread instead of the optimiser process and at normal priority
(``--compare-thread``), the design before; ``slam (realtime)`` hands frames to the tracker at
the camera's rate (``--realtime``, ``run_slam(realtime=True)``) so that the back end gets the
time the tracker waits for the next frame, as with a live camera. The load average is printed: on a shared machine
compare rows of the same run. Usage::

    python bench/bench_slam.py [--rpy PATH] [--xyz PATH] [--json OUT] [--compare-thread] [--realtime]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "python"))

from densevo import AlignOptions  # noqa: E402
from densevo import io as dio  # noqa: E402
from densevo.cli.report import evaluate  # noqa: E402
from densevo.cli.run import _image_size, resolve_camera  # noqa: E402
from densevo.odometry import Odometry, OdometryOptions  # noqa: E402
from densevo.slam import SlamOptions  # noqa: E402
from densevo.slam.runner import run_slam  # noqa: E402


def _ate_mm(seq, traj) -> float:
    return float(evaluate(seq.groundtruth, traj).ate.rmse) * 1000.0


def _odometry_row(seq, camera, mode: str) -> dict:
    odometry = Odometry(camera, OdometryOptions(mode=mode, align=AlignOptions(threads=1)))
    results, track_ms = [], []
    for index in range(len(seq)):
        rgb, depth = seq.read_frame(index)
        frame = odometry.make_frame(rgb, depth)
        t0 = time.perf_counter()
        r = odometry.track_frame(frame, float(seq.timestamps[index]), index)
        track_ms.append(1000.0 * (time.perf_counter() - t0))
        results.append(r)
    traj = dio.Trajectory(np.array([r.timestamp for r in results]),
                          np.stack([r.T_world_cam for r in results]))
    ms = [t for r, t in zip(results, track_ms) if r.status not in ("first", "no_depth")]
    return {"ate_mm": _ate_mm(seq, traj), "median_ms": float(np.median(ms)),
            "median_align_ms": float(np.median([r.ms for r in results
                                                if r.status not in ("first", "no_depth")])),
            "failures": sum(1 for r in results if not r.ok)}


def _slam_row(seq, camera, realtime: bool = False, **slam_fields) -> dict:
    options = SlamOptions(odometry=OdometryOptions(mode="keyframe",
                                                   align=AlignOptions(threads=1)), **slam_fields)
    t0 = time.perf_counter()
    load0 = os.getloadavg()[0]
    run = run_slam(seq, options, camera=camera, realtime=realtime)
    s = run.slam.stats
    row = {
        "ate_mm": _ate_mm(seq, run.trajectory), "median_ms": run.median_ms,
        "median_align_ms": run.median_align_ms,
        "failures": run.failures, "keyframes": len(run.slam.graph), "loop_edges": s.loops,
        "loop_checks": s.loop_checks, "backend_lag_max": s.lag_max,
        "backend_lag_mean": s.lag_mean, "tracking_seconds": run.seconds,
        "backend_loop_seconds": s.loop_seconds, "backend_optimize_seconds": s.optimize_seconds,
        "backend_optimizations": s.optimizations, "process_failures": s.process_failures,
        "final_optimisation_seconds": run.optimize_seconds,
        "final_loop_search_seconds": s.final_loop_seconds,
        "final_solve_seconds": s.final_optimize_seconds,
        "total_seconds": time.perf_counter() - t0,
        "load_average": [load0, os.getloadavg()[0]],
    }
    first, last = run.trajectory.poses[0], run.trajectory.poses[-1]
    row["last_to_first_mm"] = float(np.linalg.norm(last[:3, 3] - first[:3, 3])) * 1000
    run.slam.close()
    return row


def bench_sequence(name: str, path: Path, compare_thread: bool = False,
                   realtime: bool = False) -> dict:
    seq = dio.load_sequence(path)
    camera = resolve_camera(seq, None, _image_size(seq.rgb_paths[0]))[0]
    row = {"sequence": name, "frames": len(seq), "load_average_start": os.getloadavg()[0]}
    for mode in ("frame", "keyframe"):
        row[f"odometry_{mode}"] = _odometry_row(seq, camera, mode)
    row["slam"] = _slam_row(seq, camera)
    if compare_thread:
        row["slam_thread"] = _slam_row(seq, camera, backend_process=False, backend_nice=0)
    if realtime:
        row["slam_realtime"] = _slam_row(seq, camera, realtime=True)
    row["load_average_end"] = os.getloadavg()[0]
    return row


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rpy", type=Path, default=None, help="TUM fr1/rpy folder")
    p.add_argument("--xyz", type=Path, default=REPO.parent / "shared" / "data" / "tum_fr1_xyz_first37")
    p.add_argument("--json", type=Path, default=None, help="write the rows as JSON")
    p.add_argument("--compare-thread", action="store_true",
                   help="also run SLAM with the optimisation in the back-end thread")
    p.add_argument("--realtime", action="store_true",
                   help="also run SLAM with frames handed over at the camera's rate "
                   "(their timestamps)")
    p.add_argument("--only", default=None, help="run only this sequence (fr1_rpy, fr1_xyz_37, "
                   "synth_loop)")
    args = p.parse_args(argv)
    rpy = args.rpy
    if rpy is None and os.environ.get("DENSEVO_DATA"):
        rpy = Path(os.environ["DENSEVO_DATA"]) / "rgbd_dataset_freiburg1_rpy"
    rows = []
    with tempfile.TemporaryDirectory(prefix="densevo_bench_slam_") as tmp:
        from densevo import synth

        loop = Path(tmp) / "synth_loop"
        synth.write_sequence(loop, frames=120, motion="loop", width=160, height=120, seed=0,
                             supersample=1)
        todo = [("synth_loop", loop)]
        if args.xyz.is_dir():
            todo.insert(0, ("fr1_xyz_37", args.xyz))
        else:
            print(f"note: fr1/xyz chunk not found at {args.xyz}; skipped")
        if rpy is not None and rpy.is_dir():
            todo.insert(0, ("fr1_rpy", rpy))
        else:
            print("note: fr1/rpy not found (give --rpy PATH or set DENSEVO_DATA); skipped")
        for name, path in todo:
            if args.only is not None and name != args.only:
                continue
            print(f"running {name} ...", flush=True)
            rows.append(bench_sequence(name, path, args.compare_thread, args.realtime))

    print()
    print(f"{'sequence':<12} {'method':<18} {'ATE mm':>8} {'median ms':>10} {'failed':>7} "
          f"{'kf':>5} {'loops':>6} {'lag max':>8} {'lag mean':>9}")
    for row in rows:
        for key in ("odometry_frame", "odometry_keyframe", "slam", "slam_thread",
                    "slam_realtime"):
            if key not in row:
                continue
            r = row[key]
            extra = (f"{r['keyframes']:>5} {r['loop_edges']:>6} {r['backend_lag_max']:>8} "
                     f"{r['backend_lag_mean']:>9.2f}" if key.startswith("slam") else "")
            print(f"{row['sequence']:<12} {key:<18} {r['ate_mm']:>8.2f} {r['median_ms']:>10.1f} "
                  f"{r['failures']:>7} {extra}")
    print()
    for row in rows:
        print(f"{row['sequence']}: load average {row['load_average_start']:.1f} at the start, "
              f"{row['load_average_end']:.1f} at the end; SLAM back end: loop checks "
              f"{row['slam']['backend_loop_seconds']:.1f} s, optimisations "
              f"{row['slam']['backend_optimize_seconds']:.1f} s; final optimisation "
              f"{row['slam']['final_optimisation_seconds']:.1f} s (loop search "
              f"{row['slam']['final_loop_search_seconds']:.1f} s, solve "
              f"{row['slam']['final_solve_seconds']:.1f} s)")
    for row in rows:
        s, f, k = row["slam"], row["odometry_frame"], row["odometry_keyframe"]
        if row["sequence"] == "fr1_rpy":
            print(f"fr1/rpy: SLAM ATE {s['ate_mm']:.1f} mm (target <= 18): "
                  f"{'yes' if s['ate_mm'] <= 18 else 'no'}; median tracking "
                  f"{s['median_ms']:.1f} ms (target <= 33): {'yes' if s['median_ms'] <= 33 else 'no'}"
                  f"; keyframe odometry alone in this run: {k['median_ms']:.1f} ms")
        elif row["sequence"] == "fr1_xyz_37":
            best = min(f["ate_mm"], k["ate_mm"])
            print(f"fr1/xyz-37: SLAM ATE {s['ate_mm']:.2f} mm vs odometry {f['ate_mm']:.2f} "
                  f"(frame) / {k['ate_mm']:.2f} (keyframe): no worse than frame-mode odometry: "
                  f"{'yes' if s['ate_mm'] <= f['ate_mm'] else 'no'}; than the best: "
                  f"{'yes' if s['ate_mm'] <= best else 'no'}")
        else:
            print(f"synthetic loop: SLAM ATE {s['ate_mm']:.2f} mm vs frame mode {f['ate_mm']:.2f} "
                  f"(<= 1/3: {'yes' if s['ate_mm'] <= f['ate_mm'] / 3 else 'no'}); last pose "
                  f"{s['last_to_first_mm']:.1f} mm from the first (<= 10: "
                  f"{'yes' if s['last_to_first_mm'] <= 10 else 'no'})")
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
