"""Batch plans: which sequences to track with which configurations, and where to write.

A plan is a TOML (or JSON) file::

    sequences = ["/data/tum/rgbd_dataset_freiburg1_*", "/data/icl/living_room_0"]
    output = "results/sweep"        # one folder per job: <output>/<sequence>/<configuration>
    address = ""                    # "": a local Ray started by the command; "auto" or
                                    # "ray://host:10001": an existing cluster
    mode = "frame"                  # optional; like densevo run --mode
    threads = 1                     # threads of each job (the CPUs its Ray task asks for)
    max_frames = 300                # optional; like densevo run --max-frames
    camera = "fr1"                  # optional; like densevo run --camera
    num_cpus = 2                    # optional; CPUs of the local Ray (default: all)
    dataloader = "tum"              # optional; like densevo run --dataloader (default: chosen
                                    # from each input, as densevo run does)
    rgb_topic = "/camera/rgb/image_color"   # optional, ROS bags; also depth_topic and
                                    # camera_info_topic, like the densevo run flags
    prefetch = 0                    # optional; frames decoded ahead in a second thread, like
                                    # densevo run --prefetch (default 0; > 0 asks for one CPU more)
    frame_cache_mb = 2048           # optional; memory of a task for the decoded frames that the
                                    # jobs of one sequence share (0: every job decodes its own)

    [config]                        # the base configuration, as a densevo run --config file
    use_prior = true                # (or: config = "base.toml")
    [config.align]
    levels = 4

    [grid]                          # every combination of these values is one configuration
    weight = ["huber", "student_t"]
    "align.levels" = [3, 4]

Relative paths are taken from the plan file's folder. Every (sequence, configuration) pair is
one :class:`JobSpec`; a configuration is named after its grid values (``weight=huber,levels=3``,
or ``base`` without a grid). Jobs of the same input (:meth:`JobSpec.input_key`) can share its
decoded frames (see :mod:`densevo.batch.runner`).
"""

from __future__ import annotations

import glob
import itertools
import json
import math
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple

from ..io.config import read_config
from ..errors import InputError

__all__ = ["DEFAULT_FRAME_CACHE_MB", "JobSpec", "Plan", "format_value", "parse_grid_arg",
           "read_plan"]

_SECTIONS = ("align", "odometry")
_PLAN_KEYS = (
    "sequences", "output", "address", "mode", "threads", "max_frames", "camera", "depth_scale",
    "num_cpus", "config", "grid", "dataloader", "rgb_topic", "depth_topic", "camera_info_topic",
    "prefetch", "frame_cache_mb",
)
#: The input flags of densevo run that a plan may set for all its sequences.
INPUT_FLAGS = ("dataloader", "rgb_topic", "depth_topic", "camera_info_topic")
#: Memory (MiB) a task may hold for the decoded frames shared by the jobs of one sequence: 2 GiB
#: holds about 1400 frames of 640x480 colour and depth.
DEFAULT_FRAME_CACHE_MB = 2048
_GLOB_CHARS = re.compile(r"[*?\[]")
_UNSAFE = re.compile(r"[^A-Za-z0-9._=,+@-]")


