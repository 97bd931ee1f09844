"""The pose-graph optimisation of the back end in a separate process.

GTSAM's Python binding holds the GIL for the whole of a Levenberg-Marquardt solve (tens to
hundreds of milliseconds on a graph of a hundred keyframes), so an optimisation in the back-end
thread stalls the tracking thread for as long. :class:`OptimizerProcess` runs
:func:`densevo.slam.optimizer.optimize_poses` in a child Python (``python -m
densevo.slam._worker_main``, started with :mod:`subprocess`, so that the caller's ``__main__`` is not
imported again as ``multiprocessing``'s spawn would) at a lower scheduling priority
(``nice``). The back-end thread sends the keyframes and edges (pickled, a few hundred kB) and
waits on the pipe, which releases the GIL.

Protocol on the child's stdin/stdout: each message is an 8-byte little-endian length and a
pickle. Requests are ``(keyframes, edges, kwargs)``; replies are ``("ok", OptimizeResult)`` or
``("error", message)``. End of input ends the child.
"""

from __future__ import annotations

import os
import pickle
import struct
import subprocess
import sys
import threading
from pathlib import Path
from typing import BinaryIO, Iterable, Optional

from .._closing import Closing
from .graph import Edge, Keyframe

__all__ = ["OptimizerProcess", "WorkerError"]

_HEADER = struct.Struct("<Q")


class WorkerError(RuntimeError):
    """The optimiser process failed or went away."""


def _read_exact(stream: BinaryIO, n: int) -> Optional[bytes]:
    chunks = []
    while n:
        chunk = stream.read(n)
        if not chunk:
            return None
        chunks.append(chunk)
        n -= len(chunk)
    return b"".join(chunks)


def _send(stream: BinaryIO, obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()


def _receive(stream: BinaryIO) -> Optional[object]:
    header = _read_exact(stream, _HEADER.size)
    if header is None:
        return None
    data = _read_exact(stream, _HEADER.unpack(header)[0])
    if data is None:
        return None
    return pickle.loads(data)


class OptimizerProcess(Closing):
    """A child process that runs :func:`~densevo.slam.optimizer.optimize_poses`.

    ``nice``: added to the child's scheduling niceness (Unix; 0 leaves it). One request at a
    time (calls are serialised by a lock). :meth:`close` ends the child.
    """

    def __init__(self, nice: int = 0) -> None:
        env = dict(os.environ)
        # The child imports the same densevo as this process (which may come from sys.path).
        package_root = str(Path(__file__).resolve().parents[2])
        env["PYTHONPATH"] = package_root + (os.pathsep + env["PYTHONPATH"]
                                            if env.get("PYTHONPATH") else "")
        env["DENSEVO_WORKER_NICE"] = str(int(nice))
        env.setdefault("OMP_NUM_THREADS", "1")
        self._lock = threading.Lock()
        self._proc: Optional[subprocess.Popen] = subprocess.Popen(
            [sys.executable, "-m", "densevo.slam._worker_main"], stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, env=env, close_fds=True,
        )

    @property
    def alive(self) -> bool:
        return self._proc is not None and self._proc.poll() is None

    def optimize(self, keyframes: Iterable[Keyframe], edges: Iterable[Edge], **kwargs):
        """:func:`~densevo.slam.optimizer.optimize_poses` in the child; raises
        :class:`WorkerError` when the child failed."""
        with self._lock:
            proc = self._proc
            if proc is None or proc.poll() is not None:
                raise WorkerError("the optimiser process is not running")
            try:
                _send(proc.stdin, (list(keyframes), list(edges), dict(kwargs)))
                reply = _receive(proc.stdout)
            except (OSError, pickle.PickleError, EOFError) as exc:
                raise WorkerError(f"the optimiser process failed: {exc}") from exc
            if reply is None:
                raise WorkerError(f"the optimiser process ended (exit status {proc.poll()})")
            status, value = reply
            if status != "ok":
                raise WorkerError(f"the optimiser process failed: {value}")
            return value

    def close(self) -> None:
        with self._lock:
            proc, self._proc = self._proc, None
        if proc is None:
            return
        try:
            proc.stdin.close()
        except OSError:
            pass
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()


def _serve(stdin: BinaryIO, stdout: BinaryIO) -> int:
    from .optimizer import optimize_poses, require_gtsam

    require_gtsam()  # imported before the first request, while the tracker starts
    while True:
        request = _receive(stdin)
        if request is None:
            return 0
        try:
            keyframes, edges, kwargs = request
            reply = ("ok", optimize_poses(keyframes, edges, **kwargs))
        except Exception as exc:  # reported to the parent, which decides
            reply = ("error", f"{type(exc).__name__}: {exc}")
        _send(stdout, reply)


def main() -> int:
    nice = int(os.environ.get("DENSEVO_WORKER_NICE", "0") or 0)
    if nice and hasattr(os, "nice"):
        try:
            os.nice(nice)
        except OSError:
            pass
    # The protocol owns the binary stdout; anything printed goes to stderr.
    out = sys.stdout.buffer
    sys.stdout = sys.stderr
    return _serve(sys.stdin.buffer, out)

