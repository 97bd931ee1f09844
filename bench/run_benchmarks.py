#!/usr/bin/env python3
"""Side-by-side benchmark of densevo and its peers (OpenCV, Open3D) on RGB-D sequences.

    python bench/run_benchmarks.py [--quick] [--sequences ...] [--methods ...] [--work DIR]

Every (method, sequence, thread count) runs in its own subprocess, so thread settings do not
leak and the peak memory (``ru_maxrss``) is that of one method. A subprocess first checks the
adapter's pose convention on a rendered pair of known motion (``peers.self_check``) and refuses
to run when it fails. It then tracks the sequence frame to frame: per frame it times the
preparation (decoded arrays -> the method's frame object) and the alignment call with
``time.perf_counter``; image decoding is not timed. The chained trajectory is evaluated
against the ground truth (ATE RMSE, RPE over 1 s and per frame, ``densevo.eval``).

Multi-thread jobs (densevo and OpenCV RGB by default) time the first ``--timing-frames``
frames. The thread-scaling target is measured on densevo_photo_l0 by an interleaved job: one
process tracks those frames with 1 and with 2 threads at once, frame by frame, over
``--scaling-passes`` passes, so that both thread counts are timed at the same moments
(``_run_interleaved``). For comparison, a 1-thread job over the same frames also runs alone
just before the 2-thread job, that pair ``--scaling-repeats`` times, alternating (a single
pair of 30-frame jobs lasts about a second, less than the machine's load swings). A memory
run (its own process) tracks a 1000-frame ping-pong stream with
``densevo.odometry.run_sequence`` and samples VmRSS every 50 frames.

Results go to ``<work>/results.json``; the report (``docs/benchmarks.md``) and the plot
(``docs/benchmarks.png``) are generated from it by ``bench/report.py``. See bench/README.md.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

BENCH_DIR = Path(__file__).resolve().parent
REPO = BENCH_DIR.parent
# Workers import densevo from a snapshot of python/densevo taken when the run starts (see
# snapshot_densevo); the parent and --report-only use the repository's python/ folder.
PYTHON_DIR = Path(os.environ.get("DENSEVO_BENCH_PYTHON", str(REPO / "python")))
for _p in (str(PYTHON_DIR), str(BENCH_DIR)):
    if _p in sys.path:
        sys.path.remove(_p)
    sys.path.insert(0, _p)

import peers  # noqa: E402
import report  # noqa: E402
import sequences  # noqa: E402

DEFAULT_WORK = Path("/tmp/densevo-bench")

#: Methods timed with more than one thread unless --multithread-methods says otherwise: every
#: method (each row of the report gives its 1- and 2-thread times, the peers measured the same
#: way as densevo). A shorter run can restrict this to the methods of the speed targets with
#: `--multithread-methods` and the names below.
TARGET_MULTITHREAD_METHODS: Tuple[str, ...] = tuple(
    m for m in peers.ALL_METHODS if peers.METHOD_INFO[m][0] == "densevo") + ("opencv_rgb",)

#: Methods whose multi-thread jobs get a 1-thread job over the same frames, run alone just
#: before them, for the thread-scaling target of the report.
SCALING_BASELINE_METHODS: Tuple[str, ...] = ("densevo_photo_l0",)

#: Methods whose 1-thread jobs run alone rather than beside another job: the rows that the
#: report's speed targets (a), (b) and (e) divide. Beside another job a row shares the cores (with
#: the host's other work), the caches and the memory bandwidth with whichever job runs next to
#: it: OpenCV RGB on synth_dynamic once took 111.7 ms per frame of wall time for 60.2 ms of CPU.
ALONE_METHODS: Tuple[str, ...] = tuple(dict.fromkeys(
    report.TARGET_L0[:2] + report.TARGET_L1[:2] + report.TARGET_DEFAULT[:2]
    + report.TARGET_DEFAULT_L1[:2] + ("densevo_photo_l0_threshold", "densevo_photo_l1_threshold")))

#: Frames of the rendered sequence the memory run replays (stored once as raw arrays, 1.5 MB
#: each at 640x480): 30 frames ping-pong 1000 steps with a reversal every 29 frames.
MEMORY_SOURCE_FRAMES = 30

#: Rough CPU cost per frame of each family relative to densevo, used only to start the longest
#: 1-thread jobs first when no earlier results.json gives their duration (from a full run on
#: the development machine: Open3D legacy about 0.5 s per frame, the others 10-100 ms).
_RELATIVE_COST = {"densevo": 1.0, "OpenCV": 2.0, "Open3D tensor": 3.0, "Open3D legacy": 20.0}


# --------------------------------------------------------------------------------------------
# Worker (one method, one sequence, one thread count; runs in its own process)
# --------------------------------------------------------------------------------------------


def _maxrss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def _vm_hwm_mb() -> Optional[float]:
    """Peak resident set of this process image (VmHWM), in MiB.

    Linux carries the parent's resident size at fork over into the child's ``ru_maxrss``
    across ``exec``, so ``ru_maxrss`` of a small worker started by a large parent shows the
    parent's size; VmHWM belongs to the exec'ed image alone.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return None


def _checked_method(spec: dict, threads: int, result: dict) -> tuple:
    """``(adapter, message)``: a new adapter of ``spec['method']`` set to ``threads`` threads,
    after another instance has passed the pose-convention check on the check pair
    (``peers.self_check``); the adapter is None when the check failed. Stores the method's
    versions in ``result``."""
    checker = peers.create(spec["method"])
    checker.set_threads(threads)
    result["versions"] = checker.versions()
    passed, message = peers.self_check(checker, peers.load_check_pair(spec["check_pair"]))
    del checker
    if not passed:
        return None, message
    method = peers.create(spec["method"])
    method.set_threads(threads)
    return method, message


def _job_input(spec: dict) -> tuple:
    """``(sequence, frames to track, io.CameraSpec, depth scale)`` of a job: the first
    ``spec['max_frames']`` frames (all when None) of its sequence."""
    from densevo import io

    seq_info = sequences.BenchSequence.from_json(spec["sequence"])
    seq = io.load_sequence(seq_info.folder)
    n = len(seq) if spec.get("max_frames") is None else min(len(seq), int(spec["max_frames"]))
    fx, fy, cx, cy, w, h = seq_info.camera
    camera = io.CameraSpec(fx, fy, cx, cy, int(w), int(h), distortion=seq_info.distortion)
    return seq, n, camera, float(seq_info.depth_scale)


