"""The keyframe graph in g2o's text format (``VERTEX_SE3:QUAT``, ``EDGE_SE3:QUAT``, ``FIX``).

Lines, as g2o's ``types_slam3d`` reads them (R. Kuemmerle et al., "g2o: A General Framework for
Graph Optimization", ICRA 2011):

- ``VERTEX_SE3:QUAT id x y z qx qy qz qw``: the keyframe pose ``T_world_kf``.
- ``EDGE_SE3:QUAT i j x y z qx qy qz qw I11 I12 .. I16 I22 .. I66``: the measurement
  ``T_i_j = inv(X_i) X_j`` and the upper triangle of its 6x6 information matrix, row by row.
  g2o's error is ``[t; q_xyz]`` of ``inv(T_i_j) inv(X_i) X_j``: the translation and the vector
  part of the unit quaternion (half the rotation vector to first order).
- ``FIX id``: the vertex held fixed (the first keyframe, which defines the world frame).

A densevo edge measures ``T_cur_ref`` with the covariance of ``delta = [v; w]`` in
``T_true = T_cur_ref exp(delta)`` (docs/conventions.md), so it is written as the g2o edge
``i = cur, j = ref`` with the measurement ``T_cur_ref`` (then ``inv(X_i) X_j = T_cur_ref``). Its
error is ``[v; w/2]`` to first order, so the information is ``D^-1 C^-1 D^-1`` with
``D = diag(1, 1, 1, 1/2, 1/2, 1/2)``: the rotation rows and columns are multiplied by 2.

densevo's own metadata rides on comment lines, which g2o skips: ``# densevo keyframe INDEX
TIMESTAMP`` before a vertex (the frame it was made from), and ``# densevo loop`` or ``# densevo
prediction`` before an edge that is a loop closure or the prediction of a failed frame. Numbers are written with 17 significant digits, so reading a file back
gives the same graph (:func:`read_g2o`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import List, Optional, Union

import numpy as np

from ..errors import InputError
from ..io import quaternion_to_rotation, rotation_to_quaternion
from .graph import EDGE_KINDS, Edge, PoseGraph

__all__ = ["read_g2o", "write_g2o", "format_g2o"]

PathLike = Union[str, "os.PathLike[str]"]

#: ``error_g2o = D delta``: translation unchanged, quaternion vector part = half the rotation.
_D = np.diag([1.0, 1.0, 1.0, 0.5, 0.5, 0.5])
_D_INV = np.diag([1.0, 1.0, 1.0, 2.0, 2.0, 2.0])
_IU = np.triu_indices(6)


def _num(x: float) -> str:
    return format(float(x), ".17g")


def _pose_fields(T: np.ndarray) -> List[str]:
    q = rotation_to_quaternion(T[:3, :3])
    return [_num(v) for v in (*T[:3, 3], *q)]


def format_g2o(graph: PoseGraph) -> str:
    """The text of the g2o file of ``graph``."""
    snap = graph.snapshot()
    lines = ["# densevo keyframe graph (g2o format; see densevo.slam.g2o)"]
    for kf in snap.keyframes:
        lines.append(f"# densevo keyframe {kf.index} {_num(kf.timestamp)}")
        lines.append(" ".join(["VERTEX_SE3:QUAT", str(kf.id)] + _pose_fields(kf.T_world_kf)))
    if snap.keyframes:
        lines.append(f"FIX {snap.keyframes[0].id}")
    for e in snap.edges:
        if e.kind != "odometry":
            lines.append(f"# densevo {e.kind}")
        info = _D_INV @ e.information() @ _D_INV
        lines.append(" ".join(
            ["EDGE_SE3:QUAT", str(e.cur), str(e.ref)] + _pose_fields(e.T_cur_ref)
            + [_num(v) for v in info[_IU]]
        ))
    return "\n".join(lines) + "\n"


def write_g2o(path: PathLike, graph: PoseGraph) -> None:
    """Write ``graph`` to ``path`` atomically (a temporary file in the same folder replaces it),
    so an interrupted write never leaves a truncated graph. Raises :class:`InputError` naming
    the file when it cannot be written."""
    path = Path(path)
    text = format_g2o(graph)
    tmp = path.with_name(path.name + ".tmp")
    try:
        with open(tmp, "w", encoding="ascii") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise InputError(f"cannot write graph file {path}: {exc.strerror or exc}") from None


def _floats(tokens: List[str], where: str) -> np.ndarray:
    try:
        values = np.array([float(t) for t in tokens])
    except ValueError:
        raise InputError(f"{where}: expected numbers, got {' '.join(tokens)!r}") from None
    if not np.all(np.isfinite(values)):
        raise InputError(f"{where}: numbers must be finite")
    return values


def _pose(values: np.ndarray, where: str) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = values[:3]
    try:
        T[:3, :3] = quaternion_to_rotation(values[3:7])
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    return T


def read_g2o(path: PathLike) -> PoseGraph:
    """Read a g2o file of ``VERTEX_SE3:QUAT`` and ``EDGE_SE3:QUAT`` lines into a
    :class:`PoseGraph` (other tags are ignored, as g2o's own reader skips unknown types).
    Raises :class:`InputError` naming the file and line of a malformed one."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read graph file {path}: {exc}") from None
    graph = PoseGraph()
    meta: Optional[List[str]] = None
    kind_next = "odometry"
    pending_edges = []
    for number, raw in enumerate(text.splitlines(), start=1):
        where = f"{path}:{number}"
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            tokens = line[1:].split()
            if tokens[:2] == ["densevo", "keyframe"] and len(tokens) == 4:
                meta = tokens[2:]
            elif len(tokens) == 2 and tokens[0] == "densevo" and tokens[1] in EDGE_KINDS:
                kind_next = tokens[1]
            continue
        tokens = line.split()
        tag = tokens[0]
        if tag == "VERTEX_SE3:QUAT":
            if len(tokens) != 9:
                raise InputError(f"{where}: VERTEX_SE3:QUAT needs an id and 7 numbers")
            try:
                vid = int(tokens[1])
            except ValueError:
                raise InputError(f"{where}: vertex id must be an integer, got {tokens[1]!r}") from None
            T = _pose(_floats(tokens[2:], where), where)
            index, stamp = vid, float("nan")
            if meta is not None:
                try:
                    index, stamp = int(meta[0]), float(meta[1])
                except ValueError:
                    raise InputError(f"{where}: bad densevo keyframe comment before it") from None
            graph.add_keyframe(index, stamp, T, id=vid)
            meta = None
        elif tag == "EDGE_SE3:QUAT":
            if len(tokens) != 3 + 7 + 21:
                raise InputError(
                    f"{where}: EDGE_SE3:QUAT needs 2 ids, 7 pose numbers and 21 information "
                    f"values, got {len(tokens) - 1} fields"
                )
            try:
                i, j = int(tokens[1]), int(tokens[2])
            except ValueError:
                raise InputError(f"{where}: vertex ids must be integers") from None
            values = _floats(tokens[3:], where)
            T = _pose(values[:7], where)
            info = np.zeros((6, 6))
            info[_IU] = values[7:]
            info = info + np.triu(info, 1).T
            info = _D @ info @ _D
            try:
                covariance = np.linalg.inv(info)
            except np.linalg.LinAlgError:
                raise InputError(f"{where}: information matrix is singular") from None
            covariance = 0.5 * (covariance + covariance.T)
            pending_edges.append((where, Edge(j, i, T, covariance, kind_next)))
            kind_next = "odometry"
        else:
            kind_next = "odometry"
    for where, edge in pending_edges:
        try:
            graph.add_edge(edge)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    return graph
