"""``densevo.Slam``: keyframe-based dense visual SLAM on top of :func:`densevo.align`.

After Kerl, Sturm, Cremers, "Dense Visual SLAM for RGB-D Cameras", IROS 2013:

- Tracking: :class:`densevo.Odometry` in keyframe mode, which aligns every frame with the
  current keyframe and makes a new keyframe by distance, angle or the entropy ratio.
- Graph: every keyframe is a vertex; consecutive keyframes are linked by the alignment that
  made the new one (its ``T_cur_ref`` and covariance), loop closures add edges to earlier
  keyframes (:mod:`densevo.slam.loops`), several per keyframe.
- Back end: a background thread takes each new keyframe, searches and verifies its loop
  closures (the alignments release the GIL, so tracking goes on), and optimises the graph
  (:mod:`densevo.slam.optimizer`) in a child process (:mod:`densevo.slam.worker`; GTSAM holds
  the GIL for a whole solve); loop edges have a robust kernel. The thread and the process run
  at a lower priority (``SlamOptions.backend_nice``) than the tracker.
- :meth:`Slam.optimize` (the final optimisation) waits for the back end, searches loop closures
  once more for every keyframe from the optimised poses, and optimises again. Every frame's
  pose is then its keyframe's optimised pose composed with the frame's alignment against that
  keyframe, ``T_world_cam = T_world_kf @ inv(T_cur_kf)``, so the written trajectory is the
  optimised one.
"""

from __future__ import annotations

import math
import os
import sys
import threading
import time
from collections import deque
from dataclasses import dataclass, field, fields, replace
from typing import Any, Deque, Dict, List, Mapping, Optional, Set, Tuple, Union

import numpy as np

from .._closing import Closing
from .._core import PinholeCamera, RgbdFrame
from ..errors import InputError
from ..io import CameraSpec, Trajectory
from ..odometry import FrameResult, Odometry, differential_entropy
from ..options import OdometryOptions
from .graph import Edge, PoseGraph, orthonormalized, relative
from .loops import loop_candidates, verify_loop
from .optimizer import KERNELS, optimize_poses, require_gtsam
from .worker import OptimizerProcess, WorkerError

__all__ = ["Slam", "SlamOptions", "BackendStats"]


def _default_odometry() -> OdometryOptions:
    return OdometryOptions(mode="keyframe")


