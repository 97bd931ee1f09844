"""Benchmark sequences: the real TUM fr1 snippet (raw and undistorted) and synthetic ones.

Every sequence is a TUM RGB-D folder with a ground-truth trajectory. Synthetic sequences are
rendered once by :func:`densevo.synth.write_sequence` into the work folder and reused while their
parameters (frames, motion, flags, seed) are unchanged; a ``bench_sequence.json`` written last
marks a folder as complete, so an interrupted render is redone rather than half used.

Camera handling, which the tables rely on:

* ``fr1_xyz``: the raw Kinect images. densevo receives the fr1 intrinsics *with* their
  plumb-bob distortion (it undistorts internally); the peers have no distortion model and get
  the same intrinsics as a plain pinhole, which is what using them on raw TUM data means.
* ``fr1_xyz_undist``: the same frames undistorted once with densevo's camera model (each colour
  channel and the depth through :class:`densevo.RgbdFrame`), stored as 8-bit RGB and 16-bit
  depth; every method, densevo included, gets the pinhole intrinsics. Comparing the two rows of
  a peer separates the gain of modelling the lens from the quality of the tracker.
* ``fr1_rpy``: full TUM fr1/rpy (723 frames, fast hand-held rotation), raw images, handled as
  ``fr1_xyz``. It is not shipped: it is used when ``$DENSEVO_FR1_RPY`` names its folder or
  ``$DENSEVO_DATA/rgbd_dataset_freiburg1_rpy`` exists, and is then part of the default run.
* synthetic: pinhole images rendered with the intrinsics of their ``camera.txt``; the variants
  of ``synth_slow`` are rendered with smooth, edge-free textures (``texture="smooth"``), with
  the albedo contrast of every surface times 0.3 (``contrast=0.3``), and with a new exposure
  every frame (``brightness_change="flicker"``, listed in ``exposure.txt``).
"""

from __future__ import annotations

import json
import os
import shutil
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

REPO = Path(__file__).resolve().parents[1]

#: The real Kinect snippet shipped with the project data (37 frames of freiburg1_xyz).
FR1_FOLDER = REPO.parent / "shared" / "data" / "tum_fr1_xyz_first37"


def fr1_rpy_folder() -> Optional[Path]:
    """Full TUM fr1/rpy if it is on this machine: ``$DENSEVO_FR1_RPY``, else
    ``$DENSEVO_DATA/rgbd_dataset_freiburg1_rpy``; ``None`` when neither is a folder."""
    for value in (os.environ.get("DENSEVO_FR1_RPY"),
                  os.environ.get("DENSEVO_DATA") and
                  str(Path(os.environ["DENSEVO_DATA"]) / "rgbd_dataset_freiburg1_rpy")):
        if value and Path(value).is_dir():
            return Path(value)
    return None


#: Synthetic sequences: name -> keyword arguments of ``densevo.synth.write_sequence``.
SYNTHETIC: Dict[str, dict] = {
    "synth_slow": dict(motion="slow"),
    "synth_fast": dict(motion="fast"),
    "synth_dynamic": dict(motion="slow", dynamic=True),
    "synth_brightness": dict(motion="slow", brightness_change=True),
    "synth_smooth": dict(motion="slow", texture="smooth"),
    "synth_lowcontrast": dict(motion="slow", contrast=0.3),
    "synth_exposure": dict(motion="slow", brightness_change="flicker"),
}

#: Human-readable descriptions, used as section titles of the report.
DESCRIPTIONS: Dict[str, str] = {
    "fr1_xyz": "TUM fr1/xyz, first 37 frames, raw images (real Kinect, lens distortion)",
    "fr1_xyz_undist": "TUM fr1/xyz, first 37 frames, undistorted with densevo's camera model",
    "synth_slow": "Synthetic room, slow motion (0.25 m/s, 12.5 deg/s)",
    "synth_fast": "Synthetic room, fast motion (1 m/s, 40 deg/s)",
    "synth_dynamic": "Synthetic room, slow motion, independently moving box (~20 % of the image)",
    "synth_brightness": "Synthetic room, slow motion, global gain 1.0 -> 1.3 and offset 0 -> -0.03",
    "synth_smooth": "Synthetic room, slow motion, smooth edge-free textures (weak gradients)",
    "synth_lowcontrast": "Synthetic room, slow motion, texture contrast x0.3",
    "synth_exposure": "Synthetic room, slow motion, a new exposure every frame (gain 0.9-1.1, "
                      "offset +-0.02)",
    "fr1_rpy": "TUM fr1/rpy, all frames, raw images (real Kinect, fast rotation, lens distortion)",
}

