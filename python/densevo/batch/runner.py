"""Running a plan's jobs as Ray tasks, locally or on a cluster.

Scheduling, placement and retries are Ray's: every job is one task that asks for the CPUs it
uses (:attr:`~densevo.batch.plan.JobSpec.cpus`: its alignment threads, plus one when it decodes
frames ahead in a second thread), so Ray runs as many jobs at once as there are free CPUs and
they do not oversubscribe them. Only the small :class:`~densevo.batch.plan.JobSpec` and the result dict pass through
the object store; the workers read the sequences from their paths and write into the output
folder, so on a cluster both must be on storage that every node sees under the same path.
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
from .job import JobResult, finished, run_job
from .plan import JobSpec

__all__ = ["BatchResult", "RayMissingError", "connect", "import_ray", "run_jobs"]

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


def run_jobs(
    jobs: List[JobSpec],
    *,
    address: str = "",
    num_cpus: Optional[int] = None,
    on_result: Optional[Callable[[JobResult], Any]] = None,
    stream: Optional[TextIO] = None,
    progress: Optional[bool] = None,
) -> BatchResult:
    """Run ``jobs``: the finished ones (:func:`~densevo.batch.job.finished`) are skipped, the
    others run as Ray tasks. ``on_result`` is called with each result as it arrives (cached
    ones first). The progress bar (tqdm, on ``stream``, default stderr) counts jobs; it is
    drawn only on a terminal unless ``progress`` says otherwise."""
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
                task = ray.remote(max_retries=TASK_RETRIES)(run_job)
                pending: Dict[Any, int] = {
                    task.options(num_cpus=jobs[i].cpus, name=f"densevo {jobs[i].folder}")
                    .remote(jobs[i]): i
                    for i in todo
                }
                try:
                    while pending:
                        done, _ = ray.wait(list(pending), num_returns=1)
                        for ref in done:
                            i = pending.pop(ref)
                            try:
                                result = JobResult(**ray.get(ref))
                            except Exception as exc:  # noqa: BLE001 - a lost worker, etc.
                                spec = jobs[i]
                                result = JobResult(
                                    sequence=spec.sequence, sequence_name=spec.sequence_name,
                                    config_name=spec.config_name, folder=spec.folder,
                                    status="failed", error=_first_line(exc),
                                )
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
