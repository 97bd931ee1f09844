"""Running a plan's jobs as Ray tasks, locally or on a cluster.

Scheduling, placement and retries are Ray's: every task asks for the CPUs its jobs use
(:attr:`~densevo.batch.plan.JobSpec.cpus`: their alignment threads, plus one when they decode
frames ahead in a second thread), so Ray runs as many tasks at once as there are free CPUs and
they do not oversubscribe them. Only the small :class:`~densevo.batch.plan.JobSpec` s and the
result dicts pass through the object store; the workers read the sequences from their paths
and write into the output folder, so on a cluster both must be on storage that every node sees
under the same path.

A task is one job, or several jobs of the same input run one after the other
(:func:`task_groups`): decoding the images takes more CPU than tracking them, so the jobs after
the first read the frames the first decoded (:func:`~densevo.batch.job.run_jobs_in_turn`; the
task asks Ray for that memory too). The jobs of an input are split into as many tasks as it
takes to keep every CPU busy, so sharing never leaves a CPU idle that separate jobs would use.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Dict, List, Optional, TextIO

from ..errors import DensevoError
from .job import JobResult, finished, run_jobs_in_turn
from .plan import DEFAULT_FRAME_CACHE_MB, JobSpec

__all__ = ["BatchResult", "RayMissingError", "connect", "import_ray", "run_jobs", "task_groups"]

#: Object store of a local Ray: results are a few kilobytes each, so the minimum Ray accepts is
#: ample (its default is 30 % of the memory).
LOCAL_OBJECT_STORE_BYTES = 80 * 1024 * 1024
#: A task lost with its worker process (killed, crashed) is tried once more; it then resumes from
#: what the first attempt wrote.
TASK_RETRIES = 1
#: After Ctrl-C, how long the running tasks get to stop cleanly before Ray is shut down.
CANCEL_WAIT_SECONDS = 10.0


_ANSI = re.compile(r"\x1b\[[0-9;]*m")


class RayMissingError(DensevoError):
    """Ray is not installed."""


def import_ray():
    """The ``ray`` module, or :class:`RayMissingError` saying which extra to install."""
    try:
        import ray
    except ImportError:
        raise RayMissingError(
            "densevo batch needs Ray: pip install 'densevo[batch]' (or pip install 'ray>=2.9')"
        ) from None
    return ray


@dataclass
class BatchResult:
    """The results in job order, and how long the batch took."""

    results: List[JobResult]
    seconds: float
    ray_seconds: float = 0.0
    notes: List[str] = field(default_factory=list)

    @property
    def failed(self) -> List[JobResult]:
        return [r for r in self.results if not r.ok]


def _first_line(exc: BaseException) -> str:
    """One line for an error of Ray itself (a task's own errors are results, not exceptions):
    the remote exception when there is one, without the traceback and terminal colours."""
    cause = getattr(exc, "cause", None)
    if isinstance(cause, BaseException):
        exc = cause
    lines = [_ANSI.sub("", line).strip() for line in str(exc).splitlines()]
    lines = [line for line in lines if line]
    return f"{type(exc).__name__}: {lines[-1] if lines else ''}".rstrip(": ")


@contextlib.contextmanager
def _local_worker_path():
    """The workers of a local Ray are started with this process's environment: while Ray
    starts, ``PYTHONPATH`` leads them to this very densevo (also when it was found through a
    relative ``PYTHONPATH`` or the current folder, which the workers do not share)."""
    import densevo

    before = os.environ.get("PYTHONPATH")
    parent = str(Path(densevo.__file__).resolve().parents[1])
    entries = [parent] + [os.path.abspath(p) for p in (before or "").split(os.pathsep) if p]
    os.environ["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(entries))
    try:
        yield
    finally:
        if before is None:
            os.environ.pop("PYTHONPATH", None)
        else:
            os.environ["PYTHONPATH"] = before


def connect(ray: Any, address: str, num_cpus: Optional[int]) -> bool:
    """Start a local Ray (empty ``address``) or connect to a cluster. Returns whether this call
    started or connected Ray (and so must shut it down); an already initialised Ray is used
    as it is."""
    if ray.is_initialized():
        return False
    quiet = dict(include_dashboard=False, log_to_driver=False, logging_level=logging.WARNING)
    if address:
        ray.init(address=address, **quiet)
    else:
        # "local": a new instance even when RAY_ADDRESS names a cluster.
        with _local_worker_path():
            ray.init(address="local", num_cpus=num_cpus or os.cpu_count() or 1,
                     object_store_memory=LOCAL_OBJECT_STORE_BYTES, **quiet)
    return True


def _check_resources(ray: Any, jobs: List[JobSpec]) -> None:
    cpus = ray.cluster_resources().get("CPU", 0)
    for spec in jobs:
        if spec.cpus > cpus:
            how = "threads" if spec.cpus == spec.threads else "threads + 1 for prefetch"
            raise DensevoError(
                f"job {spec.sequence_name}/{spec.config_name} asks for {spec.cpus} CPUs "
                f"({how}), but the Ray cluster has {cpus:g}"
            )


def task_groups(jobs: List[JobSpec], slots: int, share: bool = True) -> List[List[int]]:
    """Indices of ``jobs`` per task. With ``share``, the jobs of one input
    (:meth:`~densevo.batch.plan.JobSpec.input_key`) go into one task, and the largest task is
    split in two while there are fewer tasks than ``slots`` (the tasks that fit on the CPUs at
    once) and a task holds more than one job; each task keeps its jobs in plan order. Without
    ``share`` every job is its own task."""
    if not share:
        return [[i] for i in range(len(jobs))]
    by_input: Dict[str, List[int]] = {}
    for i, spec in enumerate(jobs):
        by_input.setdefault(spec.input_key(), []).append(i)
    groups = list(by_input.values())
    while len(groups) < slots:
        largest = max(range(len(groups)), key=lambda k: (len(groups[k]), -k))
        group = groups[largest]
        if len(group) < 2:
            break
        half = (len(group) + 1) // 2
        groups[largest:largest + 1] = [group[:half], group[half:]]
    return sorted(groups, key=lambda g: g[0])


def run_jobs(
    jobs: List[JobSpec],
    *,
    address: str = "",
    num_cpus: Optional[int] = None,
    on_result: Optional[Callable[[JobResult], Any]] = None,
    stream: Optional[TextIO] = None,
    progress: Optional[bool] = None,
    frame_cache_mb: int = DEFAULT_FRAME_CACHE_MB,
) -> BatchResult:
    """Run ``jobs``: the finished ones (:func:`~densevo.batch.job.finished`) are skipped, the
    others run as Ray tasks (:func:`task_groups`; ``frame_cache_mb`` is the memory a task may
    hold for the frames its jobs share, 0 makes every job a task of its own). ``on_result`` is
    called with each result as it arrives (cached ones first). The progress bar (tqdm, on
    ``stream``, default stderr) counts jobs; it is drawn only on a terminal unless ``progress``
    says otherwise."""
    from tqdm import tqdm

    t0 = time.perf_counter()
    err = sys.stderr if stream is None else stream
    results: List[Optional[JobResult]] = [None] * len(jobs)
    todo: List[int] = []
    for i, spec in enumerate(jobs):
        cached = finished(spec)
        if cached is None:
            todo.append(i)
        else:
            results[i] = cached
    if progress is None:
        isatty = getattr(err, "isatty", None)
        progress = bool(isatty and isatty())
    bar = tqdm(total=len(jobs), initial=len(jobs) - len(todo), unit="job", desc="jobs",
               file=err, disable=not progress, dynamic_ncols=True)

    def report(result: JobResult) -> None:
        if on_result is not None:
            on_result(result)

    for r in results:
        if r is not None:
            report(r)
    ray_seconds = 0.0
    try:
        if todo:
            ray = import_ray()
            t_ray = time.perf_counter()
            started = connect(ray, address, num_cpus)
            ray_seconds = time.perf_counter() - t_ray
            try:
                _check_resources(ray, [jobs[i] for i in todo])
                resources_total = ray.cluster_resources()
                cpus = resources_total.get("CPU", 1)
                widest = max(jobs[i].cpus for i in todo)
                slots = max(1, int(cpus // widest))
                cache_bytes = int(frame_cache_mb) * 1024 * 1024
                groups = [[todo[k] for k in group] for group in task_groups(
                    [jobs[i] for i in todo], slots, cache_bytes > 0)]
                # Tasks that run at once must fit in Ray's memory with their caches; a smaller
                # cache only means that some frames are decoded again.
                memory = resources_total.get("memory", 0)
                if memory > 0:
                    cache_bytes = min(cache_bytes, int(0.5 * memory / min(slots, len(groups))))
                task = ray.remote(max_retries=TASK_RETRIES)(run_jobs_in_turn)
                pending: Dict[Any, List[int]] = {}
                for group in groups:
                    specs = [jobs[i] for i in group]
                    shared = len({s.input_key() for s in specs}) < len(specs)
                    resources = {"num_cpus": max(s.cpus for s in specs)}
                    if shared:
                        resources["memory"] = cache_bytes
                    name = f"densevo {specs[0].folder}" + (
                        f" (+{len(specs) - 1})" if len(specs) > 1 else "")
                    ref = task.options(name=name, **resources).remote(
                        specs, cache_bytes if shared else 0)
                    pending[ref] = group
                try:
                    while pending:
                        done, _ = ray.wait(list(pending), num_returns=1)
                        for ref in done:
                            group = pending.pop(ref)
                            try:
                                dicts = ray.get(ref)
                                arrived = [JobResult(**d) for d in dicts]
                            except Exception as exc:  # noqa: BLE001 - a lost worker, etc.
                                arrived = [JobResult(
                                    sequence=jobs[i].sequence,
                                    sequence_name=jobs[i].sequence_name,
                                    config_name=jobs[i].config_name, folder=jobs[i].folder,
                                    status="failed", error=_first_line(exc),
                                ) for i in group]
                            for i, result in zip(group, arrived):
                                results[i] = result
                                bar.update(1)
                                report(result)
                except KeyboardInterrupt:
                    # A cancelled task gets a SIGINT: its run stops after the current frame
                    # and leaves files that the next batch resumes. Wait for that (a little).
                    for ref in pending:
                        ray.cancel(ref)
                    ray.wait(list(pending), num_returns=len(pending), timeout=CANCEL_WAIT_SECONDS)
                    raise
            finally:
                if started:
                    ray.shutdown()
    finally:
        bar.close()
    return BatchResult(results=[r for r in results if r is not None],
                       seconds=time.perf_counter() - t0, ray_seconds=ray_seconds)
