"""``densevo run``: track a TUM RGB-D sequence, write its trajectory, evaluate it."""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import tempfile
import threading
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

from .. import io as dio
from ..errors import InputError
from ..io import CAMERA_PRESETS, CameraSpec, TrajectoryWriter, TumSequence, parse_camera
from ..odometry import FrameResult, OdometryOptions, run_sequence
from . import report
from .config import build_options, read_config
from .progress import Progress
from .sidecar import FramesWriter, read_frames, sidecar_path

# ------------------------------------------------------------------------------------------------
# camera


def read_camera_file(path: Path) -> CameraSpec:
    """``camera.txt``: one line ``fx fy cx cy width height`` (as written by ``densevo synth``),
    optionally followed by the five distortion coefficients ``k1 k2 p1 p2 k3``; ``#`` comments."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read camera file {path}: {exc}") from None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{path}:{number}"
        tokens = line.replace(",", " ").split()
        if len(tokens) not in (6, 11):
            raise InputError(
                f"{where}: expected 'fx fy cx cy width height [k1 k2 p1 p2 k3]', "
                f"got {len(tokens)} fields"
            )
        try:
            values = [float(t) for t in tokens]
        except ValueError:
            raise InputError(f"{where}: camera values must be numbers, got {line!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"{where}: camera values must be finite")
        w, h = values[4], values[5]
        if w != int(w) or h != int(h):
            raise InputError(f"{where}: width and height must be integers, got {w:g} {h:g}")
        distortion = tuple(values[6:]) if len(values) == 11 else None
        try:
            return CameraSpec(values[0], values[1], values[2], values[3], int(w), int(h),
                              distortion)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    raise InputError(f"{path}: no camera line 'fx fy cx cy width height'")


def _scaled(spec: CameraSpec, width: int, height: int) -> CameraSpec:
    """The camera of an image resized from ``spec``'s size to ``width x height``: focal lengths
    scale, and so does the principal point measured from the image corner (pixel centres at
    integer coordinates, hence the half-pixel shifts). Distortion acts on normalised
    coordinates and is unchanged."""
    sx, sy = width / spec.width, height / spec.height
    return CameraSpec(
        spec.fx * sx, spec.fy * sy, (spec.cx + 0.5) * sx - 0.5, (spec.cy + 0.5) * sy - 0.5,
        width, height, spec.distortion,
    )


def resolve_camera(
    sequence: TumSequence, camera_arg: Optional[str], image_size: Tuple[int, int]
) -> Tuple[CameraSpec, str, Optional[str]]:
    """The camera of a run: ``--camera``, else ``camera.txt`` in the folder, else the preset of
    the folder name. Returns ``(spec, description, warning or None)``.

    Numbers given with ``--camera`` are taken for the image size as it is; a preset (named or
    implied) is scaled to images of another size with the same aspect ratio; ``camera.txt`` must
    match the images.
    """
    width, height = image_size
    camera_file = sequence.root / "camera.txt"
    if camera_arg is not None:
        spec = parse_camera(camera_arg)
        preset = camera_arg.strip().lower()
        if preset not in CAMERA_PRESETS:
            spec = CameraSpec(spec.fx, spec.fy, spec.cx, spec.cy, width, height, spec.distortion)
            return spec, f"--camera {camera_arg}", None
        source = f"preset {preset} (--camera)"
    elif camera_file.is_file():
        spec = read_camera_file(camera_file)
        if (spec.width, spec.height) != (width, height):
            raise InputError(
                f"{camera_file} is for {spec.width}x{spec.height} images, but "
                f"{sequence.rgb_paths[0]} is {width}x{height}"
            )
        return spec, str(camera_file), None
    else:
        preset = sequence.camera_preset
        spec = CAMERA_PRESETS[preset]
        source = f"preset {preset} (from the folder name)"
    if (spec.width, spec.height) == (width, height):
        return spec, source, None
    if spec.width * height != spec.height * width:
        raise InputError(
            f"images are {width}x{height} but camera {source} is for "
            f"{spec.width}x{spec.height} (another aspect ratio); give --camera fx,fy,cx,cy"
        )
    warning = (
        f"images are {width}x{height}: camera {source} scaled from {spec.width}x{spec.height}"
    )
    return _scaled(spec, width, height), source + f" scaled to {width}x{height}", warning


def camera_list(spec: CameraSpec) -> List[Any]:
    return [spec.fx, spec.fy, spec.cx, spec.cy, spec.width, spec.height,
            None if spec.distortion is None else list(spec.distortion)]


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
# resume


def run_settings(sequence: TumSequence, camera: CameraSpec, options: OdometryOptions) -> Dict:
    """What must not change between an interrupted run and its resumption (JSON-ready).
    The thread count is left out: it does not change the estimate."""
    opts = options.to_dict()
    opts["align"].pop("threads", None)
    settings = {"sequence": str(sequence.root), "camera": camera_list(camera), "options": opts}
    return json.loads(json.dumps(settings))


def _differences(old: Any, new: Any, prefix: str = "") -> List[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out: List[str] = []
        for key in sorted(set(old) | set(new)):
            out += _differences(old.get(key), new.get(key), f"{prefix}{key}.")
        return out
    return [] if old == new else [f"{prefix[:-1]} ({old!r} -> {new!r})"]


def _read_trajectory_lenient(path: Path) -> dio.Trajectory:
    """The trajectory file without an unterminated last line (cut short by a crash)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read trajectory {path}: {exc}") from None
    if text.endswith("\n") or not text:
        return dio.read_trajectory(path, allow_empty=True)
    with tempfile.TemporaryDirectory(prefix="densevo_resume_") as tmp:
        copy = Path(tmp) / path.name
        copy.write_text(text[: text.rfind("\n") + 1], encoding="utf-8")
        return dio.read_trajectory(copy, allow_empty=True)