@dataclass(frozen=True)
class JobSpec:
    """One job: one sequence tracked with one configuration.

    ``config`` is a complete ``densevo run --config`` mapping (the base configuration with the
    plan's ``mode`` and ``threads`` and this configuration's grid values applied), so the job's
    options are exactly those of ``densevo run SEQUENCE --config <config>``. Paths are absolute,
    so the spec means the same on every worker of a cluster (with shared storage).
    """

    sequence: str
    sequence_name: str
    config_name: str
    config: Dict[str, Any]
    folder: str
    camera: Optional[str] = None
    max_frames: Optional[int] = None
    dataloader: Optional[str] = None
    rgb_topic: Optional[str] = None
    depth_topic: Optional[str] = None
    camera_info_topic: Optional[str] = None
    prefetch: int = 0

    @property
    def threads(self) -> int:
        """Threads of the job's alignments."""
        align = self.config.get("align")
        value = align.get("threads") if isinstance(align, Mapping) else None
        value = self.config.get("threads", value)
        return int(value) if isinstance(value, int) and not isinstance(value, bool) else 1

    @property
    def cpus(self) -> int:
        """The CPUs the job's task asks Ray for: its alignment threads, and one more when it
        decodes frames ahead in a second thread (``prefetch`` > 0). Without prefetch a job
        decodes in its own thread and keeps exactly :attr:`threads` cores busy."""
        return self.threads + (1 if self.prefetch > 0 else 0)

    def input_flags(self) -> Dict[str, str]:
        """The dataloader flags that are set (``densevo run --dataloader`` etc.)."""
        return {name: getattr(self, name) for name in INPUT_FLAGS
                if getattr(self, name) is not None}

    def input_key(self) -> str:
        """What the decoded frames of the job depend on: the input and how it is read (not the
        configuration, camera or frame count). Jobs with equal keys read the same images."""
        key = {"sequence": self.sequence}
        key.update(self.input_flags())
        return json.dumps(key, sort_keys=True)

    def key(self) -> Dict[str, Any]:
        """What a finished job must have been run with to be skipped (JSON-ready). The
        prefetch is not part of it: it does not change the results."""
        key = {"sequence": self.sequence, "config": self.config, "camera": self.camera,
               "max_frames": self.max_frames}
        key.update(self.input_flags())
        return json.loads(json.dumps(key, sort_keys=True))


def format_value(value: Any) -> str:
    """A grid value as it appears in a configuration's name."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else str(value)
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value, separators=(",", ":"))
    return str(value)


def _safe_name(text: str) -> str:
    """A single path component: characters other than letters, digits and ``._=,+@-`` become
    ``_`` (no separators, no leading dot)."""
    name = _UNSAFE.sub("_", text)
    return ("_" + name[1:]) if name.startswith(".") else (name or "_")


def set_option(config: Dict[str, Any], key: str, value: Any) -> None:
    """Set option ``key`` (``name``, ``align.name`` or ``odometry.name``) in a config mapping,
    removing the same name from the other places so that exactly this value is read."""
    parts = key.split(".")
    if len(parts) == 2 and parts[0] in _SECTIONS:
        section, name = parts
    elif len(parts) == 1:
        section, name = None, parts[0]
    else:
        raise InputError(
            f"option {key!r}: expected NAME, align.NAME or odometry.NAME"
        )
    if not name:
        raise InputError(f"option {key!r}: empty name")
    config.pop(name, None)
    for s in _SECTIONS:
        sub = config.get(s)
        if isinstance(sub, dict):
            sub.pop(name, None)
    if section is None:
        config[name] = value
    else:
        sub = config.get(section)
        if not isinstance(sub, dict):
            sub = config[section] = {}
        sub[name] = value


def _flatten_grid(grid: Mapping[str, Any], prefix: str = "") -> List[Tuple[str, List[Any]]]:
    axes: List[Tuple[str, List[Any]]] = []
    for key, values in grid.items():
        name = f"{prefix}{key}"
        if isinstance(values, Mapping):
            axes += _flatten_grid(values, name + ".")
            continue
        if not isinstance(values, list) or not values:
            raise InputError(f"grid axis {name!r}: expected a non-empty list of values, "
                             f"got {values!r}")
        axes.append((name, list(values)))
    return axes


def parse_grid_arg(text: str) -> Tuple[str, List[Any]]:
    """``KEY=V1,V2,...`` of ``--grid``; each value is read as a TOML value when it is one
    (``3``, ``0.5``, ``true``, ``"a"``), else taken as a string (``huber``)."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key or not rest.strip():
        raise InputError(f"--grid {text!r}: expected KEY=V1,V2,... such as weight=huber,cauchy")
    values = [_scalar(v.strip()) for v in rest.split(",")]
    if any(v == "" for v in values):
        raise InputError(f"--grid {text!r}: empty value")
    return key, values