def _timed(fn, *args):
    """``(fn(*args), wall ms, process CPU ms)``: ``time.perf_counter`` and
    ``time.process_time`` around the call (CPU time of all the process's threads)."""
    c0, t0 = time.process_time(), time.perf_counter()
    value = fn(*args)
    t1, c1 = time.perf_counter(), time.process_time()
    return value, 1000.0 * (t1 - t0), 1000.0 * (c1 - c0)


def _chained(T_world: np.ndarray, T_cur_ref: np.ndarray, ok: bool) -> tuple:
    """``(T_world of the current frame, the motion used)`` after one frame-to-frame alignment.
    A failed alignment contributes no motion (the method itself says its estimate is unusable);
    it is counted in the failures column."""
    step = np.asarray(T_cur_ref) if ok else np.eye(4)
    return T_world @ np.linalg.inv(step), step


def run_worker(spec_path: str) -> int:
    """Run one job described by the JSON file ``spec_path``; writes ``spec['output']``."""
    spec = json.loads(Path(spec_path).read_text())
    out_path = Path(spec["output"])
    result: Dict = {"method": spec["method"], "sequence": spec["sequence"]["name"],
                    "threads": spec["threads"], "status": "error"}

    def write():
        tmp = out_path.with_suffix(".partial")
        tmp.write_text(json.dumps(result))
        os.replace(tmp, out_path)

    try:
        if spec.get("interleave"):
            _run_interleaved(spec, result)
            write()
            return 0
        threads = int(spec["threads"])
        method, result["self_check"] = _checked_method(spec, threads, result)
        if method is None:
            result["status"] = "self_check_failed"
            write()
            return 0
        sequential = hasattr(method, "track")
        seq, n, camera, scale = _job_input(spec)
        constant_velocity = spec.get("motion_model") == "constant"
        result["hwm_before_mb"] = _vm_hwm_mb()

        stamps, poses, prep_ms, align_ms, oks, statuses = [], [], [], [], [], []
        prep_cpu_ms, align_cpu_ms = [], []
        T_world = np.eye(4)
        velocity = np.eye(4)
        prev = None
        clock = time.perf_counter
        t_start = clock()
        for i in range(n):
            rgb, depth = seq.read_frame(i)
            frame, ms, cpu_ms = _timed(method.prepare, rgb, depth, camera, scale)
            prep_ms.append(ms)
            prep_cpu_ms.append(cpu_ms)
            aligned = False
            if sequential:
                (T_world, ok), ms, cpu_ms = _timed(method.track, frame, float(seq.timestamps[i]))
                aligned = i > 0
            elif prev is not None:
                (T_cur_ref, ok), ms, cpu_ms = _timed(
                    method.align, prev, frame, velocity if constant_velocity else np.eye(4))
                T_world, velocity = _chained(T_world, T_cur_ref, ok)
                aligned = True
            if aligned:
                align_ms.append(ms)
                align_cpu_ms.append(cpu_ms)
                oks.append(bool(ok))
                statuses.append(method.last_status)
            stamps.append(float(seq.timestamps[i]))
            poses.append(np.asarray(T_world, dtype=np.float64).ravel().tolist())
            prev = frame
        if hasattr(method, "finish"):  # densevo_slam: the evaluated poses are the optimised ones
            final, result["backend"] = method.finish()
            poses = [np.asarray(T, dtype=np.float64).ravel().tolist() for T in final]
        result.update({
            "status": "ok", "frames": n, "wall_seconds": clock() - t_start,
            "stamps": stamps, "poses": poses, "prep_ms": prep_ms, "align_ms": align_ms,
            "prep_cpu_ms": prep_cpu_ms, "align_cpu_ms": align_cpu_ms,
            "ok": oks, "align_status": statuses, "hwm_mb": _vm_hwm_mb(),
            "ru_maxrss_self_mb": _maxrss_mb(),
            "supports_initial": bool(getattr(method, "supports_initial", True)),
        })
    except Exception as exc:  # reported in the results, the benchmark goes on with other jobs
        import traceback

        result["status"] = "error"
        result["message"] = f"{type(exc).__name__}: {exc}"
        result["traceback"] = traceback.format_exc()[-4000:]
    write()
    return 0


def _run_interleaved(spec: dict, result: dict) -> None:
    """The thread-scaling measurement: one method with each thread count of
    ``spec['interleave']``, frame by frame in one process.

    Each pass decodes the first ``max_frames`` frames of the sequence (untimed), then tracks
    them with every thread count at once: for each frame, each count in turn copies the decoded
    arrays into a buffer of its own (untimed; so that every call starts, as after a decode, with
    input its calling thread has just written), prepares the frame and aligns it to its own
    previous frame. The counts' per-frame times are thus sampled within milliseconds of each
    other, and a change in the machine's load between them hits all counts alike (separate jobs
    run seconds apart see different loads). The order of the counts within a frame is fixed in
    a pass and reversed from one pass to the next; between two calls of a count only the other
    counts' calls run, well within the pool's spin time, as frames of a 30 Hz stream come. Per
    count: the per-frame preparation and alignment times (wall and process CPU) pooled over the
    ``spec['passes']`` passes, and the chained poses of the last pass, to check that the thread
    count does not change the result. Fills ``result``; errors propagate to
    :func:`run_worker`, which records them.
    """
    counts = [int(t) for t in spec["interleave"]]
    methods = {}
    messages = []
    for t in counts:
        method, message = _checked_method(spec, t, result)
        messages.append(f"{t} thr: {message}")
        result["self_check"] = "; ".join(messages)
        if method is None:
            result["status"] = "self_check_failed"
            return
        methods[t] = method
    seq, n, camera, scale = _job_input(spec)
    timing = {t: {"prep_ms": [], "align_ms": [], "prep_cpu_ms": [], "align_cpu_ms": [],
                  "failures": 0} for t in counts}
    passes = max(1, int(spec.get("passes", 1)))
    last_poses: Dict[int, list] = {}
    buffers: Dict[tuple, tuple] = {}
    for p in range(passes):
        decoded = [seq.read_frame(i) for i in range(n)]
        order = counts if p % 2 == 0 else counts[::-1]
        prev: Dict[int, object] = {}
        T_world = {t: np.eye(4) for t in counts}
        poses: Dict[int, list] = {t: [] for t in counts}
        for i in range(n):
            rgb, depth = decoded[i]
            for t in order:
                # Two buffers per count, used in turn: a frame may keep its input, and the
                # previous frame is still the reference.
                key = (t, i % 2)
                if key not in buffers or buffers[key][0].shape != rgb.shape:
                    buffers[key] = (np.empty_like(rgb), np.empty_like(depth))
                rgb_t, depth_t = buffers[key]
                np.copyto(rgb_t, rgb)
                np.copyto(depth_t, depth)
                method, rec = methods[t], timing[t]
                frame, prep, prep_cpu = _timed(method.prepare, rgb_t, depth_t, camera, scale)
                if t in prev:
                    (T_cur_ref, ok), ms, cpu_ms = _timed(method.align, prev[t], frame, np.eye(4))
                    rec["prep_ms"].append(prep)
                    rec["prep_cpu_ms"].append(prep_cpu)
                    rec["align_ms"].append(ms)
                    rec["align_cpu_ms"].append(cpu_ms)
                    rec["failures"] += 0 if ok else 1
                    T_world[t], _ = _chained(T_world[t], T_cur_ref, ok)
                poses[t].append(np.asarray(T_world[t], dtype=np.float64).ravel().tolist())
                prev[t] = frame
        last_poses = poses
    ref = np.asarray(last_poses[counts[0]])
    result.update({
        "status": "ok", "frames": n, "passes": passes, "interleave": counts,
        "per_threads": {str(t): timing[t] for t in counts},
        "max_pose_difference": {str(t): float(np.max(np.abs(np.asarray(last_poses[t]) - ref)))
                                for t in counts[1:]},
        "hwm_mb": _vm_hwm_mb(),
    })


