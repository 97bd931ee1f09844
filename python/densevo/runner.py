"""Running the odometry over a sequence: :func:`run_sequence` and :func:`record_sequence`.

:func:`run_sequence` runs an :class:`~densevo.odometry.Odometry` over a
:class:`densevo.io.TumSequence`, decoding images in a prefetching thread while the main thread
aligns (the alignment releases the GIL), and can continue an interrupted run from its results.
:func:`record_sequence` does the same while writing the trajectory and the per-frame resume file
(:mod:`densevo.io.resume`) as it goes.
"""

from __future__ import annotations

import time
import warnings
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Deque, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

from ._core import PinholeCamera, RgbdFrame
from .errors import InputError
from .io.camera_presets import CameraSpec
from .io.trajectory import Trajectory
from .io.tum import TumSequence
from .odometry import FrameResult, Odometry
from .options import OdometryOptions

__all__ = ["DEFAULT_PREFETCH", "FrameSkippedWarning", "SequenceRun", "check_prefetch",
           "record_sequence", "run_sequence"]

#: Frames read ahead by default. Reading ahead overlaps decoding the PNGs with the alignment
#: (which releases the GIL), so a run with one alignment thread keeps about 1.4 cores busy; with
#: 0 the frames are read in the calling thread and the run uses exactly the threads of its
#: alignment (what ``densevo batch`` does for a job that asks Ray for that many CPUs).
#: The results are the same for every value.
DEFAULT_PREFETCH = 2


def check_prefetch(prefetch: object) -> int:
    """``prefetch`` as an int, or :class:`InputError` unless it is an integer >= 0."""
    if isinstance(prefetch, bool) or not isinstance(prefetch, (int, np.integer)) or prefetch < 0:
        raise InputError(f"prefetch must be an integer >= 0, got {prefetch!r}")
    return int(prefetch)


class FrameSkippedWarning(UserWarning):
    """A frame of a sequence could not be read and was skipped."""


@dataclass
class SequenceRun:
    """Outcome of :func:`run_sequence`.

    Attributes:
        results: :class:`FrameResult` of every tracked frame, including a restored ``resume``
            history, in order.
        tracked: frames tracked in this call (without the restored ones).
        skipped: ``(index, message)`` of frames skipped in this call because they could not be
            read.
        total: number of frames in the range considered (``min(len(sequence), max_frames)``).
        next_index: the first frame index not processed (``total`` after a complete run).
        interrupted: stopped early by ``should_stop``.
        seconds: wall time of this call's frame loop.
        odometry: the :class:`Odometry` used (continue with it or inspect its counters).
    """

    results: List[FrameResult]
    tracked: int
    skipped: List[Tuple[int, str]]
    total: int
    next_index: int
    interrupted: bool
    seconds: float
    odometry: Odometry

    @property
    def failures(self) -> int:
        """Failed frames among :attr:`results`."""
        return sum(1 for r in self.results if not r.ok)

    @property
    def fps(self) -> float:
        """End-to-end frames per second of this call (reading, decoding and tracking)."""
        return self.tracked / self.seconds if self.seconds > 0 else float("nan")

    @property
    def median_ms(self) -> float:
        """Median alignment time (ms) over the aligned frames (not the first one, nor frames
        skipped for lack of depth)."""
        ms = [r.ms for r in self.results if r.status not in ("first", "no_depth")]
        return float(np.median(ms)) if ms else float("nan")

    @property
    def trajectory(self) -> Trajectory:
        """The estimated poses of :attr:`results` as a :class:`densevo.io.Trajectory`."""
        if not self.results:
            return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
        return Trajectory(
            np.array([r.timestamp for r in self.results]),
            np.stack([r.T_world_cam for r in self.results]),
        )


def load_frame(sequence: TumSequence, maker: Any, index: int) -> RgbdFrame:
    """Read frame ``index`` and build it with ``maker.make_frame`` (an :class:`Odometry` or a
    :class:`densevo.Slam`); any problem becomes an :class:`InputError` naming the frame."""
    rgb, depth = sequence.read_frame(index)
    try:
        return maker.make_frame(rgb, depth)
    except ValueError as exc:
        raise InputError(f"frame {index} ({sequence.rgb_paths[index]}): {exc}") from None