@dataclass
class SlamOptions:
    """Settings of :class:`Slam`.

    Attributes:
        odometry: the tracker's :class:`densevo.OdometryOptions`; its mode must be
            ``'keyframe'``.
        loop_max_distance: loop candidates lie within this distance (m) of the keyframe's
            current estimate.
        loop_max_angle_deg: ... and within this angle (degrees).
        loop_max_candidates: candidates aligned per keyframe (nearest first) in the final
            loop search of :meth:`Slam.optimize`.
        loop_live_candidates: candidates aligned per new keyframe while tracking goes on (at
            most ``loop_max_candidates``); fewer keep the back end from lagging on a busy
            machine, the final search aligns the others.
        loop_max_edges: loop edges kept per keyframe at most.
        loop_min_depth_agreement: verification: share of the candidate's points that land on
            the keyframe's measured depth (:func:`densevo.odometry.depth_agreement`).
        loop_min_entropy_ratio: verification: entropy of the loop edge over the entropy of
            the first frame tracked against the keyframe (IROS 2013, Sec. IV-B); 0 disables it.
        loop_kernel: robust kernel of loop edges: ``'cauchy'``, ``'huber'``, ``'dcs'`` or
            ``'none'``.
        loop_kernel_width: the kernel's width, in standard deviations of the edge (after
            ``covariance_scale``).
        covariance_scale: every edge covariance is multiplied by this in the optimisation. The
            alignment's covariance treats every pixel as an independent measurement, so it is
            much smaller than the actual error of an alignment (by a similar factor for all
            edges): the scale leaves plain least squares unchanged but puts the robust
            kernel's width in realistic units.
        loop_covariance_scale: loop edges' covariances are multiplied by this too. Loop
            alignments span wider baselines than the tracker's and their covariances are
            further from their actual errors: on TUM fr1/rpy the median whitened residual of
            loop edges after optimisation is 3.5 times that of odometry edges (12 in variance).
        failed_sd_translation, failed_sd_rotation_deg: the edge to a keyframe made from a
            failed frame holds the tracker's constant-velocity prediction; it gets these
            standard deviations (m, degrees per axis; not scaled by ``covariance_scale``)
            instead of "nothing known", so that the graph stays connected and a stretch
            without loop closures keeps its place (an edge of kind ``'prediction'``).
        loop_geometric_weight: ``AlignOptions.geometric_weight`` of the loop-closure
            alignments (the depth term helps over the wider baselines of loops; these run in
            the back end, off the tracking path). Not used when the odometry's alignment is
            the joint term (``AlignOptions.joint_depth``), which carries the depth itself.
        final_loop_search: :meth:`Slam.optimize` searches loop closures once more for every
            keyframe from the optimised poses before the final optimisation.
        background: run the back end in a thread while tracking goes on (else it runs at each
            new keyframe in the calling thread).
        backend_process: with ``background``, the back end's optimisations run in a separate
            process (:mod:`densevo.slam.worker`): GTSAM holds the GIL for a whole solve, which
            would stall tracking for as long. If the process cannot start or fails, the
            optimisation runs in the back-end thread (``BackendStats.process_failures``).
        backend_nice: niceness added to the back-end thread (Linux: per thread) and the
            optimiser process, so that on a busy machine the tracker gets the core first;
            0 leaves their priority alone.
        max_iterations: Levenberg-Marquardt iterations per optimisation.
    """

    odometry: OdometryOptions = field(default_factory=_default_odometry)
    loop_max_distance: float = 0.4
    loop_max_angle_deg: float = 30.0
    loop_max_candidates: int = 8
    loop_live_candidates: int = 2
    loop_max_edges: int = 6
    loop_min_depth_agreement: float = 0.8
    loop_min_entropy_ratio: float = 0.9
    loop_kernel: str = "cauchy"
    loop_kernel_width: float = 4.0
    covariance_scale: float = 400.0
    loop_covariance_scale: float = 10.0
    failed_sd_translation: float = 0.02
    failed_sd_rotation_deg: float = 2.0
    loop_geometric_weight: float = 0.1
    final_loop_search: bool = True
    background: bool = True
    backend_process: bool = True
    backend_nice: int = 10
    max_iterations: int = 100

    def validate(self) -> None:
        """Raise :class:`InputError` (a ``ValueError``) naming the first invalid field."""
        if not isinstance(self.odometry, OdometryOptions):
            raise InputError(
                f"odometry must be densevo.OdometryOptions, got {type(self.odometry).__name__}"
            )
        self.odometry.validate()
        if self.odometry.mode != "keyframe":
            raise InputError(
                f"SLAM tracks against keyframes: odometry.mode must be 'keyframe', got "
                f"{self.odometry.mode!r}"
            )
        for name, allow_zero in (("loop_max_distance", False), ("loop_max_angle_deg", False),
                                 ("loop_min_depth_agreement", True),
                                 ("loop_min_entropy_ratio", True), ("loop_kernel_width", False),
                                 ("covariance_scale", False), ("loop_covariance_scale", False),
                                 ("failed_sd_translation", False),
                                 ("failed_sd_rotation_deg", False),
                                 ("loop_geometric_weight", True)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise InputError(f"{name} must be a number, got {value!r}")
            value = float(value)
            if not math.isfinite(value) or value < 0 or (value == 0 and not allow_zero):
                raise InputError(
                    f"{name} must be a finite number {'>= 0' if allow_zero else '> 0'}, "
                    f"got {value!r}"
                )
        for name in ("loop_min_depth_agreement", "loop_min_entropy_ratio"):
            if float(getattr(self, name)) > 1.0:
                raise InputError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        for name, lo in (("loop_max_candidates", 0), ("loop_live_candidates", 0),
                         ("loop_max_edges", 0),
                         ("max_iterations", 1)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < lo:
                raise InputError(f"{name} must be an integer >= {lo}, got {value!r}")
        if self.loop_kernel not in KERNELS:
            raise InputError(f"loop_kernel must be one of {', '.join(KERNELS)}, got "
                             f"{self.loop_kernel!r}")
        if (isinstance(self.backend_nice, bool)
                or not isinstance(self.backend_nice, (int, np.integer))
                or not 0 <= self.backend_nice <= 19):
            raise InputError(f"backend_nice must be an integer in [0, 19], got "
                             f"{self.backend_nice!r}")
        for name in ("final_loop_search", "background", "backend_process"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InputError(f"{name} must be true or false, got {getattr(self, name)!r}")

    def copy(self) -> "SlamOptions":
        return replace(self, odometry=self.odometry.copy())

    @classmethod
    def field_names(cls) -> Tuple[str, ...]:
        return tuple(f.name for f in fields(cls) if f.name != "odometry")

    def to_dict(self) -> Dict[str, Any]:
        """Plain values: the SLAM fields and ``odometry`` as a nested dict."""
        out: Dict[str, Any] = {n: getattr(self, n) for n in self.field_names()}
        out["odometry"] = self.odometry.to_dict()
        return out

    @classmethod
    def from_dict(cls, values: Mapping[str, Any],
                  odometry: Optional[OdometryOptions] = None) -> "SlamOptions":
        """SLAM fields from ``values`` (unknown keys raise :class:`InputError`)."""
        names = cls.field_names()
        unknown = sorted(set(values) - set(names))
        if unknown:
            raise InputError(f"unknown SLAM option {unknown[0]!r} (known: {', '.join(names)})")
        options = cls(odometry=odometry if odometry is not None else _default_odometry(),
                      **dict(values))
        options.validate()
        return options


@dataclass
class BackendStats:
    """What the back end did.

    Attributes:
        optimizations: graph optimisations run.
        loop_checks: candidate alignments tried; loops: accepted loop edges.
        lag: keyframes waiting for the back end (queued and in work), sampled each time a
            keyframe is added: its maximum and mean.
        seconds: time spent in the back end (loop checks and optimisations).
        loop_seconds, optimize_seconds: the same split into loop checks and optimisations.
        final_loop_seconds, final_optimize_seconds: :meth:`Slam.optimize`'s loop search and
            optimisation.
        process_failures: optimisations the optimiser process failed (they ran in the
            back-end thread instead).
        rejected: outcome counts of the loop checks by reason (``'accepted'`` included).
    """

    optimizations: int = 0
    loop_checks: int = 0
    loops: int = 0
    lag_max: int = 0
    lag_sum: int = 0
    lag_samples: int = 0
    seconds: float = 0.0
    loop_seconds: float = 0.0
    optimize_seconds: float = 0.0
    final_loop_seconds: float = 0.0
    final_optimize_seconds: float = 0.0
    process_failures: int = 0
    rejected: Dict[str, int] = field(default_factory=dict)

    @property
    def lag_mean(self) -> float:
        return self.lag_sum / self.lag_samples if self.lag_samples else 0.0


class Slam(Closing):
    """Keyframe-based dense RGB-D SLAM (see the module docstring).

    ``Slam(camera, options=None, initial_pose=None)``; feed frames in time order with
    :meth:`track`, call :meth:`optimize` at the end, then read :meth:`trajectory`. Use it as a
    context manager (or call :meth:`close`) to stop the back-end thread.
    """

    def __init__(self, camera: Union[PinholeCamera, CameraSpec],
                 options: Optional[SlamOptions] = None,
                 initial_pose: Optional[np.ndarray] = None) -> None:
        require_gtsam()
        opts = SlamOptions() if options is None else options
        if not isinstance(opts, SlamOptions):
            raise InputError(f"options must be SlamOptions, got {type(opts).__name__}")
        opts.validate()
        self._options = opts.copy()
        self._odometry = Odometry(camera, self._options.odometry, initial_pose=initial_pose)
        self._align = self._options.odometry.effective_align()
        self._align.prior_information = np.zeros((6, 6))
        if not self._align.joint_depth:  # the joint term has its depth row already
            self._align.geometric_weight = float(self._options.loop_geometric_weight)
        o = self._options
        self._failed_covariance = np.diag([o.failed_sd_translation ** 2] * 3
                                          + [math.radians(o.failed_sd_rotation_deg) ** 2] * 3)
        #: The keyframe graph (shared with the back end).
        self.graph = PoseGraph()
        self._results: List[FrameResult] = []
        self._kf_of_index: Dict[int, int] = {}
        self._frames: Dict[int, RgbdFrame] = {}
        self._entropy: Dict[int, float] = {}
        self._tried: Set[Tuple[int, int]] = set()
        self._loops_of: Dict[int, int] = {}
        self.stats = BackendStats()
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._queue: Deque[int] = deque()
        self._busy = 0
        self._stop = False
        self._error: Optional[BaseException] = None
        self._thread: Optional[threading.Thread] = None
        self._worker: Optional[OptimizerProcess] = None
        if self._options.background and self._options.backend_process:
            try:
                self._worker = OptimizerProcess(nice=self._options.backend_nice)
            except OSError:
                self._worker = None
                self.stats.process_failures += 1
        if self._options.background:
            self._thread = threading.Thread(target=self._backend_loop, name="densevo-slam",
                                            daemon=True)
            self._thread.start()

    # -- properties ------------------------------------------------------------------------------

    @property
    def options(self) -> SlamOptions:
        return self._options.copy()

    @property
    def keyframes(self):
        """The keyframes (:class:`densevo.slam.Keyframe`, optimised poses), by id."""
        return self.graph.keyframes

    @property
    def odometry(self) -> Odometry:
        return self._odometry

    @property
    def frames(self) -> int:
        return len(self._results)

    @property
    def failures(self) -> int:
        return self._odometry.failures

    def make_frame(self, image: np.ndarray, depth: np.ndarray) -> RgbdFrame:
        return self._odometry.make_frame(image, depth)

    # -- tracking --------------------------------------------------------------------------------

    def track(self, image: np.ndarray, depth: np.ndarray, timestamp: float,
              index: Optional[int] = None) -> FrameResult:
        """Track the next frame given as arrays (see :class:`densevo.RgbdFrame`)."""
        return self.track_frame(self.make_frame(image, depth), timestamp, index)

    def track_frame(self, frame: RgbdFrame, timestamp: float,
                    index: Optional[int] = None) -> FrameResult:
        """Track the next frame. The returned pose is the live estimate: the frame's alignment
        composed with its keyframe's pose as optimised so far."""
        self._raise_backend_error()
        r = self._odometry.track_frame(frame, timestamp, index)
        if r.status == "first":
            T_world = r.T_world_cam
        else:
            if r.reference_index not in self._kf_of_index:
                self._adopt_lost_reference(r.reference_index)
            ref_kf = self._kf_of_index[r.reference_index]
            T_world = orthonormalized(self.graph.pose(ref_kf) @ _inverse(r.T_cur_ref))
            if r.ok and ref_kf not in self._entropy:
                h = differential_entropy(r.covariance)
                if math.isfinite(h):
                    self._entropy[ref_kf] = h
        out = replace(r, T_world_cam=T_world)
        self._results.append(out)
        if r.keyframe:
            kf = self.graph.add_keyframe(r.index, r.timestamp, T_world, T_odom_kf=r.T_world_cam)
            self._kf_of_index[r.index] = kf.id
            if r.status != "first":
                edge = (Edge(self._kf_of_index[r.reference_index], kf.id, r.T_cur_ref,
                             _regular(r.covariance), "odometry") if r.ok else
                        Edge(self._kf_of_index[r.reference_index], kf.id, r.T_cur_ref,
                             self._failed_covariance, "prediction"))
                self.graph.add_edge(edge)
            if r.status != "no_depth":  # failed keyframes too: a loop edge anchors them
                self._frames[kf.id] = frame
            self._submit(kf.id)
        return out

    def _adopt_lost_reference(self, index: int) -> None:
        """The odometry, lost since its last good frame, re-started from the newest failed
        frame (its pose only predicted: the first view of a new place after a jump). That frame
        becomes a keyframe, linked to its own reference by a prediction edge, so that a loop
        edge can anchor it later."""
        lost = next(x for x in reversed(self._results) if x.index == index)
        kf = self.graph.add_keyframe(lost.index, lost.timestamp, lost.T_world_cam,
                                     T_odom_kf=lost.T_world_cam)
        self._kf_of_index[lost.index] = kf.id
        self.graph.add_edge(Edge(self._kf_of_index[lost.reference_index], kf.id, lost.T_cur_ref,
                                 self._failed_covariance, "prediction"))
        frame = self._odometry.reference_frame
        if frame is not None:
            self._frames[kf.id] = frame
        self._submit(kf.id)

    # -- back end --------------------------------------------------------------------------------

    def _submit(self, kid: int) -> None:
        with self._wake:
            self._queue.append(kid)
            lag = len(self._queue) + self._busy
            self.stats.lag_max = max(self.stats.lag_max, lag)
            self.stats.lag_sum += lag
            self.stats.lag_samples += 1
            self._wake.notify_all()
        if self._thread is None:
            self._process_pending()

    def _take(self) -> List[int]:
        ids = list(self._queue)
        self._queue.clear()
        self._busy = len(ids)
        return ids

    def _backend_loop(self) -> None:
        _lower_thread_priority(self._options.backend_nice)
        while True:
            with self._wake:
                while not self._queue and not self._stop:
                    self._wake.wait()
                if self._stop:
                    return
                ids = self._take()
            try:
                self._work(ids)
            except BaseException as exc:  # handed to the tracking thread
                with self._wake:
                    self._error = exc
                    self._busy = 0
                    self._wake.notify_all()
                return
            with self._wake:
                self._busy = 0
                self._wake.notify_all()

    def _process_pending(self) -> None:
        with self._wake:
            ids = self._take()
        try:
            self._work(ids)
        finally:
            with self._wake:
                self._busy = 0

    def _work(self, ids: List[int]) -> None:
        t0 = time.perf_counter()
        for kid in ids:  # every one (any() over a generator would stop at the first loop)
            self._search_loops(kid, self._options.loop_live_candidates)
        t1 = time.perf_counter()
        if ids:
            self._optimize_graph(self._worker)
        t2 = time.perf_counter()
        self.stats.loop_seconds += t1 - t0
        self.stats.optimize_seconds += t2 - t1
        self.stats.seconds += t2 - t0

    def _search_loops(self, kid: int, limit: Optional[int] = None) -> bool:
        """Verify loop closures of keyframe ``kid`` (at most ``limit`` candidates, default
        ``loop_max_candidates``); True when an edge was added."""
        o = self._options
        limit = o.loop_max_candidates if limit is None else min(int(limit), o.loop_max_candidates)
        if kid not in self._frames or limit == 0 or o.loop_max_edges == 0:
            return False
        have = self._loops_of.get(kid, 0)
        if have >= o.loop_max_edges:
            return False
        poses = self.graph.poses()
        exclude = [c for c in poses if (c, kid) in self._tried or c not in self._frames]
        candidates = loop_candidates(poses, kid, o.loop_max_distance, o.loop_max_angle_deg,
                                     limit, exclude)
        added = False
        for cand in candidates:
            self._tried.add((cand, kid))
            entropies = [self._entropy[k] for k in (cand, kid) if k in self._entropy]
            check = verify_loop(
                self._frames[cand], self._frames[kid], relative(poses[cand], poses[kid]),
                self._align, min_depth_agreement=o.loop_min_depth_agreement,
                reference_entropy=float(np.mean(entropies)) if entropies else None,
                min_entropy_ratio=o.loop_min_entropy_ratio,
            )
            self.stats.loop_checks += 1
            self.stats.rejected[check.reason] = self.stats.rejected.get(check.reason, 0) + 1
            if check.accepted:
                self.graph.add_edge(Edge(cand, kid, check.T_cur_ref, _regular(check.covariance),
                                         "loop"))
                self.stats.loops += 1
                have += 1
                added = True
                self._loops_of[kid] = have
                if have >= o.loop_max_edges:
                    break
        return added

    def _optimize_graph(self, worker: Optional[OptimizerProcess] = None) -> None:
        snap = self.graph.snapshot()
        if len(snap.keyframes) < 2 or not snap.edges:
            return
        o = self._options
        kwargs = dict(covariance_scale=o.covariance_scale,
                      loop_covariance_scale=o.loop_covariance_scale, kernel=o.loop_kernel,
                      kernel_width=o.loop_kernel_width, max_iterations=o.max_iterations)
        result = None
        if worker is not None:
            try:
                result = worker.optimize(snap.keyframes, snap.edges, **kwargs)
            except WorkerError:
                self.stats.process_failures += 1
                worker.close()
        if result is None:
            result = optimize_poses(snap.keyframes, snap.edges, **kwargs)
        self.graph.set_poses(result.poses)
        self.stats.optimizations += 1

    def _raise_backend_error(self) -> None:
        if self._error is not None:
            raise RuntimeError("the SLAM back end failed") from self._error

    def wait(self) -> None:
        """Block until the back end has processed every keyframe added so far."""
        if self._thread is None:
            return
        with self._wake:
            while (self._queue or self._busy) and self._error is None:
                self._wake.wait(0.05)
        self._raise_backend_error()

    @property
    def pending(self) -> int:
        """Keyframes waiting for the back end (queued or in work)."""
        with self._wake:
            return len(self._queue) + self._busy

    def close(self) -> None:
        """Stop the back-end thread (after the keyframe it is working on)."""
        if self._thread is not None:
            with self._wake:
                self._stop = True
                self._wake.notify_all()
            self._thread.join()
            self._thread = None
        if self._worker is not None:
            self._worker.close()
            self._worker = None

    # -- final optimisation ----------------------------------------------------------------------

    def optimize(self, final: bool = True) -> None:
        """Wait for the back end, then (``final``, with ``final_loop_search``) search loop
        closures of every keyframe once more from the optimised poses, and optimise the graph."""
        self.wait()
        self.close()
        t0 = time.perf_counter()
        if final and self._options.final_loop_search:
            for kid in sorted(self._frames):
                self._search_loops(kid)
        t1 = time.perf_counter()
        self._optimize_graph()
        self.stats.final_loop_seconds += t1 - t0
        self.stats.final_optimize_seconds += time.perf_counter() - t1

    def add_loop_edge(self, ref: int, cur: int, T_cur_ref: np.ndarray,
                      covariance: np.ndarray) -> None:
        """Add a loop edge by hand (e.g. from another place recognition); it gets the robust
        kernel like every loop edge."""
        self.graph.add_edge(Edge(int(ref), int(cur), T_cur_ref, covariance, "loop"))

    # -- output ----------------------------------------------------------------------------------

    def results(self) -> List[FrameResult]:
        """Every frame's result with ``T_world_cam`` from the current keyframe poses: a keyframe
        takes its own optimised pose, any other frame its keyframe's composed with its
        alignment against it."""
        poses = self.graph.poses()
        out = []
        for r in self._results:
            if r.index in self._kf_of_index:
                T = poses[self._kf_of_index[r.index]]
            else:
                T = poses[self._kf_of_index[r.reference_index]] @ _inverse(r.T_cur_ref)
            out.append(replace(r, T_world_cam=T))
        return out

    def trajectory(self) -> Trajectory:
        """The poses of :meth:`results` as a :class:`densevo.io.Trajectory`."""
        res = self.results()
        if not res:
            return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
        return Trajectory(np.array([r.timestamp for r in res]),
                          np.stack([r.T_world_cam for r in res]))


def _lower_thread_priority(nice: int) -> None:
    """Add ``nice`` to the calling thread's niceness (Linux: a thread's niceness is its own,
    set through its thread id; elsewhere nothing is done)."""
    if nice <= 0 or not sys.platform.startswith("linux"):
        return
    try:
        tid = threading.get_native_id()
        os.setpriority(os.PRIO_PROCESS, tid, min(19, os.getpriority(os.PRIO_PROCESS, tid) + nice))
    except (OSError, AttributeError):
        pass


def _regular(covariance: np.ndarray) -> np.ndarray:
    """A positive definite copy of an alignment covariance (zero ones -- the first frame, or
    identical images -- get a tiny diagonal)."""
    C = 0.5 * (np.asarray(covariance, dtype=np.float64) + np.asarray(covariance).T)
    scale = max(float(np.max(np.abs(np.diag(C)))), 1e-20)
    w = np.linalg.eigvalsh(C)
    if w[0] <= 1e-12 * scale:
        C = C + np.eye(6) * (1e-12 * scale + 1e-24)
    return C


def _inverse(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out