def load_resume_state(
    traj_path: Path, frames_path: Path, settings: Dict
) -> Tuple[List[FrameResult], Optional[str]]:
    """The results written by an earlier run, checked against its files and settings.
    Returns ``(history, note)``; an empty history means "start from the beginning"."""
    if not frames_path.exists():
        if traj_path.exists():
            raise InputError(
                f"cannot resume: {traj_path} has no frames file {frames_path} (it holds the "
                "exact poses needed to continue); run without --resume to start over"
            )
        return [], f"nothing to resume at {traj_path}; starting from the first frame"
    stored, history = read_frames(frames_path)
    diffs = _differences(stored, settings)
    if diffs:
        raise InputError(
            f"cannot resume: {frames_path} was written with other settings: "
            + "; ".join(diffs[:3]) + ("; ..." if len(diffs) > 3 else "")
        )
    if not history:
        return [], None
    if not traj_path.exists():
        raise InputError(f"cannot resume: trajectory {traj_path} not found")
    written = _read_trajectory_lenient(traj_path)
    n = len(history)
    if len(written) < n or any(
        abs(a - r.timestamp) > 1e-6 for a, r in zip(written.timestamps[:n], history)
    ):
        raise InputError(
            f"cannot resume: {traj_path} ({len(written)} poses) does not match {frames_path} "
            f"({n} frames)"
        )
    return history, None


def _open_outputs(
    traj_path: Path, frames_path: Path, settings: Dict, history: List[FrameResult]
) -> Tuple[TrajectoryWriter, FramesWriter]:
    """Writers for both files, holding ``history`` already. For a resume, the files are rebuilt
    from the exact history in temporary files that then replace the old ones, so the two files
    agree line for line and an interruption during the rewrite loses nothing."""
    if not history:
        return TrajectoryWriter(traj_path), FramesWriter(frames_path, settings)
    tmp_traj = traj_path.with_name(traj_path.name + ".resume.tmp")
    tmp_frames = frames_path.with_name(frames_path.name + ".resume.tmp")
    traj = TrajectoryWriter(tmp_traj)
    frames = FramesWriter(tmp_frames, settings)
    for r in history:
        traj.write(r.timestamp, r.T_world_cam)
        frames.write(r)
    # The open descriptors follow the renamed files, so appending goes on in place.
    os.replace(tmp_traj, traj_path)
    os.replace(tmp_frames, frames_path)
    traj.path, frames.path = traj_path, frames_path
    return traj, frames


# ------------------------------------------------------------------------------------------------
# the run


