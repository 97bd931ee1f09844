"""Resume files of a run: the per-frame sidecar ``<trajectory>.frames.csv`` and the check that an
interrupted run can be continued.

One CSV row per tracked frame, flushed as it is written::

    # densevo frames v1 {"sequence": ..., "camera": [...], "options": {...}}
    index,timestamp,status,ok,iterations,ms,keyframe,reference,entropy_ratio,gain,offset,brightness,c00,...,c55,T00,...,T23

``gain``, ``offset`` and ``brightness`` are the affine brightness of the frame against its
reference and its status (:class:`densevo.odometry.FrameResult`); files written before these
columns existed are read with gain 1, offset 0 and brightness ``off``. ``c..`` are the 21 upper-triangle entries of the 6x6 covariance (row by row, ``[v; w]`` order),
``T..`` the first three rows of ``T_world_cam``. Floats are written with ``repr`` (the shortest
text that reads back to the same double), so a resumed run restores poses and covariances
exactly, which the TUM trajectory file (a rounded quaternion per pose) cannot. The first line
records the settings of the run (:func:`run_settings`) so a resume with other settings is
refused (:func:`load_resume_state`).

Rows are :class:`densevo.odometry.FrameResult` objects (imported when needed: this module does
not load the extension).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, Dict, List, Optional, Tuple

import numpy as np

from ..errors import InputError
from .trajectory import Trajectory, TrajectoryWriter, read_trajectory

if TYPE_CHECKING:  # pragma: no cover
    from ..odometry import FrameResult
    from .camera_presets import CameraSpec
    from .tum import TumSequence

__all__ = [
    "COLUMNS",
    "MAGIC",
    "FramesWriter",
    "format_row",
    "load_resume_state",
    "open_outputs",
    "read_frames",
    "run_settings",
    "sidecar_path",
]


MAGIC = "# densevo frames v1 "
_UPPER = [(i, j) for i in range(6) for j in range(i, 6)]
COV_COLUMNS = [f"c{i}{j}" for i, j in _UPPER]
POSE_COLUMNS = [f"T{i}{j}" for i in range(3) for j in range(4)]
_HEAD = ["index", "timestamp", "status", "ok", "iterations", "ms", "keyframe", "reference", "entropy_ratio"]
BRIGHTNESS_COLUMNS = ["gain", "offset", "brightness"]
COLUMNS = [*_HEAD, *BRIGHTNESS_COLUMNS, *COV_COLUMNS, *POSE_COLUMNS]
#: The columns before the brightness ones were added (still read).
COLUMNS_WITHOUT_BRIGHTNESS = [*_HEAD, *COV_COLUMNS, *POSE_COLUMNS]


def sidecar_path(trajectory_path: Path) -> Path:
    """``<trajectory>.frames.csv`` next to the trajectory file."""
    return trajectory_path.with_name(trajectory_path.name + ".frames.csv")


def format_row(r: FrameResult) -> str:
    cov = np.asarray(r.covariance, dtype=np.float64)
    T = np.asarray(r.T_world_cam, dtype=np.float64)
    values: List[str] = [
        str(int(r.index)), repr(float(r.timestamp)), r.status, "1" if r.ok else "0",
        str(int(r.iterations)), f"{r.ms:.3f}", "1" if r.keyframe else "0",
        str(int(r.reference_index)), repr(float(r.entropy_ratio)),
        repr(float(r.gain)), repr(float(r.offset)), r.brightness,
    ]
    values += [repr(float(cov[i, j])) for i, j in _UPPER]
    values += [repr(float(T[i, j])) for i in range(3) for j in range(4)]
    return ",".join(values) + "\n"


class FramesWriter:
    """Writes the sidecar; each row is flushed so an interrupted run leaves complete rows."""

    def __init__(self, path: Path, settings: Dict[str, Any]) -> None:
        self.path = Path(path)
        try:
            self._file: Optional[IO[str]] = open(self.path, "w", encoding="utf-8", newline="\n")
        except OSError as exc:
            raise InputError(
                f"cannot write frames file {self.path}: {exc.strerror or exc}"
            ) from None
        self._file.write(MAGIC + json.dumps(settings, sort_keys=True) + "\n")
        self._file.write(",".join(COLUMNS) + "\n")
        self._file.flush()

    def write(self, result: FrameResult) -> None:
        if self._file is None:
            raise InputError(f"frames file {self.path} is already closed")
        self._file.write(format_row(result))
        self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def __enter__(self) -> "FramesWriter":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _parse_row(fields: List[str], where: str, brightness_columns: bool = True) -> FrameResult:
    columns = COLUMNS if brightness_columns else COLUMNS_WITHOUT_BRIGHTNESS
    if len(fields) != len(columns):
        raise InputError(f"{where}: expected {len(columns)} fields, got {len(fields)}")
    gain, offset, brightness = 1.0, 0.0, "off"
    if brightness_columns:
        k = len(_HEAD)
        try:
            gain, offset = float(fields[k]), float(fields[k + 1])
        except ValueError as exc:
            raise InputError(f"{where}: malformed value ({exc})") from None
        brightness = fields[k + 2]
        fields = fields[:k] + fields[k + 3:]
    try:
        index = int(fields[0])
        timestamp = float(fields[1])
        status = fields[2]
        ok = fields[3] == "1"
        iterations = int(fields[4])
        ms = float(fields[5])
        keyframe = fields[6] == "1"
        reference = int(fields[7])
        ratio = float(fields[8])
        numbers = [float(x) for x in fields[9:]]
    except ValueError as exc:
        raise InputError(f"{where}: malformed value ({exc})") from None
    if fields[3] not in ("0", "1") or fields[6] not in ("0", "1"):
        raise InputError(f"{where}: ok and keyframe must be 0 or 1")
    cov = np.zeros((6, 6))
    for (i, j), value in zip(_UPPER, numbers[:21]):
        cov[i, j] = cov[j, i] = value
    T = np.eye(4)
    T[:3, :] = np.array(numbers[21:], dtype=np.float64).reshape(3, 4)
    if not (math.isfinite(timestamp) and np.all(np.isfinite(T))):
        raise InputError(f"{where}: timestamp and pose must be finite")
    from ..odometry import FrameResult

    return FrameResult(
        index=index, timestamp=timestamp, T_world_cam=T, T_cur_ref=np.full((4, 4), np.nan),
        covariance=cov, status=status, ok=ok, iterations=iterations, keyframe=keyframe, ms=ms,
        reference_index=reference, entropy_ratio=ratio, gain=gain, offset=offset, brightness=brightness,
    )


def read_frames(path: Path) -> Tuple[Dict[str, Any], List[FrameResult]]:
    """Settings and rows of a sidecar. An unterminated last line (a write cut short by a crash)
    is ignored; any other malformed line raises :class:`InputError` naming ``file:line``.
    The restored results have ``T_cur_ref`` NaN (it is not stored)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise InputError(f"frames file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read frames file {p}: {exc}") from None
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    lines = text.splitlines()
    if len(lines) < 2 or not lines[0].startswith(MAGIC):
        raise InputError(f"{p}: not a densevo frames file (missing '{MAGIC.strip()}' header)")
    try:
        settings = json.loads(lines[0][len(MAGIC):])
    except json.JSONDecodeError as exc:
        raise InputError(f"{p}:1: malformed settings ({exc})") from None
    except RecursionError:
        raise InputError(f"{p}:1: malformed settings (nested too deeply)") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise InputError(f"{p}:1: malformed settings ({exc})") from None
    header = lines[1].split(",")
    if header not in (COLUMNS, COLUMNS_WITHOUT_BRIGHTNESS):
        raise InputError(f"{p}:2: unexpected column names")
    with_brightness = header == COLUMNS
    results = []
    for number, line in enumerate(lines[2:], start=3):
        if line.strip():
            results.append(_parse_row(line.split(","), f"{p}:{number}", with_brightness))
    for a, b in zip(results, results[1:]):
        if b.index <= a.index:
            raise InputError(f"{p}: frame indices must increase ({a.index} then {b.index})")
    return settings, results


