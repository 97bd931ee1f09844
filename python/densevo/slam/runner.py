"""Running :class:`densevo.Slam` over a TUM RGB-D sequence."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable, List, Optional, Tuple, Union

import numpy as np

from .._core import PinholeCamera
from ..errors import InputError
from ..io import CameraSpec, Trajectory, TumSequence
from ..odometry import FrameResult
from ..runner import prefetched_frames
from .system import Slam, SlamOptions

__all__ = ["SlamRun", "run_slam"]


@dataclass
class SlamRun:
    """Outcome of :func:`run_slam`.

    Attributes:
        slam: the :class:`Slam` (its graph, keyframes and back-end statistics).
        results: every tracked frame with its optimised pose (after :meth:`Slam.optimize`).
        tracked: frames tracked; skipped: ``(index, message)`` of unreadable frames.
        total: frames in the range; next_index: first frame index not processed.
        interrupted: stopped early by ``should_stop`` (the graph is still optimised).
        seconds: wall time of the frame loop; optimize_seconds: of the final optimisation.
        track_ms: wall time (ms) of each :meth:`Slam.track_frame` call, in the order of
            ``results``: what the caller waits for per frame, with the back end running
            alongside (reading the next frame runs ahead in another thread, not counted).
    """

    slam: Slam
    results: List[FrameResult]
    tracked: int
    skipped: List[Tuple[int, str]]
    total: int
    next_index: int
    interrupted: bool
    seconds: float
    optimize_seconds: float
    track_ms: List[float] = field(default_factory=list)

    @property
    def failures(self) -> int:
        return sum(1 for r in self.results if not r.ok)

    @property
    def median_ms(self) -> float:
        """Median tracking time (ms) per aligned frame: the wall time of the whole
        :meth:`Slam.track_frame` call (``track_ms``)."""
        ms = [t for r, t in zip(self.results, self.track_ms)
              if r.status not in ("first", "no_depth")]
        return float(np.median(ms)) if ms else float("nan")

    @property
    def median_align_ms(self) -> float:
        """Median time (ms) of the alignment alone per aligned frame (``FrameResult.ms``)."""
        ms = [r.ms for r in self.results if r.status not in ("first", "no_depth")]
        return float(np.median(ms)) if ms else float("nan")

    @property
    def fps(self) -> float:
        return self.tracked / self.seconds if self.seconds > 0 else float("nan")

    @property
    def trajectory(self) -> Trajectory:
        if not self.results:
            return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
        return Trajectory(np.array([r.timestamp for r in self.results]),
                          np.stack([r.T_world_cam for r in self.results]))


def run_slam(
    sequence: TumSequence,
    options: Optional[SlamOptions] = None,
    max_frames: Optional[int] = None,
    on_frame: Optional[Callable[[FrameResult], Any]] = None,
    *,
    camera: Union[PinholeCamera, CameraSpec, None] = None,
    on_skip: Optional[Callable[[int, str], Any]] = None,
    should_stop: Optional[Callable[[], bool]] = None,
    prefetch: int = 2,
    realtime: bool = False,
) -> SlamRun:
    """Track frames ``0 .. min(len(sequence), max_frames) - 1`` with :class:`Slam`, then run
    the final optimisation (also when ``should_stop`` ended the loop early, so that what was
    tracked is optimised). ``realtime``: hand each frame to the tracker no earlier than its
    timestamp after the first frame's (as a camera delivers them), so the back end gets the
    time the tracker would wait for the next frame; else frames are tracked as fast as they
    can be read. Frames that cannot be read are skipped (``on_skip``), except the
    first, which raises :class:`InputError`. Images are decoded one thread ahead."""
    if max_frames is not None and (int(max_frames) != max_frames or max_frames < 1):
        raise InputError(f"max_frames must be a positive integer, got {max_frames!r}")
    total = len(sequence) if max_frames is None else min(len(sequence), int(max_frames))
    slam = Slam(sequence.camera if camera is None else camera, options)
    skipped: List[Tuple[int, str]] = []
    tracked = 0
    track_ms: List[float] = []
    ts0: Optional[float] = None
    wall0 = 0.0
    next_index = 0
    interrupted = False
    t0 = time.perf_counter()
    frames = prefetched_frames(sequence, slam, range(total), max(1, int(prefetch)))
    try:
        for index, frame, error in frames:
            if should_stop is not None and should_stop():
                interrupted = True
                break
            if error is not None:
                if slam.frames == 0:
                    raise error
                skipped.append((index, str(error)))
                if on_skip is not None:
                    on_skip(index, str(error))
                next_index = index + 1
                continue
            if realtime:
                ts = float(sequence.timestamps[index])
                if ts0 is None:
                    ts0, wall0 = ts, time.perf_counter()
                delay = (ts - ts0) - (time.perf_counter() - wall0)
                if delay > 0:
                    time.sleep(delay)
            t_track = time.perf_counter()
            result = slam.track_frame(frame, float(sequence.timestamps[index]), index)
            track_ms.append(1000.0 * (time.perf_counter() - t_track))
            tracked += 1
            next_index = index + 1
            if on_frame is not None:
                on_frame(result)
        seconds = time.perf_counter() - t0
    except KeyboardInterrupt:
        # A second signal (or Ctrl-C without a handler): stop here, but still optimise what
        # was tracked so that the caller can write it.
        interrupted = True
        seconds = time.perf_counter() - t0
    except BaseException:
        slam.close()
        raise
    finally:
        frames.close()
    t1 = time.perf_counter()
    slam.optimize(final=not interrupted)
    return SlamRun(slam, slam.results(), tracked, skipped, total, next_index, interrupted,
                   seconds, time.perf_counter() - t1, track_ms)
