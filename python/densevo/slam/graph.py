"""The keyframe pose graph: keyframes (vertices) and the dense alignments between them (edges).

A keyframe's pose is ``T_world_kf``. An edge holds what :func:`densevo.align` measured between
two keyframes: ``T_cur_ref``, the motion from the reference keyframe ``ref`` into the current
keyframe ``cur``, and its covariance in densevo's convention (docs/conventions.md): the
covariance of ``delta`` (``[v; w]``) in ``T_true = T_cur_ref @ exp(delta)``. Its inverse is the
edge's information matrix. ``kind`` is ``'odometry'`` for the edge from one keyframe to the next
(the tracker's chain), ``'loop'`` for a verified loop closure, and ``'prediction'`` for the edge
to a keyframe made from a failed frame: the tracker's constant-velocity prediction with a
covariance set by the options (in real units, not an alignment's covariance).

The graph is shared by the tracking thread (which adds keyframes and odometry edges) and the
optimiser thread (which adds loop edges and writes optimised poses), so every access goes through
its lock; :meth:`PoseGraph.snapshot` gives a consistent copy to work on without holding it.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from typing import Dict, List, Optional, Tuple

import numpy as np

from ..errors import InputError

__all__ = ["Edge", "Keyframe", "PoseGraph", "EDGE_KINDS"]

EDGE_KINDS = ("odometry", "loop", "prediction")


@dataclass
class Keyframe:
    """A vertex of the graph.

    Attributes:
        id: vertex id (0, 1, 2, ... in the order keyframes were made).
        index: index of the frame in the sequence.
        timestamp: the frame's timestamp (s).
        T_world_kf: 4x4 pose, the optimised one once the optimiser has run.
        T_odom_kf: 4x4 pose as the tracker chained it (before any optimisation); the offset
            between both moves the frames tracked against this keyframe.
    """

    id: int
    index: int
    timestamp: float
    T_world_kf: np.ndarray
    T_odom_kf: np.ndarray


@dataclass
class Edge:
    """A relative-pose measurement between keyframes ``ref`` and ``cur`` (vertex ids)."""

    ref: int
    cur: int
    T_cur_ref: np.ndarray
    covariance: np.ndarray
    kind: str = "odometry"

    def information(self) -> np.ndarray:
        """Inverse of :attr:`covariance` (symmetrised)."""
        info = np.linalg.inv(self.covariance)
        return 0.5 * (info + info.T)


def _check_edge(edge: Edge, vertices: Dict[int, Keyframe]) -> None:
    if edge.kind not in EDGE_KINDS:
        raise InputError(f"edge kind must be one of {EDGE_KINDS}, got {edge.kind!r}")
    for name in ("ref", "cur"):
        if getattr(edge, name) not in vertices:
            raise InputError(f"edge {edge.ref}->{edge.cur}: no keyframe with id {getattr(edge, name)}")
    if edge.ref == edge.cur:
        raise InputError(f"edge {edge.ref}->{edge.cur} links a keyframe with itself")
    T = np.asarray(edge.T_cur_ref)
    C = np.asarray(edge.covariance)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError(f"edge {edge.ref}->{edge.cur}: T_cur_ref must be a finite 4x4 matrix")
    if C.shape != (6, 6) or not np.all(np.isfinite(C)):
        raise InputError(f"edge {edge.ref}->{edge.cur}: covariance must be a finite 6x6 matrix")
    if np.min(np.linalg.eigvalsh(0.5 * (C + C.T))) <= 0.0:
        raise InputError(f"edge {edge.ref}->{edge.cur}: covariance is not positive definite")


@dataclass
class _Snapshot:
    keyframes: List[Keyframe]
    edges: List[Edge]
    version: int


class PoseGraph:
    """Keyframes and edges, safe to share between threads."""

    def __init__(self) -> None:
        self._lock = threading.RLock()
        self._keyframes: Dict[int, Keyframe] = {}
        self._edges: List[Edge] = []
        #: Incremented by every change of the structure (keyframe or edge added).
        self.version = 0

    # -- building --------------------------------------------------------------------------------

    def add_keyframe(self, index: int, timestamp: float, T_world_kf: np.ndarray,
                     T_odom_kf: Optional[np.ndarray] = None, id: Optional[int] = None) -> Keyframe:
        T = np.array(T_world_kf, dtype=np.float64)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            raise InputError("T_world_kf must be a finite 4x4 matrix")
        with self._lock:
            kid = len(self._keyframes) if id is None else int(id)
            if kid in self._keyframes:
                raise InputError(f"keyframe id {kid} is already in the graph")
            kf = Keyframe(kid, int(index), float(timestamp), T.copy(),
                          T.copy() if T_odom_kf is None else np.array(T_odom_kf, dtype=np.float64))
            self._keyframes[kid] = kf
            self.version += 1
            return kf

    def add_edge(self, edge: Edge) -> None:
        with self._lock:
            _check_edge(edge, self._keyframes)
            self._edges.append(Edge(edge.ref, edge.cur, np.array(edge.T_cur_ref, dtype=np.float64),
                                    np.array(edge.covariance, dtype=np.float64), edge.kind))
            self.version += 1

    def remove_edge(self, edge: Edge) -> None:
        """Remove the first edge equal to ``edge`` (same ends, kind and measurement)."""
        with self._lock:
            for k, e in enumerate(self._edges):
                if (e.ref, e.cur, e.kind) == (edge.ref, edge.cur, edge.kind) and np.array_equal(
                        e.T_cur_ref, edge.T_cur_ref):
                    del self._edges[k]
                    self.version += 1
                    return
            raise InputError(f"edge {edge.ref}->{edge.cur} is not in the graph")

    # -- reading ---------------------------------------------------------------------------------

    def __len__(self) -> int:
        with self._lock:
            return len(self._keyframes)

    @property
    def keyframes(self) -> List[Keyframe]:
        """Copies of the keyframes, by id."""
        with self._lock:
            return [_copy_kf(self._keyframes[k]) for k in sorted(self._keyframes)]

    @property
    def edges(self) -> List[Edge]:
        """Copies of the edges, in the order they were added."""
        with self._lock:
            return [_copy_edge(e) for e in self._edges]

    def keyframe(self, kid: int) -> Keyframe:
        with self._lock:
            if kid not in self._keyframes:
                raise InputError(f"no keyframe with id {kid}")
            return _copy_kf(self._keyframes[kid])

    def pose(self, kid: int) -> np.ndarray:
        with self._lock:
            return self._keyframes[kid].T_world_kf.copy()

    def poses(self) -> Dict[int, np.ndarray]:
        with self._lock:
            return {k: kf.T_world_kf.copy() for k, kf in self._keyframes.items()}

    def loop_count(self) -> int:
        with self._lock:
            return sum(1 for e in self._edges if e.kind == "loop")

    def has_edge(self, a: int, b: int) -> bool:
        with self._lock:
            return any({e.ref, e.cur} == {a, b} for e in self._edges)

    def snapshot(self) -> _Snapshot:
        with self._lock:
            return _Snapshot(self.keyframes, self.edges, self.version)

    # -- optimised poses -------------------------------------------------------------------------

    def set_poses(self, poses: Dict[int, np.ndarray]) -> None:
        """Replace the poses of the keyframes in ``poses``. A keyframe added after the
        optimisation started (not in ``poses``) is moved with its nearest earlier keyframe that
        is, so that the chain stays continuous."""
        with self._lock:
            ids = sorted(self._keyframes)
            correction = np.eye(4)
            for k in ids:
                kf = self._keyframes[k]
                if k in poses:
                    old = kf.T_world_kf
                    kf.T_world_kf = orthonormalized(np.array(poses[k], dtype=np.float64))
                    correction = kf.T_world_kf @ _inverse(old)
                else:
                    kf.T_world_kf = orthonormalized(correction @ kf.T_world_kf)

    def same_as(self, other: "PoseGraph", atol: float = 1e-9, rtol: float = 1e-9) -> bool:
        """Whether both graphs hold the same keyframes (id, index, timestamp, pose) and edges
        (ends, kind, measurement, information), up to the given tolerances."""
        a, b = self.snapshot(), other.snapshot()
        if len(a.keyframes) != len(b.keyframes) or len(a.edges) != len(b.edges):
            return False
        for x, y in zip(a.keyframes, b.keyframes):
            if (x.id, x.index) != (y.id, y.index) or abs(x.timestamp - y.timestamp) > 1e-6:
                return False
            if not np.allclose(x.T_world_kf, y.T_world_kf, atol=atol, rtol=rtol):
                return False
        for x, y in zip(a.edges, b.edges):
            if (x.ref, x.cur, x.kind) != (y.ref, y.cur, y.kind):
                return False
            if not np.allclose(x.T_cur_ref, y.T_cur_ref, atol=atol, rtol=rtol):
                return False
            Ix, Iy = x.information(), y.information()
            if not np.allclose(Ix, Iy, rtol=1e-6, atol=1e-6 * float(np.max(np.abs(Ix)))):
                return False
        return True


def _copy_kf(kf: Keyframe) -> Keyframe:
    return Keyframe(kf.id, kf.index, kf.timestamp, kf.T_world_kf.copy(), kf.T_odom_kf.copy())


def _copy_edge(e: Edge) -> Edge:
    return Edge(e.ref, e.cur, e.T_cur_ref.copy(), e.covariance.copy(), e.kind)


def _inverse(T: np.ndarray) -> np.ndarray:
    out = np.eye(4)
    out[:3, :3] = T[:3, :3].T
    out[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return out


def orthonormalized(T: np.ndarray) -> np.ndarray:
    """``T`` with its rotation block projected onto SO(3) (nearest rotation, by SVD): products
    of many poses, and a solver's internal representation, drift from orthonormality by
    rounding, which :func:`densevo.align` rejects in an initial guess."""
    U, _, Vt = np.linalg.svd(T[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] = -U[:, -1]
        R = U @ Vt
    out = np.array(T, dtype=np.float64)
    out[:3, :3] = R
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


def relative(T_world_a: np.ndarray, T_world_b: np.ndarray) -> np.ndarray:
    """``T_b_a = inv(T_world_b) @ T_world_a``."""
    return orthonormalized(_inverse(T_world_b) @ T_world_a)


def distance_angle(T: np.ndarray) -> Tuple[float, float]:
    """Translation norm (m) and rotation angle (deg) of a rigid motion."""
    R = T[:3, :3]
    s = 0.5 * np.sqrt((R[2, 1] - R[1, 2]) ** 2 + (R[0, 2] - R[2, 0]) ** 2 + (R[1, 0] - R[0, 1]) ** 2)
    c = 0.5 * (np.trace(R) - 1.0)
    return float(np.linalg.norm(T[:3, 3])), float(np.degrees(np.arctan2(s, c)))