def _vm_rss_mb() -> Optional[float]:
    """Current resident set of this process (VmRSS), in MiB."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, ValueError, IndexError):
        pass
    return None


def _result_bytes(result) -> int:
    """Approximate size of one FrameResult: the object and its fields (arrays included)."""
    fields = getattr(result, "__dataclass_fields__", {})
    return int(sys.getsizeof(result) + sum(sys.getsizeof(getattr(result, k)) for k in fields))


def run_memory_worker(spec_path: str) -> int:
    """Track a long ping-pong stream with ``densevo.odometry.run_sequence`` and sample VmRSS.

    The stream (``spec['frames']`` steps, :class:`sequences.PingPongSequence`) replays the
    first ``spec['source_frames']`` frames of a rendered sequence forwards and backwards,
    reading every frame from disk (:class:`sequences.RawFrames`), so the run does what a long
    live run does (read, build the frame, track in a prefetching loop, keep the per-frame
    results) without rendering a long sequence. Default :class:`OdometryOptions` with one
    thread. The resident size is sampled before the first frame and after every
    ``spec['every']`` frames.
    """
    spec = json.loads(Path(spec_path).read_text())
    out_path = Path(spec["output"])
    result: Dict = {"status": "error", "sequence": spec["sequence"]["name"],
                    "frames": int(spec["frames"]), "every": int(spec["every"])}
    try:
        import densevo
        from densevo.odometry import OdometryOptions, run_sequence

        seq_info = sequences.BenchSequence.from_json(spec["sequence"])
        source = sequences.raw_frames(Path(seq_info.folder), Path(spec["cache"]),
                                      int(spec["source_frames"]))
        stream = sequences.PingPongSequence(source, int(spec["frames"]))
        fx, fy, cx, cy, w, h = seq_info.camera
        camera = densevo.PinholeCamera(
            fx, fy, cx, cy, int(w), int(h),
            distortion=None if seq_info.distortion is None else list(seq_info.distortion))
        options = OdometryOptions(align=densevo.AlignOptions(threads=1),
                                  depth_scale=float(seq_info.depth_scale))
        every = int(spec["every"])
        samples = [[0, _vm_rss_mb()]]

        def on_frame(r) -> None:
            done = int(r.index) + 1
            if done % every == 0:
                samples.append([done, _vm_rss_mb()])

        t0 = time.perf_counter()
        c0 = time.process_time()
        run = run_sequence(stream, options, camera=camera, on_frame=on_frame)
        result.update({
            "status": "ok", "source_frames": len(source), "width": int(w), "height": int(h),
            "tracked": run.tracked, "failures": run.failures, "median_align_ms": run.median_ms,
            "seconds": time.perf_counter() - t0, "cpu_seconds": time.process_time() - c0,
            "rss_samples_mb": samples, "hwm_mb": _vm_hwm_mb(),
            # run_sequence keeps every FrameResult; their size is part of the growth.
            "result_bytes_per_frame": _result_bytes(run.results[-1]) if run.results else None,
            "versions": {"densevo": getattr(densevo, "__version__", "unknown")},
        })
    except Exception as exc:  # reported, the benchmark goes on
        import traceback

        result["message"] = f"{type(exc).__name__}: {exc}"
        result["traceback"] = traceback.format_exc()[-4000:]
    tmp = out_path.with_suffix(".partial")
    tmp.write_text(json.dumps(result))
    os.replace(tmp, out_path)
    return 0


# --------------------------------------------------------------------------------------------
# Orchestration
# --------------------------------------------------------------------------------------------


def snapshot_densevo(work: Path) -> dict:
    """Copy python/densevo (with its compiled extension) into ``work`` for the workers.

    The extension is rebuilt and copied over in place while people work; a worker that has
    the file mapped would then crash, and runs of one benchmark would mix builds. The snapshot
    keeps one build for the whole run; its SHA-256 goes into results.json.
    """
    import hashlib
    import shutil

    global PYTHON_DIR
    source = REPO / "python" / "densevo"
    target_root = work / "densevo_snapshot"
    staging = work / "densevo_snapshot.partial"
    if staging.exists():
        shutil.rmtree(staging)
    shutil.copytree(source, staging / "densevo", ignore=shutil.ignore_patterns("__pycache__"))
    if target_root.exists():
        shutil.rmtree(target_root)
    os.replace(staging, target_root)
    PYTHON_DIR = target_root
    info = {"source": str(source), "snapshot": str(target_root)}
    for so in sorted((target_root / "densevo").glob("_core*.so")):
        info["extension"] = so.name
        info["extension_sha256"] = hashlib.sha256(so.read_bytes()).hexdigest()
        info["extension_mtime_utc"] = datetime.fromtimestamp(
            (source / so.name).stat().st_mtime, timezone.utc).isoformat(timespec="seconds")
    return info


def _worker_env(threads: int) -> Dict[str, str]:
    env = dict(os.environ)
    env["DENSEVO_BENCH_PYTHON"] = str(PYTHON_DIR)
    # OpenMP pools (densevo, Open3D) are sized at first use from OMP_NUM_THREADS; BLAS pools
    # are held at one thread so that numpy in the loop does not compete with the method.
    env["OMP_NUM_THREADS"] = str(threads)
    env["OPENBLAS_NUM_THREADS"] = "1"
    env["MKL_NUM_THREADS"] = "1"
    env["PYTHONPATH"] = os.pathsep.join(
        [str(PYTHON_DIR), str(BENCH_DIR)] + ([env["PYTHONPATH"]] if env.get("PYTHONPATH") else []))
    return env


class Job:
    """A running worker subprocess."""

    def __init__(self, spec: dict, spec_path: Path, log_path: Path, threads: int) -> None:
        self.spec = spec
        self.spec_path = spec_path
        self.started = time.perf_counter()
        self._log = open(log_path, "w")
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--worker", str(spec_path)],
            env=_worker_env(threads), stdout=self._log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL)
        self.rusage = None
        self.returncode = None

    def poll(self) -> bool:
        """Reap the process if it has ended (os.wait4 gives its own rusage)."""
        if self.returncode is not None:
            return True
        pid, status, rusage = os.wait4(self.proc.pid, os.WNOHANG)
        if pid == 0:
            return False
        self.returncode = os.waitstatus_to_exitcode(status)
        self.proc.returncode = self.returncode
        self.rusage = rusage
        self._log.close()
        return True

    def kill(self) -> None:
        self.proc.kill()
        while not self.poll():
            time.sleep(0.05)


def _metrics(job_result: dict, groundtruth) -> dict:
    """ATE / RPE / timing / failure summary of one finished job."""
    from densevo import eval as dv_eval
    from densevo.io import Trajectory

    out: dict = {}
    prep = np.asarray(job_result["prep_ms"], dtype=np.float64)
    align = np.asarray(job_result["align_ms"], dtype=np.float64)
    if align.size:
        # Per-frame cost of a frame that is prepared and then aligned (frames 1..N-1).
        per_frame = prep[1:1 + align.size] + align
        out["ms_total_median"] = float(np.median(per_frame))
        out["ms_prep_median"] = float(np.median(prep[1:1 + align.size]))
        out["ms_align_median"] = float(np.median(align))
        out["ms_total_mean"] = float(np.mean(per_frame))
        out["ms_total_p90"] = float(np.percentile(per_frame, 90))
        cpu_prep = np.asarray(job_result.get("prep_cpu_ms", []), dtype=np.float64)
        cpu_align = np.asarray(job_result.get("align_cpu_ms", []), dtype=np.float64)
        if cpu_align.size == align.size and cpu_prep.size == prep.size:
            # CPU time of the process over the same intervals (all its threads): with one
            # thread it does not grow when other processes compete for the cores.
            out["cpu_ms_total_median"] = float(np.median(cpu_prep[1:1 + align.size] + cpu_align))
    oks = job_result["ok"]
    out["failures"] = int(sum(1 for ok in oks if not ok))
    out["pairs"] = len(oks)
    if groundtruth is None or len(job_result["stamps"]) < 3:
        return out
    est = Trajectory(np.asarray(job_result["stamps"]),
                     np.asarray(job_result["poses"], dtype=np.float64).reshape(-1, 4, 4))
    try:
        a = dv_eval.ate(groundtruth, est)
        out["ate_rmse_m"] = float(a.rmse)
        out["ate_max_m"] = float(a.max)
    except Exception as exc:
        out["ate_error"] = str(exc)
    # RPE over 1 s (as drift per second) and between consecutive frames: (delta, unit), the
    # key of its error, and (key, attribute of the RPE result) of each RMSE kept.
    rpes = (((1.0, "seconds"), "rpe_1s_error", ("rpe_1s_trans_m_per_s", "translation_drift"),
             ("rpe_1s_rot_deg_per_s", "rotation_drift")),
            ((1, "frames"), "rpe_frame_error", ("rpe_frame_trans_m", "translation"),
             ("rpe_frame_rot_deg", "rotation")))
    for (delta, unit), error_key, *values in rpes:
        try:
            r = dv_eval.rpe(groundtruth, est, delta=delta, delta_unit=unit)
            for key, attribute in values:
                out[key] = float(getattr(r, attribute).rmse)
        except Exception as exc:
            out[error_key] = str(exc)
    return out


def longest_first(specs: List[dict], previous: Optional[dict]) -> List[dict]:
    """``specs`` sorted by expected duration, longest first.

    With several jobs at a time, starting the long ones first keeps a single long job from
    running alone at the end while the other cores idle. The duration comes from an earlier
    results.json of the same work folder (seconds of the same job) where it has one, else from
    the frame count times :data:`_RELATIVE_COST`, scaled to seconds by the earlier results too
    when possible.
    """
    known: Dict[tuple, float] = {}
    per_unit: List[float] = []
    for r in (previous or {}).get("results", []):
        if r.get("status") != "ok" or not r.get("process_seconds"):
            continue
        key = (r["method"], r["sequence"], r["threads"], r.get("frames"))
        known[key] = float(r["process_seconds"])
        fam = peers.METHOD_INFO.get(r["method"], ("densevo",))[0]
        if r.get("frames"):
            per_unit.append(r["process_seconds"] / (r["frames"] * _RELATIVE_COST.get(fam, 1.0)))
    scale = float(np.median(per_unit)) if per_unit else 0.05

    def expected(spec: dict) -> float:
        frames = spec["sequence"]["frames"]
        if spec.get("max_frames"):
            frames = min(frames, int(spec["max_frames"]))
        key = (spec["method"], spec["sequence"]["name"], spec["threads"], frames)
        if key in known:
            return known[key]
        fam = peers.METHOD_INFO.get(spec["method"], ("densevo",))[0]
        return scale * frames * _RELATIVE_COST.get(fam, 1.0)

    return sorted(specs, key=expected, reverse=True)


def run_jobs(specs: List[dict], work: Path, parallel: int, timeout: float, log) -> List[dict]:
    """Run worker jobs (at most ``parallel`` at once), return their result dicts in order."""
    jobs_dir = work / "jobs"
    jobs_dir.mkdir(parents=True, exist_ok=True)
    pending = list(enumerate(specs))
    running: List[tuple] = []
    results: List[Optional[dict]] = [None] * len(specs)
    aborted: Dict[str, str] = {}  # method -> reason (self-check failed)
    while pending or running:
        while pending and len(running) < parallel:
            k, spec = pending.pop(0)
            if spec["method"] in aborted:
                results[k] = {"method": spec["method"], "sequence": spec["sequence"]["name"],
                              "threads": spec["threads"], "status": "self_check_failed",
                              "self_check": aborted[spec["method"]]}
                continue
            tag = (f"{spec['method']}__{spec['sequence']['name']}__t{spec['threads']}"
                   + ("__alone" if spec.get("baseline") else "")
                   + ("__interleaved" if spec.get("interleave") else "")
                   + (f"__r{spec['repeat']}" if spec.get("repeat") else ""))
            spec["output"] = str(jobs_dir / f"{tag}.json")
            spec_path = jobs_dir / f"{tag}.spec.json"
            spec_path.write_text(json.dumps(spec))
            out = Path(spec["output"])
            if out.exists():
                out.unlink()
            running.append((k, Job(spec, spec_path, jobs_dir / f"{tag}.log", spec["threads"]), tag))
        time.sleep(0.05)
        for item in list(running):
            k, job, tag = item
            if not job.poll():
                if time.perf_counter() - job.started > timeout:
                    job.kill()
                    results[k] = {"method": job.spec["method"],
                                  "sequence": job.spec["sequence"]["name"],
                                  "threads": job.spec["threads"], "status": "timeout",
                                  "message": f"killed after {timeout:.0f} s"}
                    running.remove(item)
                    log(f"  {tag}: TIMEOUT")
                continue
            running.remove(item)
            out = Path(job.spec["output"])
            if out.exists():
                res = json.loads(out.read_text())
            else:
                res = {"method": job.spec["method"], "sequence": job.spec["sequence"]["name"],
                       "threads": job.spec["threads"], "status": "crashed",
                       "message": f"exit code {job.returncode}, see {out.with_suffix('.log')}"}
            res["exit_code"] = job.returncode
            res["ru_maxrss_mb"] = job.rusage.ru_maxrss / 1024.0 if job.rusage else None
            res["peak_mb"] = res.get("hwm_mb") or res["ru_maxrss_mb"]
            res["process_seconds"] = time.perf_counter() - job.started
            if res["status"] == "self_check_failed":
                aborted[job.spec["method"]] = res.get("self_check", "")
                log(f"  {tag}: SELF-CHECK FAILED, method aborted: {res.get('self_check')}")
            elif res["status"] != "ok":
                log(f"  {tag}: {res['status']}: {res.get('message', '')}")
            elif "per_threads" in res:
                meds = {t: np.median(np.asarray(v["prep_ms"]) + np.asarray(v["align_ms"]))
                        for t, v in res["per_threads"].items()}
                log(f"  {tag}: {res['frames']} frames x {res['passes']} passes, "
                    + ", ".join(f"{t} thr {m:.1f} ms/frame" for t, m in meds.items())
                    + f", {res['process_seconds']:.0f} s")
            else:
                med = np.median(np.asarray(res["prep_ms"][1:]) + np.asarray(res["align_ms"])) \
                    if res["align_ms"] else float("nan")
                log(f"  {tag}: {res['frames']} frames, {med:.1f} ms/frame, "
                    f"{sum(1 for o in res['ok'] if not o)} failures, "
                    f"peak {res['peak_mb']:.0f} MB, {res['process_seconds']:.0f} s")
            results[k] = res
    return results  # type: ignore[return-value]


def run_memory(seq: sequences.BenchSequence, work: Path, frames: int, every: int,
               timeout: float) -> dict:
    """Run :func:`run_memory_worker` in its own process (one thread) and return its result."""
    jobs_dir = work / "jobs"
    jobs_dir.mkdir(parents=True, exist_ok=True)
    out = jobs_dir / "memory.json"
    spec = {"sequence": seq.to_json(), "frames": int(frames), "every": int(every),
            "output": str(out), "source_frames": MEMORY_SOURCE_FRAMES,
            "cache": str(work / "memory_frames" / seq.name)}
    spec_path = jobs_dir / "memory.spec.json"
    spec_path.write_text(json.dumps(spec))
    if out.exists():
        out.unlink()
    t0 = time.perf_counter()
    with open(jobs_dir / "memory.log", "w") as log_file:
        try:
            p = subprocess.run(
                [sys.executable, str(Path(__file__).resolve()), "--memory-worker", str(spec_path)],
                env=_worker_env(1), stdout=log_file, stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL, timeout=timeout)
        except subprocess.TimeoutExpired:
            return {"status": "timeout", "sequence": seq.name, "frames": frames,
                    "message": f"killed after {timeout:.0f} s"}
    if out.exists():
        res = json.loads(out.read_text())
    else:
        res = {"status": "crashed", "sequence": seq.name, "frames": frames,
               "message": f"exit code {p.returncode}, see {jobs_dir / 'memory.log'}"}
    res["process_seconds"] = time.perf_counter() - t0
    return res


def memory_sequence(seqs: List[sequences.BenchSequence], work: Path, frames: int,
                    log) -> sequences.BenchSequence:
    """The rendered sequence the memory run replays: ``synth_slow`` of this run, else another
    synthetic sequence of this run, else ``synth_slow`` rendered (or reused) with at most 30
    frames, which is enough for a ping-pong stream."""
    synthetic = [s for s in seqs if s.name in sequences.SYNTHETIC]
    for s in synthetic:
        if s.name == "synth_slow":
            return s
    if synthetic:
        return synthetic[0]
    return sequences.prepare_sequences(["synth_slow"], work, min(frames, 30), jobs=1, log=log)[0]


def run_cli(seq: sequences.BenchSequence, work: Path, template: str, max_frames: Optional[int],
            timeout: float) -> dict:
    """End-to-end ``densevo run`` on one sequence: frames per second of the whole command."""
    probe = subprocess.run([sys.executable, "-c", "from densevo.cli import main"],
                           env=_worker_env(1), capture_output=True, text=True)
    if probe.returncode != 0:
        return {"status": "skipped",
                "message": "densevo.cli is not available: "
                           + (probe.stderr.strip().splitlines() or ["import failed"])[-1]}
    out_dir = work / "cli"
    out_dir.mkdir(parents=True, exist_ok=True)
    traj = out_dir / f"{seq.name}.txt"
    args = [a.format(sequence=seq.folder, output=str(traj), frames=max_frames or seq.frames)
            for a in shlex.split(template)]
    cmd = [sys.executable, "-c", "import sys; from densevo.cli import main; sys.exit(main())",
           *args]
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, env=_worker_env(1), capture_output=True, text=True,
                           timeout=timeout, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired:
        return {"status": "timeout", "command": "densevo " + " ".join(args)}
    sec = time.perf_counter() - t0
    res = {"command": "densevo " + " ".join(args), "seconds": sec, "exit_code": p.returncode}
    if p.returncode != 0:
        res["status"] = "failed"
        res["message"] = (p.stderr.strip() or p.stdout.strip())[-600:]
        return res
    frames = max_frames or seq.frames
    if traj.is_file():
        frames = sum(1 for line in traj.read_text().splitlines()
                     if line.strip() and not line.startswith("#"))
    res.update({"status": "ok", "frames": frames, "fps": frames / sec})
    return res


def machine_info() -> dict:
    """CPU model, core count and memory from /proc; load average at the time of the call."""
    info = {"platform": platform.platform(), "python": platform.python_version(),
            "cores": os.cpu_count()}
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                info["cpu"] = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                info["memory_gib"] = int(line.split()[1]) / 1024.0 ** 2
                break
    except OSError:
        pass
    return info


def _load() -> List[float]:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return []


def _update_conflicts(old: dict, new_sequences: List[dict]) -> List[str]:
    """Sequences whose frame count here differs from the stored results (``--update`` refuses
    them: the merged tables would mix rows of two sequence lengths)."""
    old_frames = {s["name"]: s["frames"] for s in old.get("sequences", [])}
    return [f"{s['name']} has {s['frames']} frames here but {old_frames[s['name']]} in the "
            f"stored results" for s in new_sequences
            if s["name"] in old_frames and old_frames[s["name"]] != s["frames"]]


def _merge(old: dict, new: dict, run_info: dict) -> dict:
    """``old`` results with the rows (and CLI entries, memory run) of ``new`` replacing theirs."""
    conflicts = _update_conflicts(old, new["sequences"])
    if conflicts:
        raise SystemExit("--update: " + "; ".join(conflicts) + "; use the same --frames")
    runs = old.get("runs") or [{k: old.get(k) for k in ("started_utc", "load_average_start",
                                                        "load_average_end", "arguments",
                                                        "densevo_build")}]
    for r in old["results"]:
        r.setdefault("run", 0)
    keys = {(r["method"], r["sequence"], r["threads"]) for r in new["results"]}
    merged = dict(old)
    merged["results"] = [r for r in old["results"]
                         if (r["method"], r["sequence"], r["threads"]) not in keys] + new["results"]
    names = [s["name"] for s in old["sequences"]]
    merged["sequences"] = old["sequences"] + [s for s in new["sequences"] if s["name"] not in names]
    merged["skipped_methods"] = {**old.get("skipped_methods", {}), **new["skipped_methods"]}
    merged["cli"] = dict(old.get("cli") or {})
    for name in ("scaling_baselines", "scaling_repeats", "scaling_interleaved"):
        # A sequence's pairs are replaced as a whole: a new run's pairs do not mix with old ones.
        new_keys = {(r["method"], r["sequence"]) for r in new.get(name, [])}
        merged[name] = [dict(r, run=r.get("run", 0)) for r in old.get(name, [])
                        if (r["method"], r["sequence"]) not in new_keys] + list(new.get(name, []))
    if new.get("memory") is not None:
        merged["memory"] = new["memory"]
    elif old.get("memory") is not None:
        merged["memory"] = dict(old["memory"], run=old["memory"].get("run", 0))
    merged["runs"] = runs + [run_info]
    return merged


def parse_args(argv=None) -> argparse.Namespace:
    p = argparse.ArgumentParser(
        description="Benchmark densevo against OpenCV and Open3D RGB-D odometry.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--quick", action="store_true",
                   help="fast check: 30-frame synthetic sequences, 1 thread only")
    p.add_argument("--sequences", nargs="+", default=sequences.default_sequences(),
                   choices=list(sequences.ALL_SEQUENCES), metavar="SEQ",
                   help=f"sequences to run, from {list(sequences.ALL_SEQUENCES)}; fr1_rpy needs "
                        "$DENSEVO_FR1_RPY (its folder) or $DENSEVO_DATA (the folder holding "
                        "rgbd_dataset_freiburg1_rpy) and is in the default when it is found")
    p.add_argument("--methods", nargs="+", default=list(peers.ALL_METHODS),
                   choices=list(peers.ALL_METHODS), metavar="METHOD",
                   help=f"methods to run, from {list(peers.ALL_METHODS)}")
    p.add_argument("--work", type=Path, default=DEFAULT_WORK,
                   help="folder for cached sequences, job files and results.json")
    p.add_argument("--frames", type=int, default=None,
                   help="frames of each synthetic sequence (default 300, 30 with --quick)")
    p.add_argument("--threads", type=int, nargs="+", default=None,
                   help="thread counts to time (default 1 2, 1 with --quick)")
    p.add_argument("--timing-frames", type=int, default=30,
                   help="runs with more than one thread only time the first N frames of each "
                        "sequence (accuracy comes from the 1-thread runs); 0 = all frames")
    p.add_argument("--scaling-passes", type=int, default=10,
                   help="passes of the scaling target's interleaved job (1 and 2 threads "
                        "frame by frame in one process; a pass of 30 frames lasts about half "
                        "a second, shorter than the machine's load swings)")
    p.add_argument("--scaling-repeats", type=int, default=3,
                   help="times the 1-thread-alone / multi-thread pair of separate jobs shown "
                        "beside the interleaved job is run (alternating)")
    p.add_argument("--multithread-methods", nargs="+", default=None, metavar="METHOD",
                   help="methods timed with more than one thread (default and 'all': every "
                        "method of --methods; 'targets': the densevo methods and opencv_rgb, "
                        "the peer of the project's speed targets)")
    p.add_argument("--no-memory", action="store_true",
                   help="skip the memory run (densevo Odometry over a long ping-pong stream)")
    p.add_argument("--memory-frames", type=int, default=1000,
                   help="length of the memory run's stream")
    p.add_argument("--jobs", type=int, default=2,
                   help="1-thread runs executed at the same time (one per core); runs with more "
                        "threads, and the 1-thread runs of the speed targets' methods "
                        f"{list(ALONE_METHODS)}, always run alone")
    p.add_argument("--motion-model", choices=["identity", "constant"], default="identity",
                   help="initial guess of each pairwise alignment: identity, or the previous "
                        "frame's motion (ignored by methods without an initial guess)")
    p.add_argument("--timeout", type=float, default=1800.0, help="seconds per job")
    p.add_argument("--cli-args", default="run {sequence} --output {output} --threads 1",
                   help="arguments of the end-to-end 'densevo' command ({sequence}, {output}, "
                        "{frames} are substituted)")
    p.add_argument("--no-cli", action="store_true", help="skip the end-to-end CLI runs")
    p.add_argument("--markdown", type=Path, default=REPO / "docs" / "benchmarks.md",
                   help="report to write")
    p.add_argument("--plot", type=Path, default=REPO / "docs" / "benchmarks.png",
                   help="plot to write")
    p.add_argument("--report-only", action="store_true",
                   help="regenerate the report from <work>/results.json without running")
    p.add_argument("--update", action="store_true",
                   help="merge this run into <work>/results.json: its rows replace the rows of "
                        "the same method, sequence and thread count, all other rows are kept "
                        "(e.g. re-run the densevo methods after a rebuild)"),
    p.add_argument("--worker", help=argparse.SUPPRESS)
    p.add_argument("--memory-worker", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.frames is None:
        args.frames = 30 if args.quick else 300
    if args.threads is None:
        args.threads = [1] if args.quick else [1, 2]
    if args.frames < 3:
        p.error("--frames must be at least 3")
    if any(t < 1 for t in args.threads):
        p.error("--threads must be positive")
    if args.multithread_methods == ["targets"]:
        args.multithread_methods = list(TARGET_MULTITHREAD_METHODS)
    elif args.multithread_methods is None or args.multithread_methods == ["all"]:
        args.multithread_methods = list(peers.ALL_METHODS)
    else:
        unknown = [m for m in args.multithread_methods if m not in peers.ALL_METHODS]
        if unknown:
            p.error(f"--multithread-methods: unknown {unknown}; choose from "
                    f"{list(peers.ALL_METHODS)} or 'all'")
    if args.memory_frames < 200:
        p.error("--memory-frames must be at least 200 (the report compares frame 100 with the end)")
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    if args.worker:
        return run_worker(args.worker)
    if args.memory_worker:
        return run_memory_worker(args.memory_worker)
    work: Path = args.work
    work.mkdir(parents=True, exist_ok=True)
    results_path = work / "results.json"
    if args.report_only:
        data = json.loads(results_path.read_text())
        report.write_report(data, args.markdown, args.plot)
        print(f"wrote {args.markdown} and {args.plot}")
        return 0

    def log(msg: str) -> None:
        print(msg, flush=True)

    t_begin = time.perf_counter()
    started = datetime.now(timezone.utc)
    load_start = _load()
    # Snapshot first, and import densevo in this process only from the snapshot too.
    if "densevo" in sys.modules:
        raise RuntimeError("densevo was imported before the snapshot was taken")
    build = snapshot_densevo(work)
    sys.path.insert(0, str(PYTHON_DIR))
    log(f"densevo snapshot: {build.get('extension', 'no extension')} built "
        f"{build.get('extension_mtime_utc', '?')}")
    seqs = sequences.prepare_sequences(args.sequences, work, args.frames, jobs=2, log=log)
    previous = json.loads(results_path.read_text()) if results_path.is_file() else None
    if args.update and previous is not None:
        # Checked before any job runs: finding it at the merge would waste the whole run.
        conflicts = _update_conflicts(previous, [s.to_json() for s in seqs])
        if conflicts:
            raise SystemExit("--update: " + "; ".join(conflicts) + "; use the same --frames")
    t_prepared = time.perf_counter()

    check_pair = work / "self_check_pair.npz"
    if not check_pair.exists():
        # In a child process: rendering needs a few hundred MB that the parent would otherwise
        # keep resident while it starts the workers.
        log("rendering the self-check pair ...")
        subprocess.run([sys.executable, "-c", "import sys, peers; peers.make_check_pair(sys.argv[1])",
                        str(check_pair)], env=_worker_env(2), check=True)

    methods, skipped = [], {}
    for m in args.methods:
        ok, why = peers.availability(m)
        if ok:
            methods.append(m)
        else:
            skipped[m] = why
            log(f"skipping {m}: {why}")

    all_results: List[dict] = []
    baselines: List[dict] = []
    repeats: List[dict] = []  # multi-thread runs of the scaling pairs after the first
    interleaved: List[dict] = []  # the scaling target's interleaved runs
    memory: Optional[dict] = None
    phase_seconds: Dict[str, float] = {}

    def memory_run() -> dict:
        seq = memory_sequence(seqs, work, args.frames, log)
        log(f"memory: densevo Odometry over {args.memory_frames} frames replayed from "
            f"{seq.name} ({seq.frames} frames) ...")
        t0 = time.perf_counter()
        res = run_memory(seq, work, args.memory_frames, 50, args.timeout)
        phase_seconds["memory"] = time.perf_counter() - t0
        samples = res.get("rss_samples_mb") or []
        log(f"  {res['status']}: " + (f"RSS {samples[2][1]:.0f} MB after {samples[2][0]} frames, "
                                      f"{samples[-1][1]:.0f} MB after {samples[-1][0]}, "
                                      f"{res['seconds']:.0f} s"
                                      if res["status"] == "ok" and len(samples) > 2
                                      else res.get("message", "")))
        return res

    for threads in sorted(args.threads):
        max_frames = None
        if threads > 1 and args.timing_frames > 0:
            max_frames = args.timing_frames
        timed = methods if threads == 1 else [m for m in methods if m in args.multithread_methods]
        specs = []
        for s in seqs:
            for m in timed:
                spec = {"method": m, "sequence": s.to_json(), "threads": threads,
                        "max_frames": max_frames, "motion_model": args.motion_model,
                        "check_pair": str(check_pair)}
                if threads > 1 and m in SCALING_BASELINE_METHODS:
                    # The scaling target's measurement: 1 and `threads` threads frame by frame
                    # in one process (see _run_interleaved).
                    specs.append(dict(spec, interleave=[1, threads],
                                      passes=max(1, args.scaling_passes)))
                    # The same frames with 1 thread, alone and just before: the 1-thread phase
                    # ran two jobs at a time, so its wall times are not comparable with a job
                    # that had the machine to itself. The pair is repeated, alternating.
                    for r in range(max(1, args.scaling_repeats)):
                        specs.append(dict(spec, threads=1, baseline=True, repeat=r))
                        specs.append(dict(spec, repeat=r) if r else spec)
                    continue
                specs.append(spec)
        parallel = max(1, args.jobs) if threads == 1 else 1
        groups = [(specs, parallel)]
        if parallel > 1:
            shared = longest_first([sp for sp in specs if sp["method"] not in ALONE_METHODS],
                                   previous)
            alone = [sp for sp in specs if sp["method"] in ALONE_METHODS]
            groups = [(shared, parallel), (alone, 1)]
            specs = shared + alone
        log(f"{len(specs)} runs with {threads} thread(s)"
            + (f", first {max_frames} frames" if max_frames else "") + " ...")
        t0 = time.perf_counter()
        done: List[dict] = []
        for group, at_once in groups:
            if group:
                log(f" {len(group)} of them {at_once} at a time ...")
                done += run_jobs(group, work, at_once, args.timeout, log)
        for spec, res in zip(specs, done):
            if spec.get("interleave"):
                interleaved.append(res)
            elif spec.get("baseline"):
                res["baseline_for_threads"] = threads
                res["repeat"] = spec.get("repeat", 0)
                baselines.append(res)
            elif spec.get("repeat"):
                res["repeat"] = spec["repeat"]
                repeats.append(res)
            else:
                all_results.append(res)
        phase_seconds[f"threads_{threads}"] = time.perf_counter() - t0
        if threads == 1 and not args.no_memory:
            # Alone, between the phases: it must not share the cores with timed jobs.
            memory = memory_run()
    if memory is None and not args.no_memory:
        memory = memory_run()

    from densevo import io

    gts = {s.name: io.read_trajectory(Path(s.folder) / "groundtruth.txt") for s in seqs}
    traj_dir = work / "trajectories"
    traj_dir.mkdir(exist_ok=True)
    for res in all_results + baselines + repeats:
        if res.get("status") == "ok":
            res["metrics"] = _metrics(res, gts[res["sequence"]])
            if res.get("baseline_for_threads") or res.get("repeat"):
                res.pop("poses", None)
                res.pop("align_status", None)
                continue
            poses = np.asarray(res["poses"], dtype=np.float64).reshape(-1, 4, 4)
            path = traj_dir / f"{res['method']}__{res['sequence']}__t{res['threads']}.txt"
            io.write_trajectory(path, io.Trajectory(np.asarray(res["stamps"]), poses))
            # Counts of the alignment statuses (densevo's AlignResult.status and the like).
            counts: Dict[str, int] = {}
            for st in res.get("align_status", []):
                key = st.split("=")[0] if st.startswith("fitness") else st
                counts[key] = counts.get(key, 0) + 1
            res["align_status_counts"] = counts
        for key in ("poses", "align_status"):
            res.pop(key, None)

    data = {
        "started_utc": started.isoformat(timespec="seconds"),
        "machine": machine_info(),
        "load_average_start": load_start,
        "load_average_end": _load(),
        "arguments": {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()
                      if k not in ("worker",)},
        "densevo_build": build,
        "sequences": [s.to_json() for s in seqs],
        "skipped_methods": skipped,
        "results": all_results,
        "scaling_baselines": baselines,
        "scaling_repeats": repeats,
        "scaling_interleaved": interleaved,
        "cli": {},
        "memory": memory,
        "seconds_preparing_sequences": t_prepared - t_begin,
        "phase_seconds": phase_seconds,
        "seconds_total": time.perf_counter() - t_begin,
    }
    run_info = {k: data[k] for k in ("started_utc", "load_average_start", "load_average_end",
                                     "arguments", "densevo_build")}
    run_info["methods"] = methods
    run_info["alone_methods"] = (list(methods) if args.jobs <= 1
                                 else [m for m in methods if m in ALONE_METHODS])
    run_info["phase_seconds"] = phase_seconds
    run_info["seconds_preparing_sequences"] = data["seconds_preparing_sequences"]
    run_info["sequence_names"] = [s.name for s in seqs]
    if args.update and results_path.is_file():
        data = _merge(json.loads(results_path.read_text()), data, run_info)
    else:
        data["runs"] = [run_info]
    for res in all_results + baselines + repeats + interleaved:
        res["run"] = len(data["runs"]) - 1
    if memory is not None:
        memory["run"] = len(data["runs"]) - 1
    # Written now and again after the CLI runs, so that a late failure loses nothing.
    results_path.write_text(json.dumps(data, indent=1))

    if not args.no_cli:
        t_cli = time.perf_counter()
        for s in seqs:
            log(f"densevo run on {s.name} ...")
            r = run_cli(s, work, args.cli_args, None, args.timeout)
            r["run"] = len(data["runs"]) - 1
            data["cli"][s.name] = r
            log(f"  {r.get('status')}: "
                + (f"{r['fps']:.1f} fps" if "fps" in r else r.get("message", "")))
        phase_seconds["cli"] = time.perf_counter() - t_cli
    data["runs"][-1]["seconds_total"] = time.perf_counter() - t_begin
    if not args.update:
        data["seconds_total"] = data["runs"][-1]["seconds_total"]
    results_path.write_text(json.dumps(data, indent=1))
    report.write_report(data, args.markdown, args.plot)
    log(f"wrote {results_path}, {args.markdown} and {args.plot} "
        f"in {data['runs'][-1]['seconds_total'] / 60:.1f} min")
    return 0


if __name__ == "__main__":
    sys.exit(main())
