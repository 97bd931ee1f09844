"""``densevo run --mode slam``: dense SLAM over a TUM sequence (see :mod:`densevo.slam`).

Writes, once tracking and the final optimisation are done (or the run was interrupted, with
what was tracked so far and the graph optimised up to then):

- the optimised trajectory (TUM format) at ``--output``;
- the per-frame CSV beside it (``<trajectory>.frames.csv``, optimised poses);
- the keyframe graph in g2o's text format at ``--graph`` (default ``<trajectory>.g2o``).

Each file is written to a temporary file that then replaces it, so an interruption during the
writing never leaves a truncated file. The folders are checked before tracking starts, so an
unwritable output is reported before the run rather than after it.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

from .. import io as dio
from ..errors import InputError
from ..io import CameraSpec, TumSequence
from ..odometry import FrameResult
from ..options import OdometryOptions
from . import report
from .progress import Progress
from .sidecar import FramesWriter, sidecar_path

__all__ = ["graph_path_for", "run_slam_command"]


def graph_path_for(traj_path: Path) -> Path:
    """Default graph file: ``<trajectory>.g2o`` beside the trajectory."""
    return traj_path.with_name(traj_path.name + ".g2o")


def _check_writable(path: Path, what: str) -> None:
    """Fail now, with a line naming ``path``, if ``path`` cannot be written."""
    if path.is_dir():
        raise InputError(f"cannot write {what} {path}: it is a folder")
    folder = path.parent if str(path.parent) else Path(".")
    if not folder.is_dir():
        raise InputError(f"cannot write {what} {path}: folder {folder} does not exist")
    try:
        fd, probe = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".probe", dir=folder)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"cannot write {what} {path}: {exc.strerror or exc}") from None
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"cannot write {what} {path}: permission denied")


def _write_outputs(traj_path: Path, frames_path: Path, settings: Dict[str, Any],
                   results: List[FrameResult]) -> None:
    tmp_traj = traj_path.with_name(traj_path.name + ".tmp")
    tmp_frames = frames_path.with_name(frames_path.name + ".tmp")
    try:
        with dio.TrajectoryWriter(tmp_traj) as traj, FramesWriter(tmp_frames, settings) as frames:
            for r in results:
                traj.write(r.timestamp, r.T_world_cam)
                frames.write(r)
        os.replace(tmp_traj, traj_path)
        os.replace(tmp_frames, frames_path)
    except OSError as exc:
        raise InputError(f"cannot write {traj_path}: {exc.strerror or exc}") from None


def _fmt(x: float, spec: str) -> str:
    return format(x, spec) if math.isfinite(x) else "n/a"


def run_slam_command(
    args: argparse.Namespace,
    sequence: TumSequence,
    camera: CameraSpec,
    camera_source: str,
    odometry: OdometryOptions,
    slam_config: Optional[Mapping[str, Any]],
    traj_path: Path,
    settings: Dict[str, Any],
) -> int:
    """The ``--mode slam`` branch of ``densevo run``; returns the exit status."""
    from ..slam import SlamOptions, write_g2o
    from ..slam.optimizer import require_gtsam
    from ..slam.runner import run_slam
    from .run import StopSignals

    require_gtsam()
    err = sys.stderr
    graph_path = args.graph if getattr(args, "graph", None) is not None else graph_path_for(
        traj_path)
    frames_path = sidecar_path(traj_path)
    if args.resume:
        raise InputError(
            "cannot resume a --mode slam run: loop closures and optimisation depend on every "
            f"keyframe, so run it again without --resume ({traj_path} holds the trajectory "
            "optimised up to the interruption)"
        )
    odometry.mode = "keyframe"
    try:
        options = SlamOptions.from_dict(dict(slam_config or {}), odometry=odometry)
    except InputError as exc:
        raise InputError(f"config [slam]: {exc}") from None
    for path, what in ((traj_path, "trajectory"), (frames_path, "frames file"),
                       (graph_path, "graph file")):
        _check_writable(path, what)
    settings = dict(settings)
    settings["slam"] = {k: v for k, v in options.to_dict().items() if k != "odometry"}
    total = len(sequence) if args.max_frames is None else min(len(sequence), args.max_frames)

    progress = Progress(total, "slam", stream=err)
    state = {"failed": 0}

    def on_frame(r: FrameResult) -> None:
        state["failed"] += 0 if r.ok else 1
        progress.update(r.index + 1, extra=f"{state['failed']} failed")

    def on_skip(index: int, message: str) -> None:
        progress.note(f"densevo: warning: skipping frame {index}: {message}")

    stop = StopSignals()
    try:
        with stop:
            run = run_slam(sequence, options, max_frames=args.max_frames, on_frame=on_frame,
                           camera=camera, on_skip=on_skip, should_stop=stop)
    finally:
        progress.close()
    slam = run.slam
    results = run.results
    _write_outputs(traj_path, frames_path, settings, results)
    try:
        write_g2o(graph_path, slam.graph)
    except InputError as exc:
        raise InputError(f"{exc} (the trajectory is written: {traj_path})") from None

    stats = slam.stats
    if run.interrupted:
        err.write(
            f"densevo: interrupted after {run.next_index} of {total} frames (trajectory so far: "
            f"{traj_path}; graph optimised up to then: {graph_path})\n"
        )
        return stop.exit_status
    failures = run.failures
    err.write(
        f"densevo: tracked {run.tracked} frames in {run.seconds:.1f} s "
        f"({_fmt(run.fps, '.1f')} fps end to end, median tracking {_fmt(run.median_ms, '.0f')} "
        f"ms), {failures} failed, {len(run.skipped)} skipped; {len(slam.graph)} keyframes, "
        f"{stats.loops} loop edges ({stats.loop_checks} checked), back end lag max "
        f"{stats.lag_max} keyframes (mean {stats.lag_mean:.1f}), final optimisation "
        f"{run.optimize_seconds:.1f} s\n"
    )
    if len(results) == 1:
        err.write("densevo: warning: only one frame: the graph has a single keyframe and "
                  "nothing to optimise\n")
    elif len(results) > 1 and failures >= len(results) - 1:
        err.write(f"densevo: warning: tracking failed on all {failures} frames after the "
                  "first: the trajectory is the motion prediction only\n")

    estimate = run.trajectory
    evaluation = None
    if sequence.groundtruth is not None and len(estimate):
        evaluation = report.evaluate(sequence.groundtruth, estimate)
    plots: List[str] = []
    if args.plot is not None and len(estimate):
        plots = [str(p) for p in report.write_plots(
            args.plot, sequence.groundtruth, estimate, evaluation, title=sequence.root.name)]
    summary: Dict[str, Any] = {
        "sequence": str(sequence.root), "trajectory": str(traj_path),
        "frames_file": str(frames_path), "graph_file": str(graph_path), "mode": "slam",
        "camera": settings.get("camera"), "camera_source": camera_source,
        "frames": len(results), "total": total, "failures": failures,
        "skipped": len(run.skipped), "keyframes": len(slam.graph), "loop_edges": stats.loops,
        "loop_checks": stats.loop_checks, "optimizations": stats.optimizations,
        "backend_lag_max": stats.lag_max, "backend_lag_mean": stats.lag_mean,
        "fps": report.json_number(run.fps), "seconds": run.seconds,
        "optimize_seconds": run.optimize_seconds,
        "median_ms_per_frame": report.json_number(run.median_ms),
        "median_align_ms_per_frame": report.json_number(run.median_align_ms),
        "backend_loop_seconds": stats.loop_seconds,
        "backend_optimize_seconds": stats.optimize_seconds,
        "backend_process_failures": stats.process_failures,
        "final_loop_search_seconds": stats.final_loop_seconds,
        "final_solve_seconds": stats.final_optimize_seconds,
        "has_groundtruth": sequence.groundtruth is not None,
    }
    summary.update(report.metrics_dict(evaluation if evaluation is not None
                                       else report.Evaluation()))
    summary["plots"] = plots
    if args.json:
        report.print_json(summary)
    else:
        out = sys.stdout
        out.write(f"trajectory: {traj_path} ({len(results)} poses, optimised; per-frame data: "
                  f"{frames_path}; graph: {graph_path})\n")
        out.write(f"camera: {camera_source}; mode: slam\n")
        report.write_metrics_and_plots(out, evaluation, plots)
    return 0
