"""Opening the input of ``densevo run`` with a dataloader, and saying where camera and depth
scale came from (one warning line when either is a fallback, one when the depths look wrong)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass, field
from typing import Any, List, Mapping, Optional

from ..io import CameraSpec, TumSequence, loaders
from ..options import OdometryOptions


@dataclass
class OpenedInput:
    sequence: Any
    loader: str
    name: str
    camera: CameraSpec
    camera_source: str
    warnings: List[str] = field(default_factory=list)


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The dataloader flags of ``densevo run``."""
    p.add_argument("--dataloader", choices=tuple(loaders.LOADERS), default=None,
                   help="how to read the input (default: chosen from it)")
    p.add_argument("--rgb-topic", default=None, help="ROS bags: the colour image topic")
    p.add_argument("--depth-topic", default=None, help="ROS bags: the depth image topic")
    p.add_argument("--camera-info-topic", default=None,
                   help="ROS bags: the CameraInfo topic of the colour camera")


def config_sets_depth_scale(config: Optional[Mapping[str, Any]]) -> bool:
    if not config:
        return False
    odo = config.get("odometry")
    return "depth_scale" in config or (isinstance(odo, Mapping) and "depth_scale" in odo)


def open_input(
    args: argparse.Namespace,
    options: OdometryOptions,
    depth_scale_given: bool,
    tum_camera: Any,
    image_size: Any,
) -> OpenedInput:
    """Open ``args.sequence`` with ``args.dataloader`` (or the detected loader), resolve the
    camera (``tum_camera(sequence, camera_arg, size)`` for TUM folders, as before), set
    ``options.depth_scale`` from the data unless ``depth_scale_given``, and collect warnings."""
    sequence = loaders.open_sequence(
        args.sequence, args.dataloader, camera=args.camera,
        rgb_topic=getattr(args, "rgb_topic", None), depth_topic=getattr(args, "depth_topic", None),
        info_topic=getattr(args, "camera_info_topic", None),
        depth_scale=args.depth_scale,
    )
    info = loaders.sequence_info(sequence)
    warnings: List[str] = []
    if isinstance(sequence, TumSequence):
        camera, source, warning = tum_camera(sequence, args.camera,
                                             image_size(sequence.rgb_paths[0]))
        if warning:
            warnings.append(warning)
        # A TUM folder's camera is a guess only when neither --camera nor camera.txt gives it
        # and the folder name names no TUM sensor; its depth scale is a guess in the same case.
        camera_fallback = (args.camera is None and info.camera_fallback
                           and not (sequence.root / "camera.txt").is_file())
        scale_fallback = camera_fallback
    else:
        camera, source = loaders.resolve_camera(sequence, args.camera)
        camera_fallback = args.camera is None and info.camera_fallback
        scale_fallback = info.depth_scale_fallback
    if not depth_scale_given:
        options.depth_scale = info.depth_scale
    else:
        scale_fallback = False
    guesses = []
    if camera_fallback:
        guesses.append(f"camera {source}")
    if scale_fallback:
        guesses.append(f"depth scale {info.depth_scale:g} units/m ({info.depth_scale_source})")
    if guesses:
        flags = " and ".join(f for f, g in (("--camera", camera_fallback),
                                            ("--depth-scale", scale_fallback)) if g)
        warnings.append(f"{' and '.join(guesses)}: not read from the data; give {flags} "
                        "if they differ")
    check = loaders.plausible_depth_warning(sequence, options.depth_scale)
    if check:
        warnings.append(check)
    return OpenedInput(sequence, info.loader, info.name, camera, source, warnings)


def close_input(opened: Optional[OpenedInput]) -> None:
    close = getattr(getattr(opened, "sequence", None), "close", None)
    if close is not None:
        close()


