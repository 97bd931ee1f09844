"""One batch job: the ``densevo run`` code path applied to one :class:`JobSpec`.

This module is the only place where the batch touches the run machinery: it builds the options
as ``densevo run --config`` does (:func:`densevo.options.build_options`), opens the input with
the same dataloaders and resolves camera and depth scale as ``run`` does
(:func:`densevo.cli.inputs.open_input`: TUM, ICL-NUIM, 7-Scenes folders, ROS bags, RealSense
recordings) and calls the same :func:`densevo.cli.run.track_and_report` (which calls
:func:`densevo.runner.run_sequence`), so a job's trajectory is byte for byte the one of
``densevo run SEQUENCE --config <folder>/options.json`` (with ``--camera``, ``--max-frames``,
``--dataloader`` and the topic flags as in ``job.json``).

A job decodes its frames in its own thread unless its spec sets ``prefetch`` (then its task
asks Ray for one CPU more, :attr:`JobSpec.cpus`): a job uses the CPUs it declares. Reading
ahead does not change the results.

Jobs of one input can run one after the other in one task (:func:`run_jobs_in_turn`): the first
keeps the frames it decodes in a :class:`FrameCache` and the others read them from there, so a
sweep decodes each image once (decoding a 640x480 TUM frame costs more CPU than tracking it).
The cached arrays are the decoded ones, read-only, so the results are those of separate runs.

Folder of a job::

    options.json            every option of the run, as a ``densevo run --config`` file
    job.json                the sequence and its dataloader, the plan's configuration, the
                            camera, max_frames, the input flags, the prefetch
    trajectory.txt          TUM trajectory, written as the run goes
    trajectory.txt.frames.csv   per-frame CSV (status, iterations, time, covariance, pose)
    metrics.json            ATE, RPE, fps, failed and skipped frames (the ``run --json`` object)
    job.log                 what the run printed on stderr
    done.json               written last, atomically: the job is finished (see :func:`finished`)

A job with a trajectory and frames file but no ``done.json`` was interrupted; running it again
continues it with ``densevo run --resume``'s machinery, or starts it over when that refuses
(other settings, damaged files). A finished job whose ``done.json`` was written with other
settings (the plan changed) starts over. A job never raises: every failure is a
:class:`JobResult` with status ``failed`` and a one-line error.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
import time
import traceback
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Optional

from ..cli import inputs
from ..cli.run import _image_size as image_size, track_and_report
from ..errors import DensevoError, InputError
from ..io.camera_file import camera_list, resolve_camera
from ..io.resume import sidecar_path
from ..options import OdometryOptions, build_options
from .plan import JobSpec

__all__ = ["DONE", "FrameCache", "JobResult", "METRICS", "OPTIONS", "TRAJECTORY", "finished",
           "one_line", "run_job", "run_jobs_in_turn"]

TRAJECTORY = "trajectory.txt"
OPTIONS = "options.json"
JOB = "job.json"
METRICS = "metrics.json"
DONE = "done.json"
LOG = "job.log"

#: Statuses of a job: tracked now, continued from an interrupted run, finished by an earlier
#: batch (not run again), failed, or stopped part-way (by a signal or a cancelled task).
STATUSES = ("ok", "resumed", "cached", "failed", "interrupted")


@dataclass
class JobResult:
    """What a job reports back (small and JSON-ready: it travels through Ray's object store)."""

    sequence: str
    sequence_name: str
    config_name: str
    folder: str
    status: str
    error: str = ""
    metrics: Dict[str, Any] = field(default_factory=dict)
    #: Wall time of the job, and the CPU time (user + system) of its process meanwhile: about
    #: ``seconds`` for a one-thread job without prefetch.
    seconds: float = 0.0
    cpu_seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.status in ("ok", "resumed", "cached")

    def to_dict(self) -> Dict[str, Any]:
        return asdict(self)


def one_line(exc: BaseException) -> str:
    """An exception as one line, as the command line reports errors."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, (DensevoError, ValueError, OSError)):
        return text
    return f"unexpected {type(exc).__name__}: {text}"


def _result(spec: JobSpec, status: str, **kwargs: Any) -> JobResult:
    return JobResult(sequence=spec.sequence, sequence_name=spec.sequence_name,
                     config_name=spec.config_name, folder=spec.folder, status=status, **kwargs)


def _write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` to a temporary file beside ``path``, flush it to disk, then rename it over
    ``path``: a reader sees the old file or the whole new one, never a part."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        json.dump(obj, f, indent=1, sort_keys=True, allow_nan=False)
        f.write("\n")
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def finished(spec: JobSpec) -> Optional[JobResult]:
    """The result of a job that an earlier batch finished with the same settings
    (``done.json`` holds the spec's :meth:`~JobSpec.key`), with status ``cached``; else None."""
    done = Path(spec.folder) / DONE
    try:
        record = json.loads(done.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("key") != spec.key():
        return None
    if not (Path(spec.folder) / TRAJECTORY).is_file():
        return None
    return _result(spec, "cached", metrics=dict(record.get("metrics") or {}))


def _config_for_run(options_dict: Dict[str, Any]) -> Dict[str, Any]:
    """The resolved options as a ``densevo run --config`` mapping. The alignment's own
    ``prior_information`` is left out: the odometry's field of that name is the one a config
    sets (it is replaced by the odometry's prior in every alignment)."""
    config = json.loads(json.dumps(options_dict))
    config.get("align", {}).pop("prior_information", None)
    return config


def _rows(frames_path: Path) -> int:
    """Rows of a frames file (0 when it cannot be read: the resume then reports why)."""
    try:
        with open(frames_path, encoding="utf-8") as f:
            return max(0, sum(1 for line in f if line.strip()) - 2)
    except (OSError, UnicodeDecodeError):
        return 0


def _input_args(spec: JobSpec) -> argparse.Namespace:
    """The input flags of the ``densevo run`` command line a job stands for (the depth scale of
    a plan is in the job's configuration, as in a ``--config`` file)."""
    return argparse.Namespace(
        sequence=Path(spec.sequence), dataloader=spec.dataloader, camera=spec.camera,
        rgb_topic=spec.rgb_topic, depth_topic=spec.depth_topic,
        camera_info_topic=spec.camera_info_topic, depth_scale=None,
    )


class FrameCache:
    """Decoded frames of the inputs of a task, kept for the jobs that read them after the first.

    :meth:`attach` makes a sequence's ``read_frame`` answer from the cache where it can; frames
    read while ``keep`` is set are stored, as long as they fit in ``budget_bytes`` (a frame that
    does not fit is decoded again by the next job). Arrays are stored and handed out
    read-only, so no job can change what another one reads.
    """

    def __init__(self, budget_bytes: int) -> None:
        self.budget_bytes = max(0, int(budget_bytes))
        self.bytes = 0
        self.hits = 0
        self.misses = 0
        self._frames: Dict[Any, Any] = {}

    def attach(self, sequence: Any, input_key: str, keep: bool) -> None:
        read = sequence.read_frame

        def read_frame(index: int):
            key = (input_key, int(index))
            frame = self._frames.get(key)
            if frame is not None:
                self.hits += 1
                return frame
            self.misses += 1
            rgb, depth = read(index)
            rgb.setflags(write=False)
            depth.setflags(write=False)
            size = rgb.nbytes + depth.nbytes
            if keep and self.bytes + size <= self.budget_bytes:
                self._frames[key] = (rgb, depth)
                self.bytes += size
            return rgb, depth

        sequence.read_frame = read_frame

    def drop(self, input_key: str) -> None:
        """Forget the frames of one input (its last job has run)."""
        for key in [k for k in self._frames if k[0] == input_key]:
            rgb, depth = self._frames.pop(key)
            self.bytes -= rgb.nbytes + depth.nbytes


def _track(spec: JobSpec, folder: Path, may_resume: bool,
           cache: Optional[FrameCache] = None, keep: bool = False) -> JobResult:
    options = build_options(spec.config, source=f"configuration {spec.config_name}")
    # The input is opened as densevo run opens it: the same loaders, camera and depth scale.
    opened = inputs.open_input(
        _input_args(spec), options,
        depth_scale_given=inputs.config_sets_depth_scale(spec.config),
        tum_camera=resolve_camera, image_size=image_size,
    )
    if cache is not None:
        cache.attach(opened.sequence, spec.input_key(), keep)
    try:
        return _track_opened(spec, folder, may_resume, opened, options)
    finally:
        inputs.close_input(opened)


def _track_opened(spec: JobSpec, folder: Path, may_resume: bool, opened: inputs.OpenedInput,
                  options: OdometryOptions) -> JobResult:
    sequence, camera, camera_source = opened.sequence, opened.camera, opened.camera_source
    for warning in opened.warnings:
        print(f"densevo: warning: {warning}", file=sys.stderr)
    traj_path = folder / TRAJECTORY
    frames_path = sidecar_path(traj_path)
    _write_json_atomic(folder / OPTIONS, _config_for_run(options.to_dict()))
    _write_json_atomic(folder / JOB, {
        "sequence": spec.sequence, "dataloader": opened.loader,
        "configuration": spec.config_name, "config": spec.config,
        "camera": camera_list(camera), "camera_source": camera_source,
        "camera_argument": spec.camera, "max_frames": spec.max_frames,
        "input_flags": spec.input_flags(), "prefetch": spec.prefetch,
    })

    resume = may_resume and frames_path.is_file()
    if resume and spec.max_frames is not None and _rows(frames_path) > spec.max_frames:
        print(f"densevo: {frames_path} holds more than {spec.max_frames} frames; starting over",
              file=sys.stderr)
        resume = False
    outcome = None
    if resume:
        try:
            outcome = track_and_report(
                sequence, camera, camera_source, options, traj_path,
                max_frames=spec.max_frames, resume=True, quiet=True, prefetch=spec.prefetch,
            )
        except InputError as exc:
            if not str(exc).startswith("cannot resume"):
                raise
            print(f"densevo: {exc}; starting over", file=sys.stderr)
            resume = False
    if outcome is None:
        outcome = track_and_report(
            sequence, camera, camera_source, options, traj_path,
            max_frames=spec.max_frames, resume=False, quiet=True, prefetch=spec.prefetch,
        )
    if outcome.status != 0:
        return _result(spec, "interrupted",
                       error=f"interrupted after {outcome.summary.get('frames', 0)} frames")
    metrics = dict(outcome.summary)
    metrics["dataloader"] = opened.loader
    _write_json_atomic(folder / METRICS, metrics)
    _write_json_atomic(folder / DONE, {"key": spec.key(), "metrics": metrics,
                                       "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z")})
    return _result(spec, "resumed" if resume and metrics.get("resumed_from") else "ok",
                   metrics=metrics)


def run_job(spec: JobSpec, cache: Optional[FrameCache] = None,
            keep: bool = False) -> Dict[str, Any]:
    """Run one job into ``spec.folder``; returns :meth:`JobResult.to_dict` (never raises for a
    bad input or a failing run: that is a ``failed`` result with the one-line error, also
    written at the end of the job's log). With a ``cache``, frames are read through it and,
    with ``keep``, stored for later jobs of the same input (:class:`FrameCache`)."""
    t0, cpu0 = time.perf_counter(), time.process_time()
    folder = Path(spec.folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        # A job finished with other settings (changed plan) starts over; only an interrupted
        # one (files without done.json) is resumed.
        may_resume = not (folder / DONE).exists()
        (folder / DONE).unlink(missing_ok=True)
        log = open(folder / LOG, "a", encoding="utf-8")
    except OSError as exc:
        result = _result(spec, "failed", error=f"cannot write job folder {folder}: {one_line(exc)}")
        return result.to_dict()
    with log, contextlib.redirect_stderr(log):
        try:
            result = _track(spec, folder, may_resume, cache, keep)
        except Exception as exc:  # noqa: BLE001 - isolated: reported, the other jobs go on
            result = _result(spec, "failed", error=one_line(exc))
            if not isinstance(exc, (DensevoError, ValueError, OSError)):
                traceback.print_exc(file=log)
            log.write(f"densevo: error: {result.error}\n")
        except KeyboardInterrupt:
            result = _result(spec, "interrupted", error="interrupted")
    result.seconds = time.perf_counter() - t0
    result.cpu_seconds = time.process_time() - cpu0
    return result.to_dict()


def run_jobs_in_turn(specs: List[JobSpec], frame_cache_bytes: int) -> List[Dict[str, Any]]:
    """Run ``specs`` one after the other in this process (one task of the batch): the results
    in order, as :func:`run_job` returns them. Jobs of the same input share its decoded frames
    through one :class:`FrameCache` of ``frame_cache_bytes``. Jobs already finished (a task
    run again after its worker was lost) are not run again; after an interrupted job the
    others are reported interrupted without running."""
    cache = FrameCache(frame_cache_bytes)
    later: Dict[str, int] = {}
    for spec in specs:
        later[spec.input_key()] = later.get(spec.input_key(), 0) + 1
    out: List[Dict[str, Any]] = []
    stopped = False
    for spec in specs:
        key = spec.input_key()
        later[key] -= 1
        cached = finished(spec)
        if stopped:
            out.append(_result(spec, "interrupted", error="interrupted").to_dict())
        elif cached is not None:
            out.append(cached.to_dict())
        else:
            result = run_job(spec, cache, keep=later[key] > 0)
            out.append(result)
            stopped = result["status"] == "interrupted"
        if later[key] == 0:
            cache.drop(key)
    return out
