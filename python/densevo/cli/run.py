"""``densevo run``: track a TUM RGB-D sequence, write its trajectory, evaluate it.

Parsing and printing; the camera is chosen by :func:`densevo.io.resolve_camera`, the resume
files are :mod:`densevo.io.resume`, the tracking is :func:`densevo.runner.record_sequence` and
the evaluation :func:`densevo.eval.evaluate`.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, Tuple

from .. import io as dio
from ..errors import InputError
from ..eval import Evaluation, evaluate, json_number, metrics_dict
from ..io import CameraSpec, TumSequence
from ..io.camera_file import camera_list, read_camera_file, resolve_camera  # noqa: F401
from ..io.config import read_config
from ..io.resume import load_resume_state, run_settings, sidecar_path  # noqa: F401
from ..odometry import FrameResult
from ..options import OdometryOptions, build_options
from ..runner import DEFAULT_PREFETCH, record_sequence
from .argtypes import (nonnegative_int, positive_float as _positive_float,
                       positive_int as _positive_int)
from . import fuse_cmd, inputs, report, results, viewer_cmd
from .progress import Progress


# ------------------------------------------------------------------------------------------------
# signals


class StopSignals:
    """While active, SIGINT and SIGTERM ask the run to stop after the current frame (the
    trajectory then ends with a complete line). A second signal raises KeyboardInterrupt."""

    def __init__(self) -> None:
        self.signum: Optional[int] = None
        self._previous: Dict[int, Any] = {}

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            raise KeyboardInterrupt
        self.signum = signum

    def __call__(self) -> bool:
        return self.signum is not None

    def __enter__(self) -> "StopSignals":
        if threading.current_thread() is threading.main_thread():
            for s in (signal.SIGINT, signal.SIGTERM):
                self._previous[s] = signal.signal(s, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)
        self._previous.clear()

    @property
    def exit_status(self) -> int:
        """128 + signal number, as a shell reports a process ended by that signal."""
        return 128 + int(self.signum if self.signum is not None else signal.SIGINT)


# ------------------------------------------------------------------------------------------------
# the run


@dataclass
class RunOutcome:
    status: int
    summary: Dict[str, Any]
    evaluation: Optional[Evaluation]


def _image_size(path: Path) -> Tuple[int, int]:
    rgb = dio.read_rgb(path)
    return rgb.shape[1], rgb.shape[0]


def _fmt(x: float, spec: str) -> str:
    return format(x, spec) if math.isfinite(x) else "n/a"


def track_and_report(
    sequence: TumSequence,
    camera: CameraSpec,
    camera_source: str,
    options: OdometryOptions,
    traj_path: Path,
    *,
    max_frames: Optional[int] = None,
    resume: bool = False,
    plot: Optional[Path] = None,
    quiet: bool = False,
    label: str = "tracking",
    title: Optional[str] = None,
    after_frame: Optional[Callable[[FrameResult], None]] = None,
    prefetch: int = DEFAULT_PREFETCH,
) -> RunOutcome:
    """Track ``sequence`` into ``traj_path`` (and its frames sidecar), evaluate against the
    ground truth when there is one, write plots, print a report on stdout unless ``quiet``.
    Returns the exit status (0, or 128 + signal when interrupted) and the summary dict.
    ``after_frame`` is called with every new result after it is written (e.g. a viewer).
    ``prefetch``: frames decoded ahead in a second thread (:data:`densevo.runner.DEFAULT_PREFETCH`;
    0 decodes in this thread; the results are the same)."""
    frames_path = sidecar_path(traj_path)
    settings = run_settings(sequence, camera, options)
    history: List[FrameResult] = []
    err = sys.stderr
    if resume:
        history, note = load_resume_state(traj_path, frames_path, settings)
        if note:
            err.write(f"densevo: {note}\n")
    total = len(sequence) if max_frames is None else min(len(sequence), max_frames)
    start = history[-1].index + 1 if history else 0
    if history and start >= total:
        err.write(f"densevo: {traj_path} already holds all {total} frames\n")

    progress = Progress(total - start, label, stream=err, interactive=False if quiet else None)
    state = {"failed": 0, "next": start}

    def on_frame(r: FrameResult) -> None:
        state["failed"] += 0 if r.ok else 1
        state["next"] = r.index + 1
        progress.update(r.index + 1 - start, extra=f"{state['failed']} failed")
        if after_frame is not None:
            after_frame(r)

    def on_skip(index: int, message: str) -> None:
        state["next"] = index + 1
        progress.note(f"densevo: warning: skipping frame {index}: {message}")

    stop = StopSignals()
    interrupted_by_keyboard = False
    run = None
    try:
        with stop:
            try:
                run = record_sequence(
                    sequence, options, traj_path, camera=camera, settings=settings,
                    history=history, max_frames=max_frames, on_frame=on_frame, on_skip=on_skip,
                    should_stop=stop, prefetch=prefetch,
                )
            except KeyboardInterrupt:
                interrupted_by_keyboard = True
    finally:
        progress.close()

    done_index = run.next_index if run is not None else state["next"]
    if interrupted_by_keyboard:
        # The interrupt may land between writing a frame's rows and on_frame: count what the
        # frames file holds, which is what --resume continues from.
        try:
            rows = dio.read_frames(frames_path)[1]
            done_index = max(done_index, rows[-1].index + 1) if rows else done_index
        except (InputError, OSError):
            pass
    if interrupted_by_keyboard or (run is not None and run.interrupted):
        err.write(
            f"densevo: interrupted after {done_index} of {total} frames (trajectory so far: "
            f"{traj_path}; continue with --resume)\n"
        )
        status = 130 if interrupted_by_keyboard else stop.exit_status
        return RunOutcome(status, {"interrupted": True, "frames": done_index}, None)
    assert run is not None

    results = run.results
    estimate = run.trajectory
    skipped = run.next_index - len(results)
    failures = run.failures
    err.write(
        f"densevo: tracked {run.tracked} frames in {run.seconds:.1f} s "
        f"({_fmt(run.fps, '.1f')} fps end to end, median alignment "
        f"{_fmt(run.median_ms, '.0f')} ms), {failures} failed, {skipped} skipped\n"
    )
    evaluation = None
    if sequence.groundtruth is not None and len(estimate):
        evaluation = evaluate(sequence.groundtruth, estimate)
    plots: List[str] = []
    if plot is not None and len(estimate):
        plots = [str(p) for p in report.write_plots(
            plot, sequence.groundtruth, estimate, evaluation, title=title or sequence.root.name
        )]

    summary: Dict[str, Any] = {
        "sequence": str(sequence.root),
        "trajectory": str(traj_path),
        "frames_file": str(frames_path),
        "mode": options.mode,
        "use_prior": bool(options.use_prior),
        "camera": camera_list(camera),
        "camera_source": camera_source,
        "frames": len(results),
        "total": total,
        "failures": failures,
        "skipped": skipped,
        "keyframes": sum(1 for r in results if r.keyframe),
        "resumed_from": start if history else None,
        "fps": json_number(run.fps),
        "seconds": run.seconds,
        "median_ms_per_frame": json_number(run.median_ms),
        "has_groundtruth": sequence.groundtruth is not None,
    }
    if evaluation is not None:
        summary.update(metrics_dict(evaluation))
    else:
        summary.update(metrics_dict(Evaluation()))
    summary["plots"] = plots
    if not quiet:
        out = sys.stdout
        out.write(f"trajectory: {traj_path} ({len(results)} poses; per-frame data: "
                  f"{frames_path})\n")
        out.write(f"camera: {camera_source}; mode: {options.mode}"
                  f"{', with motion prior' if options.use_prior else ''}\n")
        report.write_metrics_and_plots(out, evaluation, plots)
    return RunOutcome(0, summary, evaluation)




def add_parser(sub: Any, parents: List[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "run",
        parents=parents,
        help="track a TUM RGB-D sequence and write its trajectory",
        description=(
            "Track a TUM RGB-D sequence folder with dense direct odometry. The trajectory is "
            "written in TUM format as it goes (with a per-frame CSV beside it); with a "
            "groundtruth.txt the ATE and RPE are printed."
        ),
    )
    p.add_argument("sequence", type=Path,
                   help="TUM, ICL-NUIM or 7-Scenes folder, ROS bag (.bag, .db3, .mcap) or "
                        "RealSense recording")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="trajectory file (default: a folder results/<sequence>_<time>/ with "
                        "trajectory, per-frame CSV, options, metrics and plots)")
    p.add_argument("--camera", default=None,
                   help="preset (fr1, fr2, fr3, ros) or fx,fy,cx,cy[,k1,k2,p1,p2,k3] "
                        "(default: camera.txt in the folder, else the folder name's preset)")
    p.add_argument("--depth-scale", type=_positive_float, default=None,
                   help="depth image units per metre (default: from the data or its layout)")
    p.add_argument("--mode", choices=("frame", "keyframe", "slam"), default=None,
                   help="align with the previous frame or with a keyframe, or run dense SLAM "
                        "(keyframe graph, loop closures, optimised trajectory)")
    p.add_argument("--max-frames", type=_positive_int, default=None,
                   help="track only the first N frames")
    p.add_argument("--config", type=Path, default=None,
                   help="TOML (or .json) file of odometry and alignment options")
    p.add_argument("--plot", type=Path, default=None,
                   help="write a trajectory plot (and NAME_errors.png beside it)")
    p.add_argument("--json", action="store_true",
                   help="print one JSON object with the results on stdout")
    p.add_argument("--threads", type=_positive_int, default=None,
                   help="threads of each alignment")
    p.add_argument("--prefetch", type=nonnegative_int, default=DEFAULT_PREFETCH, metavar="N",
                   help="frames decoded ahead in a second thread while the current one is "
                        f"aligned (default {DEFAULT_PREFETCH}; 0: decode in the tracking thread, "
                        "so the run uses only the --threads of its alignment; same results)")
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run from its trajectory and frames file")
    inputs.add_arguments(p)
    # --- viewer and dense reconstruction (optional extras; cli/viewer_cmd.py, cli/fuse_cmd.py)
    viewer_cmd.add_viewer_arguments(p)
    fuse_cmd.add_fusion_arguments(p)
    # ---
    # --- slam (densevo.cli.slam_cmd) ---
    p.add_argument("--graph", type=Path, default=None,
                   help="--mode slam: keyframe graph file, g2o format "
                        "(default: <trajectory>.g2o)")
    # --- end slam ---
    p.set_defaults(func=run_command)


def run_command(args: argparse.Namespace) -> int:
    if args.plot is not None and not args.plot.parent.is_dir():
        # Checked first: finding out after tracking the whole sequence would waste the run.
        raise InputError(f"cannot write plot {args.plot}: folder {args.plot.parent} does not exist")
    fuse_cmd.check_fusion_args(args)  # optional extras: checked before tracking
    viewer_cmd.check_viewer_args(args)
    config = read_config(args.config) if args.config is not None else None
    # --- slam: its options are the [slam] table of the config; tracking is in keyframe mode ---
    slam_mode = args.mode == "slam"
    if args.graph is not None and not slam_mode:
        raise InputError("--graph is written by --mode slam only")
    slam_config = dict(config).pop("slam", None) if slam_mode and config else None
    if slam_mode and config:
        config = {k: v for k, v in config.items() if k != "slam"}
    # --- end slam ---
    options = build_options(
        config, source=f"config {args.config}" if args.config else "options",
        overrides={"mode": "keyframe" if slam_mode else args.mode,
                   "depth_scale": args.depth_scale, "threads": args.threads},
    )
    # -- input through a dataloader (densevo.io.loaders; see cli/inputs.py) ------------------
    opened = inputs.open_input(
        args, options,
        depth_scale_given=args.depth_scale is not None or inputs.config_sets_depth_scale(config),
        tum_camera=resolve_camera, image_size=_image_size,
    )
    try:
        sequence, camera, camera_source = opened.sequence, opened.camera, opened.camera_source
        for warning in opened.warnings:
            sys.stderr.write(f"densevo: warning: {warning}\n")
        # -- output: -o as before, else a results folder (cli/results.py) -------------------
        folder = None
        if args.output is not None:
            traj_path = args.output
        else:
            folder = _results_folder(args, opened.name)
            traj_path = folder / results.TRAJECTORY_NAME
        plot = args.plot if args.plot is not None or folder is None else folder / "trajectory.png"
        # --- slam ---
        if slam_mode:
            from .slam_cmd import run_slam_command

            return run_slam_command(args, sequence, camera, camera_source, options, slam_config,
                                    traj_path, run_settings(sequence, camera, options))
        # --- end slam ---
        viewer = viewer_cmd.open_viewer(args, sequence, camera, options)  # None without --rerun
        try:
            outcome = track_and_report(
                sequence, camera, camera_source, options, traj_path, max_frames=args.max_frames,
                resume=args.resume, plot=plot, quiet=args.json,
                after_frame=None if viewer is None else viewer.log_result,
                prefetch=args.prefetch,
            )
        finally:
            problem = viewer.close() if viewer is not None else None
            if problem:
                sys.stderr.write(f"densevo: warning: {problem}\n")
        if outcome.status == 0:
            fused = fuse_cmd.fuse_after_run(args, sequence, camera, options, traj_path)
            if fused is not None:
                outcome.summary["reconstruction"] = fused
        outcome.summary["dataloader"] = opened.loader
        if folder is not None and outcome.status == 0:
            outcome.summary["results"] = str(folder)
            outcome.summary.update(results.write_results(
                folder, traj_path, options, outcome.summary))
            if not args.json:
                sys.stdout.write(f"results: {folder}\n")
    finally:
        inputs.close_input(opened)
    if outcome.status == 0 and args.json:
        report.print_json(outcome.summary)
    return outcome.status


def _results_folder(args: argparse.Namespace, name: str) -> Path:
    """A new results folder, or with --resume the one ``results/latest`` points to."""
    base = Path.cwd() / "results"
    if args.resume:
        latest = results.latest_folder(base)
        if latest is None:
            raise InputError(f"--resume without -o continues {base / 'latest'}, which does not "
                             "exist; give -o with the trajectory to continue")
        return latest
    return results.new_results_folder(base, name)