def _scalar(text: str) -> Any:
    if text in ("true", "false"):
        return text == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


@dataclass
class Plan:
    """Sequences (paths or glob patterns), a base configuration and grid axes, the run-wide
    options and the Ray address. :meth:`jobs` expands it."""

    sequences: List[str]
    output: Path = Path("densevo_batch")
    address: str = ""
    base: Dict[str, Any] = field(default_factory=dict)
    grid: List[Tuple[str, List[Any]]] = field(default_factory=list)
    mode: Optional[str] = None
    threads: Optional[int] = None
    depth_scale: Optional[float] = None
    max_frames: Optional[int] = None
    camera: Optional[str] = None
    num_cpus: Optional[int] = None
    dataloader: Optional[str] = None
    rgb_topic: Optional[str] = None
    depth_topic: Optional[str] = None
    camera_info_topic: Optional[str] = None
    prefetch: int = 0
    frame_cache_mb: int = DEFAULT_FRAME_CACHE_MB
    root: Path = Path(".")
    warnings: List[str] = field(default_factory=list)

    def _path(self, text: str) -> Path:
        p = Path(os.path.expanduser(text))
        return p if p.is_absolute() else self.root / p

    def sequence_paths(self) -> List[Path]:
        """The inputs, in plan order, patterns expanded (sorted), duplicates dropped. A pattern
        matches folders and the recordings ``densevo run`` reads (``.bag``, ``.db3``,
        ``.mcap``); one that matches none adds a note to :attr:`warnings`."""
        out: List[Path] = []
        seen = set()
        self.warnings = []
        for text in self.sequences:
            path = self._path(text)
            if _GLOB_CHARS.search(text):
                matches = [Path(m) for m in sorted(glob.glob(str(path))) if _is_input(Path(m))]
                if not matches:
                    self.warnings.append(f"sequence pattern {text!r} matched no folder "
                                         "or recording")
            else:
                # Kept even when missing: the job then fails with the loader's message.
                matches = [path]
            for m in matches:
                resolved = Path(os.path.abspath(m))
                if resolved not in seen:
                    seen.add(resolved)
                    out.append(resolved)
        return out

    def configurations(self) -> List[Tuple[str, Dict[str, Any]]]:
        """``(name, config mapping)`` of every combination of the grid values, in the order of
        the axes (the last varies fastest)."""
        base = json.loads(json.dumps(self.base))
        for key, value in (("mode", self.mode), ("align.threads", self.threads),
                           ("depth_scale", self.depth_scale)):
            if value is not None:
                set_option(base, key, value)
        if not self.grid:
            return [("base", base)]
        names = [k for k, _ in self.grid]
        out = []
        for combo in itertools.product(*(values for _, values in self.grid)):
            config = json.loads(json.dumps(base))
            for key, value in zip(names, combo):
                set_option(config, key, value)
            label = ",".join(f"{k}={format_value(v)}" for k, v in zip(names, combo))
            out.append((label, config))
        return out

    def output_dir(self) -> Path:
        """The output folder, absolute."""
        return Path(os.path.abspath(self._path(str(self.output))))

    def jobs(self) -> List[JobSpec]:
        """One :class:`JobSpec` per (sequence, configuration), sequences outer."""
        paths = self.sequence_paths()
        names = _sequence_names(paths)
        configs = self.configurations()
        folder_names = [_safe_name(n) for n, _ in configs]
        if len(set(folder_names)) != len(folder_names):
            raise InputError("two configurations of the grid have the same name: "
                             f"{', '.join(n for n, _ in configs)}")
        output = self.output_dir()
        jobs = []
        for path, seq_name in zip(paths, names):
            for (cfg_name, config), folder in zip(configs, folder_names):
                jobs.append(JobSpec(
                    sequence=str(path), sequence_name=seq_name, config_name=cfg_name,
                    config=config, folder=str(output / _safe_name(seq_name) / folder),
                    camera=self.camera, max_frames=self.max_frames,
                    dataloader=self.dataloader, rgb_topic=self.rgb_topic,
                    depth_topic=self.depth_topic, camera_info_topic=self.camera_info_topic,
                    prefetch=self.prefetch,
                ))
        return jobs