def run_sequence(
    sequence: TumSequence,
    options: Optional[OdometryOptions] = None,
    max_frames: Optional[int] = None,
    on_frame: Optional[Callable[[FrameResult], Any]] = None,
    prefetch: int = DEFAULT_PREFETCH,
    *,
    camera: Union[PinholeCamera, CameraSpec, None] = None,
    resume: Optional[Sequence[FrameResult]] = None,
    on_skip: Optional[Callable[[int, str], Any]] = None,
    should_stop: Optional[Callable[[], bool]] = None,
    initial_pose: Optional[np.ndarray] = None,
) -> SequenceRun:
    """Track the frames ``0 .. min(len(sequence), max_frames) - 1`` of a TUM sequence.

    Args:
        sequence: from :func:`densevo.io.load_sequence`.
        options: :class:`OdometryOptions` (default options when None).
        max_frames: only the first ``max_frames`` frames of the sequence.
        on_frame: called with each new :class:`FrameResult`, in order, from the calling thread.
        prefetch: frames read and built ahead in a background thread (0: read in the calling
            thread, so the run uses no thread besides the alignment's). Decoding PNGs then
            overlaps with the alignment, which releases the GIL; see :data:`DEFAULT_PREFETCH`.
        camera: intrinsics (default: ``sequence.camera``, the preset of the folder name).
        resume: results of an earlier run (same sequence, options and camera) to continue from:
            the odometry is restored (:meth:`Odometry.restore`) and tracking goes on after the
            last of them.
        on_skip: called with ``(index, message)`` for a frame that cannot be read; without it a
            :class:`FrameSkippedWarning` naming the frame is issued. Such frames are skipped and
            counted, except the first frame of a run (or the reference of a resumed one), which
            raises :class:`InputError`: an unreadable start usually means unusable data.
        should_stop: polled before each frame; when it returns true the run ends early
            (``interrupted``), e.g. on a signal.
        initial_pose: ``T_world_cam`` of the first frame (default identity).
    """
    prefetch = check_prefetch(prefetch)
    if max_frames is not None and (int(max_frames) != max_frames or max_frames < 1):
        raise InputError(f"max_frames must be a positive integer, got {max_frames!r}")
    total = len(sequence) if max_frames is None else min(len(sequence), int(max_frames))
    odometry = Odometry(
        sequence.camera if camera is None else camera, options, initial_pose=initial_pose
    )
    results: List[FrameResult] = []
    start = 0
    if resume:
        results = list(resume)
        pos = odometry.reference_position(results)
        ref_index = int(results[pos].index)
        if not 0 <= ref_index < len(sequence):
            raise InputError(
                f"cannot resume: frame index {ref_index} is outside the sequence "
                f"({len(sequence)} frames)"
            )
        lost = odometry.lost_position(results)
        lost_frame = None
        if lost is not None and 0 <= int(results[lost].index) < len(sequence):
            lost_frame = load_frame(sequence, odometry, int(results[lost].index))
        odometry.restore(results, load_frame(sequence, odometry, ref_index), lost_frame)
        start = int(results[-1].index) + 1

    indices = range(start, total)
    skipped: List[Tuple[int, str]] = []
    tracked = 0
    interrupted = False
    next_index = start

    def report_skip(index: int, message: str) -> None:
        skipped.append((index, message))
        if on_skip is not None:
            on_skip(index, message)
        else:
            warnings.warn(f"skipping frame {index}: {message}", FrameSkippedWarning, stacklevel=3)

    t0 = time.perf_counter()
    frames = prefetched_frames(sequence, odometry, indices, prefetch)
    try:
        for index, frame, error in frames:
            if should_stop is not None and should_stop():
                interrupted = True
                break
            if error is not None:
                if odometry.frames == 0:
                    raise error
                report_skip(index, str(error))
                next_index = index + 1
                continue
            result = odometry.track_frame(frame, float(sequence.timestamps[index]), index)
            results.append(result)
            tracked += 1
            next_index = index + 1
            if on_frame is not None:
                on_frame(result)
    finally:
        frames.close()
    seconds = time.perf_counter() - t0
    return SequenceRun(
        results=results, tracked=tracked, skipped=skipped, total=total, next_index=next_index,
        interrupted=interrupted, seconds=seconds, odometry=odometry,
    )


def prefetched_frames(sequence: TumSequence, maker: Any, indices: range, prefetch: int):
    """Yield ``(index, frame or None, InputError or None)`` in order, the frames built by
    :func:`load_frame` with ``maker``, up to ``prefetch`` of them being read ahead by one worker
    thread (0: read in the calling thread). Closing the generator cancels the frames not yet
    started and waits for the one being read."""
    if prefetch == 0:
        for index in indices:
            try:
                yield index, load_frame(sequence, maker, index), None
            except InputError as exc:
                yield index, None, exc
        return
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="densevo-prefetch")
    pending: Deque[Tuple[int, "Future[RgbdFrame]"]] = deque()
    source = iter(indices)

    def submit_next() -> None:
        index = next(source, None)
        if index is not None:
            pending.append((index, pool.submit(load_frame, sequence, maker, index)))

    try:
        for _ in range(prefetch):
            submit_next()
        while pending:
            index, future = pending.popleft()
            submit_next()
            try:
                frame = future.result()
            except InputError as exc:
                yield index, None, exc
            else:
                yield index, frame, None
    finally:
        for _, future in pending:
            future.cancel()
        pool.shutdown(wait=True)



def record_sequence(
    sequence: TumSequence,
    options: OdometryOptions,
    trajectory_path: Path,
    *,
    camera: Union[PinholeCamera, CameraSpec],
    settings: Dict[str, Any],
    history: Optional[List[FrameResult]] = None,
    max_frames: Optional[int] = None,
    on_frame: Optional[Callable[[FrameResult], Any]] = None,
    on_skip: Optional[Callable[[int, str], Any]] = None,
    should_stop: Optional[Callable[[], bool]] = None,
    prefetch: int = DEFAULT_PREFETCH,
) -> SequenceRun:
    """:func:`run_sequence` that writes the trajectory (TUM format) and the per-frame resume
    file (:func:`densevo.io.sidecar_path` beside it) as it goes; each line is flushed, so an
    interrupted run leaves valid files.

    ``settings`` (:func:`densevo.io.run_settings`) are recorded in the resume file; ``history``
    (from :func:`densevo.io.load_resume_state`) is the part of an earlier run to continue: both
    files are rewritten with it first. ``on_frame`` is called after each frame is written.
    ``prefetch`` is :func:`run_sequence`'s (it does not change the results).
    """
    from .io.resume import open_outputs, sidecar_path

    history = list(history or [])
    traj_writer, frames_writer = open_outputs(
        Path(trajectory_path), sidecar_path(Path(trajectory_path)), settings, history
    )

    def write(result: FrameResult) -> None:
        traj_writer.write(result.timestamp, result.T_world_cam)
        frames_writer.write(result)
        if on_frame is not None:
            on_frame(result)

    with traj_writer, frames_writer:
        return run_sequence(
            sequence, options, max_frames=max_frames, on_frame=write, camera=camera,
            resume=history or None, on_skip=on_skip, should_stop=should_stop,
            prefetch=prefetch,
        )