@dataclass
class RunOutcome:
    status: int
    summary: Dict[str, Any]
    evaluation: Optional[report.Evaluation]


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
) -> RunOutcome:
    """Track ``sequence`` into ``traj_path`` (and its frames sidecar), evaluate against the
    ground truth when there is one, write plots, print a report on stdout unless ``quiet``.
    Returns the exit status (0, or 128 + signal when interrupted) and the summary dict."""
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

    progress = Progress(total - start, label, stream=err)
    traj_writer, frames_writer = _open_outputs(traj_path, frames_path, settings, history)

    state = {"failed": 0, "next": start}

    def on_frame(r: FrameResult) -> None:
        traj_writer.write(r.timestamp, r.T_world_cam)
        frames_writer.write(r)
        state["failed"] += 0 if r.ok else 1
        state["next"] = r.index + 1
        progress.update(r.index + 1 - start, extra=f"{state['failed']} failed")

    def on_skip(index: int, message: str) -> None:
        state["next"] = index + 1
        progress.note(f"densevo: warning: skipping frame {index}: {message}")

    stop = StopSignals()
    interrupted_by_keyboard = False
    run = None
    try:
        with traj_writer, frames_writer, stop:
            try:
                run = run_sequence(
                    sequence, options, max_frames=max_frames, on_frame=on_frame, camera=camera,
                    resume=history or None, on_skip=on_skip, should_stop=stop,
                )
            except KeyboardInterrupt:
                interrupted_by_keyboard = True
    finally:
        progress.close()

    done_index = run.next_index if run is not None else state["next"]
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
        evaluation = report.evaluate(sequence.groundtruth, estimate)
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
        "fps": report.json_number(run.fps),
        "seconds": run.seconds,
        "median_ms_per_frame": report.json_number(run.median_ms),
        "has_groundtruth": sequence.groundtruth is not None,
    }
    if evaluation is not None:
        summary.update(report.metrics_dict(evaluation))
    else:
        summary.update(report.metrics_dict(report.Evaluation()))
    summary["plots"] = plots
    if not quiet:
        out = sys.stdout
        out.write(f"trajectory: {traj_path} ({len(results)} poses; per-frame data: "
                  f"{frames_path})\n")
        out.write(f"camera: {camera_source}; mode: {options.mode}"
                  f"{', with motion prior' if options.use_prior else ''}\n")
        if evaluation is not None:
            for line in report.metric_lines(evaluation):
                out.write(line + "\n")
        else:
            out.write("no groundtruth.txt: not evaluated\n")
        for p in plots:
            out.write(f"plot: {p}\n")
        out.flush()
    return RunOutcome(0, summary, evaluation)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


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
    p.add_argument("sequence", type=Path, help="TUM-layout folder (rgb.txt, depth.txt, ...)")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="trajectory file (default: ./<sequence name>.densevo.txt)")
    p.add_argument("--camera", default=None,
                   help="preset (fr1, fr2, fr3, ros) or fx,fy,cx,cy[,k1,k2,p1,p2,k3] "
                        "(default: camera.txt in the folder, else the folder name's preset)")
    p.add_argument("--depth-scale", type=_positive_float, default=None,
                   help="depth PNG units per metre (default 5000)")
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
    p.add_argument("--resume", action="store_true",
                   help="continue an interrupted run from its trajectory and frames file")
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
    sequence = dio.load_sequence(args.sequence)
    camera, camera_source, warning = resolve_camera(
        sequence, args.camera, _image_size(sequence.rgb_paths[0])
    )
    if warning:
        sys.stderr.write(f"densevo: warning: {warning}\n")
    traj_path = args.output if args.output is not None else (
        Path.cwd() / f"{sequence.root.name}.densevo.txt"
    )
    # --- slam ---
    if slam_mode:
        from .slam_cmd import run_slam_command

        return run_slam_command(args, sequence, camera, camera_source, options, slam_config,
                                traj_path, run_settings(sequence, camera, options))
    # --- end slam ---
    outcome = track_and_report(
        sequence, camera, camera_source, options, traj_path, max_frames=args.max_frames,
        resume=args.resume, plot=args.plot, quiet=args.json,
    )
    if outcome.status == 0 and args.json:
        report.print_json(outcome.summary)
    return outcome.status