ALL_SEQUENCES: Tuple[str, ...] = ("fr1_xyz", "fr1_xyz_undist", "fr1_rpy", *SYNTHETIC)


def default_sequences() -> List[str]:
    """Every sequence this machine can run: all but ``fr1_rpy`` when it is not here."""
    return [n for n in ALL_SEQUENCES if n != "fr1_rpy" or fr1_rpy_folder() is not None]

_MARKER = "bench_sequence.json"


@dataclass
class BenchSequence:
    """A prepared benchmark sequence (plain data, JSON-serialisable for the worker processes).

    ``camera`` is the pinhole ``(fx, fy, cx, cy, width, height)``; ``distortion`` the plumb-bob
    coefficients of the raw images, or ``None``. Only densevo models the distortion; the peer
    adapters use the pinhole part alone.
    """

    name: str
    folder: str
    frames: int
    camera: Tuple[float, float, float, float, int, int]
    distortion: Optional[Tuple[float, float, float, float, float]]
    description: str
    depth_scale: float = 5000.0
    params: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, data: dict) -> "BenchSequence":
        d = dict(data)
        d["camera"] = tuple(d["camera"])
        if d.get("distortion") is not None:
            d["distortion"] = tuple(d["distortion"])
        return cls(**d)


def read_camera_txt(folder: Path) -> Optional[Tuple[float, float, float, float, int, int]]:
    """``fx fy cx cy width height`` from a synthetic sequence's ``camera.txt``, if present."""
    path = Path(folder) / "camera.txt"
    if not path.is_file():
        return None
    for line in path.read_text(encoding="ascii").splitlines():
        line = line.strip()
        if not line or line.startswith("#"):
            continue
        v = line.split()
        if len(v) != 6:
            raise ValueError(f"{path}: expected 'fx fy cx cy width height', got {line!r}")
        return (float(v[0]), float(v[1]), float(v[2]), float(v[3]), int(v[4]), int(v[5]))
    return None


def _marker_matches(folder: Path, params: dict) -> bool:
    marker = folder / _MARKER
    if not marker.is_file():
        return False
    try:
        return json.loads(marker.read_text())["params"] == params
    except (ValueError, KeyError):
        return False


def _render_synthetic(folder: str, params: dict) -> float:
    """Render one synthetic sequence into ``folder`` (worker of a process pool); returns seconds."""
    from densevo import synth

    t0 = time.perf_counter()
    target = Path(folder)
    staging = target.with_name(target.name + ".partial")
    if staging.exists():
        shutil.rmtree(staging)
    kwargs = {k: v for k, v in params.items() if k != "frames"}
    synth.write_sequence(staging, frames=params["frames"], **kwargs)
    (staging / _MARKER).write_text(json.dumps({"params": params}, indent=1))
    if target.exists():
        shutil.rmtree(target)
    os.replace(staging, target)
    return time.perf_counter() - t0


def _undistort_fr1(source: Path, target: Path, params: dict) -> None:
    """Write the fr1 snippet undistorted by densevo's camera model as a TUM folder."""
    import densevo
    from densevo import io
    from PIL import Image

    seq = io.load_sequence(source)
    spec = seq.camera
    cam = densevo.PinholeCamera(spec.fx, spec.fy, spec.cx, spec.cy, spec.width, spec.height,
                                distortion=spec.distortion)
    staging = target.with_name(target.name + ".partial")
    if staging.exists():
        shutil.rmtree(staging)
    (staging / "rgb").mkdir(parents=True)
    (staging / "depth").mkdir(parents=True)
    lines = []
    for i in range(len(seq)):
        rgb, depth = seq.read_frame(i)
        # RgbdFrame undistorts its gray input; feeding it one colour channel at a time keeps
        # the colour (the peers convert to gray themselves) with exactly densevo's remapping.
        channels = []
        for c in range(3):
            frame = densevo.RgbdFrame(np.ascontiguousarray(rgb[..., c]), depth, cam)
            channels.append(np.clip(np.round(frame.intensity(0) * 255.0), 0, 255).astype(np.uint8))
        z = frame.depth(0)
        z16 = np.where(np.isfinite(z), np.round(z * io.DEPTH_SCALE), 0).astype(np.uint16)
        rgb_name = f"rgb/{seq.rgb_paths[i].name}"
        depth_name = f"depth/{seq.depth_paths[i].name}"
        Image.fromarray(np.stack(channels, axis=-1)).save(staging / rgb_name, compress_level=1)
        Image.fromarray(z16).save(staging / depth_name, compress_level=1)
        lines.append(f"{seq.rgb_stamps[i]:.6f} {rgb_name} {seq.depth_stamps[i]:.6f} {depth_name}")
    (staging / "associations.txt").write_text("\n".join(lines) + "\n")
    shutil.copy(source / "groundtruth.txt", staging / "groundtruth.txt")
    (staging / "camera.txt").write_text(
        "# pinhole intrinsics of the undistorted images\n# fx fy cx cy width height\n"
        f"{spec.fx} {spec.fy} {spec.cx} {spec.cy} {spec.width} {spec.height}\n")
    (staging / _MARKER).write_text(json.dumps({"params": params}, indent=1))
    if target.exists():
        shutil.rmtree(target)
    os.replace(staging, target)


