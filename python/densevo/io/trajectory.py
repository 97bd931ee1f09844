"""Camera trajectories and their TUM text format.

A :class:`Trajectory` holds ``N`` time-stamped poses ``T_world_cam`` (4x4, maps camera points into
the world frame), the same convention as TUM's ``groundtruth.txt``. The text format, from
https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats, is one pose per line::

    timestamp tx ty tz qx qy qz qw

with the translation of the camera's optical centre in the world frame and the orientation as a
unit quaternion in (x, y, z, w) order. Lines starting with ``#`` are comments.

Quaternions here are always (x, y, z, w) arrays, Hamilton convention, active rotation: the
rotation matrix of ``q`` maps camera-frame vectors into the world frame.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Optional, Sequence

import numpy as np

from .._closing import Closing
from ..errors import InputError
from ._text import PathLike, iter_records, parse_float

__all__ = [
    "Trajectory",
    "TrajectoryWriter",
    "quaternion_to_rotation",
    "read_trajectory",
    "rotation_to_quaternion",
    "write_trajectory",
]

_HEADER = "# timestamp tx ty tz qx qy qz qw\n"
# Tolerance on |R^T R - I| for matrices accepted as rotations when writing. Poses accumulated over
# many frames drift from orthonormality by ~1e-12; anything near 1e-6 is a caller's bug.
_ORTHONORMAL_TOL = 1e-6


def _quaternion_norm(q: np.ndarray) -> np.ndarray:
    """``|q|`` along the last axis without overflow or underflow in the squares: the largest
    component is factored out first (``|q| = m |q / m|``)."""
    m = np.max(np.abs(q), axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        scaled = np.where(m > 0, q / np.where(m > 0, m, 1.0), 0.0)
    return m * np.linalg.norm(scaled, axis=-1, keepdims=True)


def quaternion_to_rotation(q_xyzw: np.ndarray) -> np.ndarray:
    """Rotation matrices of quaternions given as ``(..., 4)`` arrays in (x, y, z, w) order.

    The input is normalised first, so any non-zero scaling of a unit quaternion gives the same
    matrix; ``q`` and ``-q`` give the same matrix. A zero (or non-finite) quaternion raises
    :class:`InputError`.
    """
    q = np.asarray(q_xyzw, dtype=np.float64)
    if q.shape[-1:] != (4,):
        raise InputError(f"quaternion array must have shape (..., 4), got {q.shape}")
    if not np.all(np.isfinite(q)):
        raise InputError("quaternion must be finite")
    if np.any(_quaternion_norm(q) < 1e-12):
        raise InputError("quaternion must be non-zero (cannot normalise a zero quaternion)")
    # Dividing by the largest component first keeps huge and tiny (but valid) quaternions from
    # overflowing or underflowing on the way to the unit quaternion.
    u = q / np.max(np.abs(q), axis=-1, keepdims=True)
    x, y, z, w = np.moveaxis(u / np.linalg.norm(u, axis=-1, keepdims=True), -1, 0)
    # Standard unit-quaternion rotation matrix, written with products of pairs so that it stays
    # exactly orthonormal up to rounding for a unit input.
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1.0 - 2.0 * (yy + zz)
    R[..., 0, 1] = 2.0 * (xy - wz)
    R[..., 0, 2] = 2.0 * (xz + wy)
    R[..., 1, 0] = 2.0 * (xy + wz)
    R[..., 1, 1] = 1.0 - 2.0 * (xx + zz)
    R[..., 1, 2] = 2.0 * (yz - wx)
    R[..., 2, 0] = 2.0 * (xz - wy)
    R[..., 2, 1] = 2.0 * (yz + wx)
    R[..., 2, 2] = 1.0 - 2.0 * (xx + yy)
    return R


def rotation_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Unit quaternions (x, y, z, w) of rotation matrices given as ``(..., 3, 3)`` arrays.

    Uses Shepperd's method (S. W. Shepperd, "Quaternion from rotation matrix", J. Guidance and
    Control 1(3), 1978): of the four expressions 4w^2 = 1 + tr R, 4x^2 = 1 + R00 - R11 - R22, ...
    the largest is used to obtain one component by a square root and the other three from
    off-diagonal sums/differences divided by it. This never divides by a small number, so it stays
    accurate near 180-degree rotations where the naive ``w = sqrt(1 + tr R) / 2`` route fails.
    The result is normalised and has ``w >= 0`` (the sign of a quaternion is arbitrary).
    """
    R = np.asarray(R, dtype=np.float64)
    if R.shape[-2:] != (3, 3):
        raise InputError(f"rotation array must have shape (..., 3, 3), got {R.shape}")
    if not np.all(np.isfinite(R)):
        raise InputError("rotation matrix must be finite")
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    # For a unit quaternion these are 4w^2, 4x^2, 4y^2 and 4z^2 respectively.
    cand = np.stack(
        [
            1.0 + r00 + r11 + r22,
            1.0 + r00 - r11 - r22,
            1.0 - r00 + r11 - r22,
            1.0 - r00 - r11 + r22,
        ],
        axis=-1,
    )
    choice = np.argmax(cand, axis=-1)
    # s = 2 sqrt(candidate) = 4 |largest component|. The four candidates sum to 4, so the largest
    # is at least 1 and s >= 2: the divisions below are well conditioned.
    s = 2.0 * np.sqrt(np.maximum(np.take_along_axis(cand, choice[..., None], -1)[..., 0], 0.0))
    q = np.empty(R.shape[:-2] + (4,))
    x, y, z, w = (q[..., k] for k in range(4))  # views into q

    m = choice == 0  # w largest
    w[m] = 0.25 * s[m]
    x[m] = (r21[m] - r12[m]) / s[m]
    y[m] = (r02[m] - r20[m]) / s[m]
    z[m] = (r10[m] - r01[m]) / s[m]

    m = choice == 1  # x largest
    x[m] = 0.25 * s[m]
    w[m] = (r21[m] - r12[m]) / s[m]
    y[m] = (r01[m] + r10[m]) / s[m]
    z[m] = (r02[m] + r20[m]) / s[m]

    m = choice == 2  # y largest
    y[m] = 0.25 * s[m]
    w[m] = (r02[m] - r20[m]) / s[m]
    x[m] = (r01[m] + r10[m]) / s[m]
    z[m] = (r12[m] + r21[m]) / s[m]

    m = choice == 3  # z largest
    z[m] = 0.25 * s[m]
    w[m] = (r10[m] - r01[m]) / s[m]
    x[m] = (r02[m] + r20[m]) / s[m]
    y[m] = (r12[m] + r21[m]) / s[m]

    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q *= np.where(q[..., 3:4] < 0.0, -1.0, 1.0)
    return q


