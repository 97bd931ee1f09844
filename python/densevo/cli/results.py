"""The results folder of ``densevo run`` and the TOML form of its options.

Without ``-o``, a run writes everything into ``results/<sequence>_<YYYYmmdd_HHMMSS>/`` below the
current folder, and ``results/latest`` links to the newest such folder::

    trajectory.txt              TUM format (timestamp tx ty tz qx qy qz qw), written as it goes
    trajectory.txt.frames.csv   per-frame data (status, iterations, covariance, ...)
    trajectory.npy              (N, 4, 4) T_world_cam
    timestamps.npy              (N,) seconds
    options.toml                the options of the run (``densevo run --config`` reads it back)
    metrics.json                ATE / RPE (with ground truth), frames, failures, fps
    trajectory.png, trajectory_errors.png   the plots
"""

from __future__ import annotations

import json
import math
import os
import re
import time
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional

import numpy as np

from ..errors import InputError
from ..io import read_trajectory

__all__ = ["TRAJECTORY_NAME", "config_dict", "dump_toml", "latest_folder", "new_results_folder",
           "write_results"]

TRAJECTORY_NAME = "trajectory.txt"
_SAFE = re.compile(r"[^A-Za-z0-9._-]+")


def new_results_folder(base: Path, sequence_name: str, now: Optional[float] = None) -> Path:
    """Create ``base/<sequence>_<YYYYmmdd_HHMMSS>`` (with ``_2``, ``_3``, ... when two runs start
    in the same second) and point ``base/latest`` at it. Returns the new folder."""
    stamp = time.strftime("%Y%m%d_%H%M%S", time.localtime(time.time() if now is None else now))
    name = _SAFE.sub("_", sequence_name).strip("._") or "sequence"
    base.mkdir(parents=True, exist_ok=True)
    folder = base / f"{name}_{stamp}"
    k = 2
    while True:
        try:
            folder.mkdir()
            break
        except FileExistsError:
            folder = base / f"{name}_{stamp}_{k}"
            k += 1
    _point_latest(base, folder)
    return folder


def _point_latest(base: Path, folder: Path) -> None:
    """Replace ``base/latest`` by a relative link to ``folder`` (atomically where links exist)."""
    link = base / "latest"
    tmp = base / f".latest.{os.getpid()}"
    try:
        if tmp.is_symlink() or tmp.exists():
            tmp.unlink()
        os.symlink(folder.name, tmp, target_is_directory=True)
        os.replace(tmp, link)
    except OSError:
        # A file system without links: the newest folder is still the last by name.
        pass


def latest_folder(base: Path) -> Optional[Path]:
    """The folder ``base/latest`` links to, or ``None``."""
    link = base / "latest"
    return link.resolve() if link.is_symlink() and link.resolve().is_dir() else None


# ------------------------------------------------------------------------------------------------
# TOML


def config_dict(options: Any) -> Dict[str, Any]:
    """``options.to_dict()`` as a config file holds it: without ``align.prior_information``,
    which the odometry derives from its own ``prior_information`` and ``use_prior`` (a config
    key of that name always sets the odometry's)."""
    values = options.to_dict()
    values["align"] = {k: v for k, v in values["align"].items() if k != "prior_information"}
    return values


def _toml_key(key: str) -> str:
    return key if re.fullmatch(r"[A-Za-z0-9_-]+", key) else json.dumps(key)


def _toml_value(value: Any, where: str) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)  # shortest text that reads back as the same double
    if isinstance(value, str):
        return json.dumps(value)  # a TOML basic string is a JSON string for these contents
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v, where) for v in value) + "]"
    raise InputError(f"{where}: cannot write {type(value).__name__} as TOML")


def dump_toml(values: Mapping[str, Any], header: str = "") -> str:
    """A mapping of scalars, lists and (one level of) tables as TOML text; floats keep every
    bit (``repr``), so reading the text back gives equal values."""
    lines: List[str] = [f"# {line}" for line in header.splitlines()]
    tables = []
    for key, value in values.items():
        if isinstance(value, Mapping):
            tables.append((key, value))
        else:
            lines.append(f"{_toml_key(key)} = {_toml_value(value, key)}")
    for key, table in tables:
        lines += ["", f"[{_toml_key(key)}]"]
        for k, v in table.items():
            if isinstance(v, Mapping):
                raise InputError(f"{key}.{k}: nested tables are not written")
            lines.append(f"{_toml_key(k)} = {_toml_value(v, f'{key}.{k}')}")
    return "\n".join(lines) + "\n"


# ------------------------------------------------------------------------------------------------
# the files of a finished run


def write_results(folder: Path, traj_path: Path, options: Any,
                  summary: Mapping[str, Any]) -> Dict[str, str]:
    """Write ``trajectory.npy``, ``timestamps.npy``, ``options.toml`` and ``metrics.json`` into
    ``folder`` beside the trajectory. Returns ``{kind: path}`` of the files written."""
    written: Dict[str, str] = {}
    estimate = read_trajectory(traj_path, allow_empty=True)
    poses = np.asarray(estimate.poses, dtype=np.float64).reshape(-1, 4, 4)
    np.save(folder / "trajectory.npy", poses)
    np.save(folder / "timestamps.npy", np.asarray(estimate.timestamps, dtype=np.float64))
    written["poses"] = str(folder / "trajectory.npy")
    (folder / "options.toml").write_text(
        dump_toml(config_dict(options),
                  "densevo run options (densevo run --config reads this file)"),
        encoding="utf-8")
    written["options"] = str(folder / "options.toml")
    keys = ("sequence", "dataloader", "frames", "total", "failures", "skipped", "keyframes",
            "fps", "seconds", "median_ms_per_frame", "has_groundtruth")
    metrics = {k: summary[k] for k in keys if k in summary}
    metrics.update({k: v for k, v in summary.items() if k.startswith(("ate_", "rpe_"))})
    (folder / "metrics.json").write_text(json.dumps(metrics, indent=2, allow_nan=False) + "\n",
                                         encoding="utf-8")
    written["metrics"] = str(folder / "metrics.json")
    return written