def prepare_sequences(names: List[str], work: Path, frames: int, jobs: int = 2,
                      log=print) -> List[BenchSequence]:
    """Make sure every named sequence exists under ``work/sequences`` and describe it.

    ``frames`` is the length of synthetic sequences (the fr1 snippet always has its 37 frames).
    Missing synthetic sequences are rendered by up to ``jobs`` processes in parallel.
    """
    from densevo import io

    unknown = [n for n in names if n not in ALL_SEQUENCES]
    if unknown:
        raise ValueError(f"unknown sequence(s) {unknown}; choose from {list(ALL_SEQUENCES)}")
    root = Path(work) / "sequences"
    root.mkdir(parents=True, exist_ok=True)

    todo = []
    for name in names:
        if name in SYNTHETIC:
            params = dict(SYNTHETIC[name], frames=int(frames), seed=0)
            folder = root / f"{name}_{frames}"
            if not _marker_matches(folder, params):
                todo.append((str(folder), params))
    if todo:
        log(f"rendering {len(todo)} synthetic sequence(s) of {frames} frames "
            f"with {min(jobs, len(todo))} process(es) ...")
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=max(1, min(jobs, len(todo)))) as pool:
            for (folder, _), sec in zip(todo, pool.map(_render_synthetic, *zip(*todo))):
                log(f"  {Path(folder).name}: {sec:.0f} s")
        log(f"  rendering took {time.perf_counter() - t0:.0f} s")

    out = []
    for name in names:
        if name in ("fr1_xyz", "fr1_rpy"):
            folder = FR1_FOLDER if name == "fr1_xyz" else fr1_rpy_folder()
            if folder is None:
                raise RuntimeError("fr1_rpy: set DENSEVO_FR1_RPY to its folder (or DENSEVO_DATA "
                                   "to the folder holding rgbd_dataset_freiburg1_rpy)")
            seq = io.load_sequence(folder)
            spec = seq.camera
            out.append(BenchSequence(name, str(folder), len(seq),
                                     (spec.fx, spec.fy, spec.cx, spec.cy, spec.width, spec.height),
                                     spec.distortion, DESCRIPTIONS[name]))
        elif name == "fr1_xyz_undist":
            folder = root / "fr1_xyz_undist"
            params = {"source": str(FR1_FOLDER), "densevo": _densevo_version()}
            if not _marker_matches(folder, params):
                log("undistorting the fr1 snippet with densevo's camera model ...")
                _undistort_fr1(FR1_FOLDER, folder, params)
            cam = read_camera_txt(folder)
            out.append(BenchSequence(name, str(folder), len(io.load_sequence(folder)), cam, None,
                                     DESCRIPTIONS[name], params=params))
        else:
            folder = root / f"{name}_{frames}"
            cam = read_camera_txt(folder)
            if cam is None:
                raise RuntimeError(f"{folder}: camera.txt missing")
            out.append(BenchSequence(name, str(folder), len(io.load_sequence(folder)), cam, None,
                                     DESCRIPTIONS[name],
                                     params=json.loads((folder / _MARKER).read_text())["params"]))
    return out


def pingpong_index(step: int, frames: int) -> int:
    """Frame index of ``step`` in a stream that plays ``frames`` frames forwards, then
    backwards, and so on: 0, 1, ..., N-1, N-2, ..., 0, 1, ...

    Consecutive steps are always neighbouring frames, so the camera motion stays continuous
    (it reverses at the ends) and a stream of any length can be tracked on a short rendered
    sequence.
    """
    if frames < 1:
        raise ValueError(f"frames must be >= 1, got {frames}")
    if step < 0:
        raise ValueError(f"step must be >= 0, got {step}")
    if frames == 1:
        return 0
    period = 2 * (frames - 1)
    m = step % period
    return m if m < frames else period - m