@dataclass
class Trajectory:
    """Time-stamped camera poses.

    Attributes:
        timestamps: ``(N,)`` float64, seconds (TUM stamps are Unix time).
        poses: ``(N, 4, 4)`` float64, ``T_world_cam`` for each stamp.

    Construction converts both to float64 arrays and checks shapes and finiteness
    (:class:`InputError` otherwise). Stamps need not be sorted; the metrics associate by time.
    """

    timestamps: np.ndarray
    poses: np.ndarray

    def __post_init__(self) -> None:
        self.timestamps = np.array(self.timestamps, dtype=np.float64).reshape(-1)
        poses = np.array(self.poses, dtype=np.float64)
        if poses.size == 0 and self.timestamps.size == 0:
            poses = poses.reshape(0, 4, 4)
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise InputError(f"Trajectory.poses must have shape (N, 4, 4), got {poses.shape}")
        if poses.shape[0] != self.timestamps.shape[0]:
            raise InputError(
                f"Trajectory has {self.timestamps.shape[0]} timestamps but {poses.shape[0]} poses"
            )
        if not (np.all(np.isfinite(self.timestamps)) and np.all(np.isfinite(poses))):
            raise InputError("Trajectory timestamps and poses must be finite")
        self.poses = poses

    def __len__(self) -> int:
        return int(self.timestamps.shape[0])

    @property
    def positions(self) -> np.ndarray:
        """``(N, 3)`` camera positions in the world frame (translation of ``T_world_cam``)."""
        return self.poses[:, :3, 3]

    @property
    def rotations(self) -> np.ndarray:
        """``(N, 3, 3)`` rotations ``R_world_cam``."""
        return self.poses[:, :3, :3]

    @property
    def quaternions(self) -> np.ndarray:
        """``(N, 4)`` unit quaternions (x, y, z, w) of the rotations, ``w >= 0``."""
        return rotation_to_quaternion(self.rotations)

    @classmethod
    def from_tum(
        cls, timestamps: np.ndarray, t_xyz: np.ndarray, q_xyzw: np.ndarray
    ) -> "Trajectory":
        """Build from TUM columns: stamps ``(N,)``, translations ``(N,3)``, quaternions ``(N,4)``
        in (x, y, z, w) order (normalised here)."""
        t_xyz = np.asarray(t_xyz, dtype=np.float64).reshape(-1, 3)
        poses = np.tile(np.eye(4), (t_xyz.shape[0], 1, 1))
        poses[:, :3, :3] = quaternion_to_rotation(
            np.asarray(q_xyzw, dtype=np.float64).reshape(-1, 4)
        )
        poses[:, :3, 3] = t_xyz
        return cls(timestamps, poses)

    def subset(self, indices: Sequence[int]) -> "Trajectory":
        """The poses at ``indices`` (any integer index array), as a new trajectory."""
        idx = np.asarray(indices, dtype=np.intp)
        return Trajectory(self.timestamps[idx], self.poses[idx])

    def transformed(self, T_new_world: np.ndarray) -> "Trajectory":
        """The trajectory in another world frame: ``T_new_cam = T_new_world @ T_world_cam``."""
        T = np.asarray(T_new_world, dtype=np.float64)
        if T.shape != (4, 4):
            raise InputError(f"T_new_world must be 4x4, got shape {T.shape}")
        return Trajectory(self.timestamps.copy(), T @ self.poses)