# ------------------------------------------------------------------------------------------------
# resuming


def run_settings(sequence: "TumSequence", camera: "CameraSpec", options: Any) -> Dict:
    """What must not change between an interrupted run and its resumption (JSON-ready):
    the sequence folder, the camera and the :class:`densevo.OdometryOptions`. The thread count
    is left out: it does not change the estimate."""
    from .camera_file import camera_list

    opts = options.to_dict()
    opts["align"].pop("threads", None)
    settings = {"sequence": str(sequence.root), "camera": camera_list(camera), "options": opts}
    return json.loads(json.dumps(settings))


def _differences(old: Any, new: Any, prefix: str = "") -> List[str]:
    if isinstance(old, dict) and isinstance(new, dict):
        out: List[str] = []
        for key in sorted(set(old) | set(new)):
            out += _differences(old.get(key), new.get(key), f"{prefix}{key}.")
        return out
    return [] if old == new else [f"{prefix[:-1]} ({old!r} -> {new!r})"]


def _read_trajectory_lenient(path: Path) -> Trajectory:
    """The trajectory file without an unterminated last line (cut short by a crash)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read trajectory {path}: {exc}") from None
    if text.endswith("\n") or not text:
        return read_trajectory(path, allow_empty=True)
    with tempfile.TemporaryDirectory(prefix="densevo_resume_") as tmp:
        copy = Path(tmp) / path.name
        copy.write_text(text[: text.rfind("\n") + 1], encoding="utf-8")
        return read_trajectory(copy, allow_empty=True)


def load_resume_state(
    traj_path: Path, frames_path: Path, settings: Dict
) -> Tuple[List["FrameResult"], Optional[str]]:
    """The results written by an earlier run, checked against its files and settings.
    Returns ``(history, note)``; an empty history means "start from the beginning"."""
    if not frames_path.exists():
        if traj_path.exists():
            raise InputError(
                f"cannot resume: {traj_path} has no frames file {frames_path} (it holds the "
                "exact poses needed to continue); run without --resume to start over"
            )
        return [], f"nothing to resume at {traj_path}; starting from the first frame"
    stored, history = read_frames(frames_path)
    diffs = _differences(stored, settings)
    if diffs:
        raise InputError(
            f"cannot resume: {frames_path} was written with other settings: "
            + "; ".join(diffs[:3]) + ("; ..." if len(diffs) > 3 else "")
        )
    if not history:
        return [], None
    if not traj_path.exists():
        raise InputError(f"cannot resume: trajectory {traj_path} not found")
    written = _read_trajectory_lenient(traj_path)
    n = len(history)
    if len(written) < n or any(
        abs(a - r.timestamp) > 1e-6 for a, r in zip(written.timestamps[:n], history)
    ):
        raise InputError(
            f"cannot resume: {traj_path} ({len(written)} poses) does not match {frames_path} "
            f"({n} frames)"
        )
    return history, None


def open_outputs(
    traj_path: Path, frames_path: Path, settings: Dict, history: List["FrameResult"]
) -> Tuple[TrajectoryWriter, FramesWriter]:
    """Writers for both files, holding ``history`` already. For a resume, the files are rebuilt
    from the exact history in temporary files that then replace the old ones, so the two files
    agree line for line and an interruption during the rewrite loses nothing."""
    if not history:
        return TrajectoryWriter(traj_path), FramesWriter(frames_path, settings)
    tmp_traj = traj_path.with_name(traj_path.name + ".resume.tmp")
    tmp_frames = frames_path.with_name(frames_path.name + ".resume.tmp")
    traj = TrajectoryWriter(tmp_traj)
    frames = FramesWriter(tmp_frames, settings)
    for r in history:
        traj.write(r.timestamp, r.T_world_cam)
        frames.write(r)
    # The open descriptors follow the renamed files, so appending goes on in place.
    os.replace(tmp_traj, traj_path)
    os.replace(tmp_frames, frames_path)
    traj.path, frames.path = traj_path, frames_path
    return traj, frames