class PingPongSequence:
    """A stream of ``length`` frames read from a TUM sequence by :func:`pingpong_index`.

    ``source`` is a :class:`densevo.io.TumSequence` or :class:`RawFrames`. The stream offers
    what :func:`densevo.odometry.run_sequence` uses of a sequence (``len``, ``timestamps``,
    ``read_frame``, ``rgb_paths``); pass the camera to ``run_sequence`` explicitly. Every
    :meth:`read_frame` reads the source frame from disk again, as a live run over new frames
    would; nothing is kept in memory. Timestamps advance by the source's median frame spacing,
    so they keep increasing when the playback reverses.
    """

    def __init__(self, source, length: int) -> None:
        if length < 1:
            raise ValueError(f"length must be >= 1, got {length}")
        self.source = source
        self.length = int(length)
        stamps = np.asarray(source.timestamps, dtype=np.float64)
        dt = float(np.median(np.diff(stamps))) if stamps.size > 1 else 1.0 / 30.0
        start = float(stamps[0]) if stamps.size else 0.0
        self._timestamps = start + dt * np.arange(self.length)

    def __len__(self) -> int:
        return self.length

    @property
    def timestamps(self) -> np.ndarray:
        return self._timestamps

    @property
    def rgb_paths(self) -> List[Path]:
        n = len(self.source)
        return [self.source.rgb_paths[pingpong_index(k, n)] for k in range(self.length)]

    def read_frame(self, index: int):
        """``(rgb, depth)`` of stream step ``index``, decoded from the source's files."""
        if not 0 <= index < self.length:
            raise IndexError(f"stream step {index} outside 0..{self.length - 1}")
        return self.source.read_frame(pingpong_index(index, len(self.source)))


class RawFrames:
    """Frames of a TUM folder stored once as uncompressed ``.npy`` arrays.

    Offers ``len``, ``timestamps``, ``read_frame``, ``rgb_paths`` like
    :class:`densevo.io.TumSequence`. :meth:`read_frame` reads the two arrays from disk on every
    call (new arrays each time, as decoding would allocate them), at a small fraction of the
    cost of decoding the PNGs: PNG decoding of a 640x480 pair takes about as long as tracking
    it, and would double a long run that exists to watch the tracker's memory.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        meta = json.loads((self.folder / _MARKER).read_text())
        self._timestamps = np.asarray(meta["timestamps"], dtype=np.float64)
        self.rgb_paths = [self.folder / f"rgb_{i:04d}.npy" for i in range(len(self._timestamps))]
        self.depth_paths = [self.folder / f"depth_{i:04d}.npy"
                            for i in range(len(self._timestamps))]

    def __len__(self) -> int:
        return len(self.rgb_paths)

    @property
    def timestamps(self) -> np.ndarray:
        return self._timestamps

    def read_frame(self, index: int):
        """``(rgb (H,W,3) uint8, depth (H,W) uint16)`` of frame ``index``, read from disk."""
        return np.load(self.rgb_paths[index]), np.load(self.depth_paths[index])


def raw_frames(source: Path, target: Path, count: int) -> RawFrames:
    """The first ``count`` frames of the TUM folder ``source`` as :class:`RawFrames` in
    ``target``, written once and reused while source and count are unchanged."""
    from densevo import io

    params = {"source": str(Path(source).resolve()), "count": int(count)}
    target = Path(target)
    marker = target / _MARKER
    if marker.is_file():
        try:
            if json.loads(marker.read_text())["params"] == params:
                return RawFrames(target)
        except (ValueError, KeyError):
            pass
    seq = io.load_sequence(source)
    n = min(int(count), len(seq))
    staging = target.with_name(target.name + ".partial")
    if staging.exists():
        shutil.rmtree(staging)
    staging.mkdir(parents=True)
    for i in range(n):
        rgb, depth = seq.read_frame(i)
        np.save(staging / f"rgb_{i:04d}.npy", np.ascontiguousarray(rgb))
        np.save(staging / f"depth_{i:04d}.npy", np.ascontiguousarray(depth))
    stamps = [float(t) for t in np.asarray(seq.timestamps)[:n]]
    (staging / _MARKER).write_text(json.dumps({"params": params, "timestamps": stamps}))
    if target.exists():
        shutil.rmtree(target)
    os.replace(staging, target)
    return RawFrames(target)


def _densevo_version() -> str:
    import densevo

    return getattr(densevo, "__version__", "unknown")