def read_trajectory(path: PathLike, allow_empty: bool = False) -> Trajectory:
    """Read a TUM trajectory file (``timestamp tx ty tz qx qy qz qw`` per line).

    Fields may be separated by spaces, tabs or commas; ``#`` lines and blank lines are skipped.
    Quaternions are normalised; a zero quaternion, a non-numeric or non-finite field or a line
    with other than 8 fields raises :class:`InputError` naming ``file:line``. A file without any
    pose raises too unless ``allow_empty``.
    """
    stamps, trans, quats = [], [], []
    names = ("timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw")
    for number, fields in iter_records(path, "trajectory file"):
        where = f"{path}:{number}"
        if len(fields) != 8:
            raise InputError(
                f"{where}: expected 8 fields 'timestamp tx ty tz qx qy qz qw', got {len(fields)}"
            )
        values = [parse_float(tok, where, name) for tok, name in zip(fields, names)]
        q = values[4:]
        if float(_quaternion_norm(np.array(q))[0]) < 1e-12:
            raise InputError(f"{where}: quaternion (qx qy qz qw) must be non-zero")
        stamps.append(values[0])
        trans.append(values[1:4])
        quats.append(q)
    if not stamps:
        if allow_empty:
            return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
        raise InputError(f"{path}: trajectory file contains no poses")
    return Trajectory.from_tum(np.array(stamps), np.array(trans), np.array(quats))


def _format_pose(timestamp: float, T: np.ndarray) -> str:
    """One TUM line. ``repr`` of a float is the shortest string that reads back bit-exactly
    (at most 17 significant digits), so stamps and poses survive a write/read round trip."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise InputError(f"pose must be a 4x4 matrix, got shape {T.shape}")
    if not (math.isfinite(float(timestamp)) and np.all(np.isfinite(T))):
        raise InputError(f"pose at timestamp {timestamp!r} must be finite")
    R = T[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > _ORTHONORMAL_TOL or np.linalg.det(R) <= 0.0:
        raise InputError(f"pose at timestamp {timestamp!r}: upper-left 3x3 block is not a rotation")
    q = rotation_to_quaternion(R)
    values = [float(timestamp), *T[:3, 3].tolist(), *q.tolist()]
    return " ".join(repr(float(v)) for v in values) + "\n"


def write_trajectory(path: PathLike, traj: Trajectory) -> None:
    """Write ``traj`` as a TUM trajectory file (with a ``#`` header line), replacing ``path``."""
    lines = [_format_pose(t, T) for t, T in zip(traj.timestamps, traj.poses)]
    p = Path(path)
    try:
        with open(p, "w", encoding="utf-8") as f:
            f.write(_HEADER)
            f.writelines(lines)
    except OSError as exc:
        raise InputError(f"cannot write trajectory file {p}: {exc.strerror or exc}") from None


class TrajectoryWriter(Closing):
    """Write poses to a TUM trajectory file one at a time, as they are estimated.

    Each :meth:`write` appends one complete line and flushes it, so a run that is interrupted
    (Ctrl-C, crash) leaves a valid file holding every pose written so far. The file is created
    (truncated) with a header line when the writer is constructed. Use as a context manager::

        with TrajectoryWriter("out.txt") as w:
            for t, T_world_cam in poses:
                w.write(t, T_world_cam)
    """

    def __init__(self, path: PathLike) -> None:
        self.path = Path(path)
        self.count = 0
        try:
            self._file: Optional[IO[str]] = open(self.path, "w", encoding="utf-8")
        except OSError as exc:
            raise InputError(
                f"cannot write trajectory file {self.path}: {exc.strerror or exc}"
            ) from None
        self._file.write(_HEADER)
        self._file.flush()

    def write(self, timestamp: float, T_world_cam: np.ndarray) -> None:
        """Append the pose ``T_world_cam`` (4x4) at ``timestamp`` and flush the line."""
        if self._file is None:
            raise InputError(f"TrajectoryWriter for {self.path} is already closed")
        self._file.write(_format_pose(timestamp, T_world_cam))
        self._file.flush()
        self.count += 1

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None