def _is_input(path: Path) -> bool:
    """A folder, or a file that a dataloader reads (a ROS or RealSense recording)."""
    from ..io.loaders.rosbag import looks_like_rosbag

    return path.is_dir() or looks_like_rosbag(path)


def _sequence_names(paths: Sequence[Path]) -> List[str]:
    """The folder names, with as many parent folders as it takes to tell equal names apart."""
    names = [p.name or str(p) for p in paths]
    depth = 1
    while len(set(names)) != len(names) and depth < 8:
        depth += 1
        names = ["_".join(p.parts[-depth:]).lstrip("/_") for p in paths]
    if len(set(names)) != len(names):
        names = [f"{n}-{i}" for i, n in enumerate(names)]
    return names


def _positive_int(value: Any, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise InputError(f"{what}: expected a positive integer, got {value!r}")
    return value


def read_plan(path: Any) -> Plan:
    """A :class:`Plan` from a TOML (or ``.json``) file; errors name the file and key."""
    p = Path(path)
    data = read_config(p)
    where = f"plan {p}"
    unknown = sorted(set(data) - set(_PLAN_KEYS))
    if unknown:
        raise InputError(f"{where}: unknown key {unknown[0]!r} (known: {', '.join(_PLAN_KEYS)})")
    root = Path(os.path.abspath(p.parent))
    sequences = data.get("sequences")
    if isinstance(sequences, str):
        sequences = [sequences]
    if not isinstance(sequences, list) or not sequences or not all(
        isinstance(s, str) and s for s in sequences
    ):
        raise InputError(f"{where}: 'sequences' must be a non-empty list of paths or patterns")
    config = data.get("config", {})
    if isinstance(config, str):
        config_path = Path(os.path.expanduser(config))
        config = read_config(config_path if config_path.is_absolute() else root / config_path)
    if not isinstance(config, dict):
        raise InputError(f"{where}: 'config' must be a table of options or a config file path")
    grid = data.get("grid", {})
    if not isinstance(grid, dict):
        raise InputError(f"{where}: 'grid' must be a table of option = [values]")
    plan = Plan(sequences=list(sequences), base=config, root=root)
    try:
        plan.grid = _flatten_grid(grid)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None
    for key in ("output", "address", "mode", "camera") + INPUT_FLAGS:
        if key in data:
            if not isinstance(data[key], str):
                raise InputError(f"{where}: {key!r} must be a string, got {data[key]!r}")
            setattr(plan, key, Path(data[key]) if key == "output" else data[key])
    for key in ("threads", "max_frames", "num_cpus"):
        if key in data:
            setattr(plan, key, _positive_int(data[key], f"{where}: {key}"))
    if plan.dataloader is not None:
        from ..io.loaders import LOADERS

        if plan.dataloader not in LOADERS:
            raise InputError(f"{where}: dataloader {plan.dataloader!r}: expected one of "
                             f"{', '.join(LOADERS)}")
    if "prefetch" in data:
        value = data["prefetch"]
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise InputError(f"{where}: prefetch: expected an integer >= 0, got {value!r}")
        plan.prefetch = value
    if "frame_cache_mb" in data:
        value = data["frame_cache_mb"]
        if isinstance(value, bool) or not isinstance(value, int) or value < 0:
            raise InputError(f"{where}: frame_cache_mb: expected an integer >= 0, got {value!r}")
        plan.frame_cache_mb = value
    if "depth_scale" in data:
        value = data["depth_scale"]
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not value > 0:
            raise InputError(f"{where}: depth_scale: expected a positive number, got {value!r}")
        plan.depth_scale = float(value)
    return plan
