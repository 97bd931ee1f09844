"""Dataloaders: one module per recording format, chosen from the input.

=============  ======================================================  =========================
name           input                                                   module
=============  ======================================================  =========================
``tum``        TUM RGB-D folder (``rgb.txt``, ``depth.txt``, ...)      :mod:`densevo.io.tum`
``icl``        ICL-NUIM in TUM layout (negative ``fy``)                :mod:`.icl`
``frames``     7-Scenes / tsdf-fusion ``frame-XXXXXX.*`` folder        :mod:`.frames`
``ros``        ROS 1 ``.bag``, ROS 2 ``.db3`` / ``.mcap`` / bag folder  :mod:`.rosbag`
``realsense``  RealSense recording (``.bag``, ``.db3``) via pyrealsense2  :mod:`.realsense`
=============  ======================================================  =========================

:func:`detect` picks the loader from the input (a RealSense recording is a ROS bag whose topics
are librealsense's); :func:`open_sequence` opens it.
Every loader gives the interface of :class:`densevo.io.TumSequence` (see :mod:`.base`), so the
sequence runner, resuming and the benchmarks work on any of them unchanged.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Dict, Optional, Tuple, Union

from ...errors import InputError
from .._text import PathLike
from ..camera_presets import CAMERA_PRESETS, CameraSpec, parse_camera
from ..tum import DEPTH_SCALE, TumSequence, load_sequence
from .base import FrameSource, median_depth_m, plausible_depth_warning, scaled_camera
from .frames import FramesFolder, looks_like_frames
from .icl import IclSequence, looks_like_icl
from .realsense import looks_like_realsense
from .rosbag import RosBag, looks_like_rosbag

__all__ = [
    "LOADERS",
    "FrameSource",
    "SequenceInfo",
    "detect",
    "median_depth_m",
    "open_sequence",
    "plausible_depth_warning",
    "resolve_camera",
    "scaled_camera",
    "sequence_info",
]

AnySequence = Union[TumSequence, FrameSource]


def _open_tum(path: Path, **_: Any) -> TumSequence:
    return load_sequence(path)


def _open_icl(path: Path, camera: Optional[str] = None, **_: Any) -> IclSequence:
    intrinsics = None
    if camera is not None:
        try:
            intrinsics = [float(v) for v in camera.split(",")]
        except ValueError:
            raise InputError(f"--camera {camera!r}: the icl loader takes fx,fy,cx,cy") from None
    return IclSequence(path, intrinsics)


def _open_frames(path: Path, **_: Any) -> FramesFolder:
    return FramesFolder(path)


def _open_ros(path: Path, rgb_topic: Optional[str] = None, depth_topic: Optional[str] = None,
              info_topic: Optional[str] = None, depth_scale: Optional[float] = None,
              **_: Any) -> RosBag:
    return RosBag(path, rgb_topic, depth_topic, info_topic, depth_scale)


def _open_realsense(path: Path, **_: Any) -> FrameSource:
    from .realsense import RealSenseRecording

    return RealSenseRecording(path)


#: name -> opener(path, **options)
LOADERS: Dict[str, Callable[..., AnySequence]] = {
    "tum": _open_tum,
    "icl": _open_icl,
    "frames": _open_frames,
    "ros": _open_ros,
    "realsense": _open_realsense,
}


def detect(path: PathLike) -> str:
    """The name of the loader for ``path``: ``realsense`` for a ``.bag`` / ``.db3`` whose topics
    are librealsense's (``/device_0/...``), ``ros`` for other ``.bag`` / ``.db3`` / ``.mcap``
    files and ROS 2 bag folders, ``frames`` for a folder of ``frame-*.color.*``, ``icl`` for a
    TUM folder named like ICL-NUIM's, else ``tum``."""
    p = Path(path)
    if not p.exists():
        raise InputError(f"input not found: {p}")
    if looks_like_realsense(p):
        return "realsense"
    if looks_like_rosbag(p):
        return "ros"
    if p.is_file():
        raise InputError(
            f"{p}: not a recording densevo reads (a folder, .bag, .db3 or .mcap); "
            f"--dataloader chooses one of {', '.join(LOADERS)}"
        )
    if looks_like_frames(p):
        return "frames"
    if looks_like_icl(p):
        return "icl"
    return "tum"


def open_sequence(path: PathLike, dataloader: Optional[str] = None, **options: Any) -> AnySequence:
    """Open ``path`` with the loader ``dataloader`` (default: :func:`detect`). ``options`` go to
    the loaders that take them: ``camera`` (icl), ``rgb_topic``, ``depth_topic``,
    ``info_topic``, ``depth_scale`` (ros); others ignore them."""
    name = detect(path) if dataloader is None else dataloader.strip().lower()
    if name not in LOADERS:
        raise InputError(f"unknown dataloader {dataloader!r}; expected one of {', '.join(LOADERS)}")
    if not Path(path).exists():
        raise InputError(f"input not found: {path}")
    return LOADERS[name](Path(path), **options)


class SequenceInfo:
    """What a sequence says about itself: loader, name, camera and depth scale with sources."""

    def __init__(self, loader: str, name: str, camera: CameraSpec, camera_source: str,
                 camera_fallback: bool, depth_scale: float, depth_scale_source: str,
                 depth_scale_fallback: bool) -> None:
        self.loader, self.name = loader, name
        self.camera, self.camera_source, self.camera_fallback = (
            camera, camera_source, camera_fallback)
        self.depth_scale, self.depth_scale_source, self.depth_scale_fallback = (
            depth_scale, depth_scale_source, depth_scale_fallback)


def sequence_info(sequence: AnySequence) -> SequenceInfo:
    """:class:`SequenceInfo` of any loader's sequence. For a TUM folder the camera is the
    preset its name implies (``camera.txt`` is read by the command line); both it and TUM's
    depth scale count as fallbacks when the name implies no TUM sensor."""
    if isinstance(sequence, TumSequence):
        guessed = sequence.camera_preset == "ros"
        how = "the folder name names no TUM sensor" if guessed else "from the folder name"
        return SequenceInfo(
            "tum", sequence.root.name, CAMERA_PRESETS[sequence.camera_preset],
            f"preset {sequence.camera_preset} ({how})", guessed,
            DEPTH_SCALE, "TUM's 1/5000 m", guessed,
        )
    return SequenceInfo(
        sequence.loader, sequence.name, sequence.camera, sequence.camera_source,
        bool(sequence.camera_fallback), float(sequence.depth_scale),
        sequence.depth_scale_source, bool(sequence.depth_scale_fallback),
    )


def resolve_camera(sequence: FrameSource, camera_arg: Optional[str]) -> Tuple[CameraSpec, str]:
    """The camera of a run on a non-TUM loader: ``--camera`` (a preset is scaled to the image
    size; numbers are taken for the images as they are), else the loader's camera. The icl
    loader takes ``--camera`` itself (its ``fy`` may be negative)."""
    spec = sequence.camera
    if camera_arg is None or sequence.loader == "icl":
        return spec, sequence.camera_source
    given = parse_camera(camera_arg)
    if camera_arg.strip().lower() in CAMERA_PRESETS:
        if given.width * spec.height != given.height * spec.width:
            raise InputError(
                f"images are {spec.width}x{spec.height} but preset {camera_arg} is for "
                f"{given.width}x{given.height} (another aspect ratio); give --camera fx,fy,cx,cy"
            )
        return scaled_camera(given, spec.width, spec.height), f"preset {camera_arg} (--camera)"
    return (CameraSpec(given.fx, given.fy, given.cx, given.cy, spec.width, spec.height,
                       given.distortion), f"--camera {camera_arg}")
