"""What every dataloader provides: the interface of :class:`densevo.io.TumSequence`.

The sequence runner (:func:`densevo.odometry.run_sequence`), resuming and the benchmarks use a
sequence through ``len(seq)``, ``seq.timestamps``, ``seq.read_frame(i)``, ``seq.camera``,
``seq.rgb_paths[i]`` (to name a frame in an error message), ``seq.root`` and
``seq.groundtruth``. :class:`FrameSource` has exactly these, plus where the camera and the depth
scale came from, so that the command line can say when one of them is a fallback rather than a
value read from the data.

``read_frame(i)`` returns ``(rgb, depth)``: ``rgb`` an ``(H, W, 3)`` uint8 array in RGB order,
``depth`` an ``(H, W)`` uint16 array in units of ``1 / depth_scale`` metres (0 = missing) or, for
sources that store metric depth as floats, a float32 array in metres with ``depth_scale == 1``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import List, Optional, Sequence, Tuple, Union

import numpy as np

from ...errors import InputError
from ..camera_presets import CameraSpec
from ..trajectory import Trajectory

__all__ = ["FrameSource", "median_depth_m", "plausible_depth_warning", "scaled_camera"]

#: A plausible median of the valid depths of an indoor RGB-D frame, in metres (issue 15).
PLAUSIBLE_DEPTH_M = (0.2, 15.0)
#: Depth units per metre of the formats in use: millimetres (Kinect v1/v2 drivers, 7-Scenes,
#: RealSense's default), TUM's 1/5000 m, 1/10000 m (some RealSense presets), metres (floats).
COMMON_DEPTH_SCALES = (1000.0, 5000.0, 10000.0, 1.0)


def scaled_camera(spec: CameraSpec, width: int, height: int) -> CameraSpec:
    """``spec`` for images resized to ``width x height``: focal lengths scale, and so does the
    principal point measured from the image corner (pixel centres at integer coordinates, hence
    the half-pixel shifts). Distortion acts on normalised coordinates and is unchanged."""
    if (spec.width, spec.height) == (width, height):
        return spec
    sx, sy = width / spec.width, height / spec.height
    return CameraSpec(
        spec.fx * sx, spec.fy * sy, (spec.cx + 0.5) * sx - 0.5, (spec.cy + 0.5) * sy - 0.5,
        width, height, spec.distortion,
    )


class FrameSource:
    """Base of the dataloaders other than TUM's (which is :class:`densevo.io.TumSequence`).

    Subclasses set the attributes below in ``__init__`` and implement :meth:`_read`.

    Attributes:
        root: the folder or file the frames come from.
        name: a short name of the sequence (used to name its results folder).
        loader: the registry name of the loader (``frames``, ``icl``, ``ros``, ``realsense``).
        rgb_stamps, depth_stamps: ``(N,)`` float64 timestamps in seconds of frame ``i``'s images.
        rgb_paths: per frame, what names its colour image in messages (a path, or a string such
            as ``"file.bag:/camera/rgb/image_color@1305031102.175304"``).
        camera: the intrinsics of the (registered) images.
        camera_source: where ``camera`` came from, in words.
        camera_fallback: ``True`` when ``camera`` is a published or default value rather than
            read from the data.
        depth_scale: depth units per metre of :meth:`read_frame`'s depth.
        depth_scale_source, depth_scale_fallback: as for the camera.
        groundtruth: ``T_world_cam`` ground truth, or ``None``.
    """

    root: Path
    name: str
    loader: str
    rgb_stamps: np.ndarray
    depth_stamps: np.ndarray
    rgb_paths: List[Union[Path, str]]
    camera: CameraSpec
    camera_source: str
    camera_fallback: bool = False
    depth_scale: float
    depth_scale_source: str
    depth_scale_fallback: bool = False
    groundtruth: Optional[Trajectory] = None

    def __len__(self) -> int:
        return len(self.rgb_stamps)

    @property
    def timestamps(self) -> np.ndarray:
        """Frame timestamps: the colour stamps (as for TUM sequences)."""
        return self.rgb_stamps

    def read_frame(self, index: int) -> Tuple[np.ndarray, np.ndarray]:
        """``(rgb, depth)`` of frame ``index`` (see the module docstring for the types)."""
        if not 0 <= int(index) < len(self):
            raise IndexError(f"frame {index} outside 0..{len(self) - 1}")
        rgb, depth = self._read(int(index))
        if rgb.shape[:2] != depth.shape:
            raise InputError(
                f"image sizes differ in frame {index}: colour {self.rgb_paths[index]} is "
                f"{rgb.shape[1]}x{rgb.shape[0]}, depth is {depth.shape[1]}x{depth.shape[0]}"
            )
        return rgb, depth

    def _read(self, index: int) -> Tuple[np.ndarray, np.ndarray]:  # pragma: no cover
        raise NotImplementedError

    def close(self) -> None:
        """Release open files (a no-op for folders)."""

    def __enter__(self) -> "FrameSource":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def median_depth_m(depth: np.ndarray, depth_scale: float) -> float:
    """The median of the valid (finite, > 0) depths of one frame in metres; NaN if none."""
    d = np.asarray(depth)
    values = d[np.isfinite(d) & (d > 0)] if d.dtype.kind == "f" else d[d > 0]
    if values.size == 0:
        return math.nan
    return float(np.median(values.astype(np.float64))) / float(depth_scale)


def plausible_depth_warning(
    sequence: object, depth_scale: float, indices: Optional[Sequence[int]] = None
) -> Optional[str]:
    """A one-line warning when the depths of a few frames (first, middle, last by default),
    scaled by ``depth_scale``, have a median outside :data:`PLAUSIBLE_DEPTH_M`; it names the
    common depth scale that would bring the median closest to 2 m. ``None`` when plausible."""
    n = len(sequence)  # type: ignore[arg-type]
    if n == 0:
        return None
    picks = sorted(set(indices if indices is not None else (0, n // 2, n - 1)))
    medians = []
    raw_float = False
    for i in picks:
        try:
            _, depth = sequence.read_frame(i)  # type: ignore[attr-defined]
        except InputError:
            continue  # reported when the frame is tracked
        raw_float = raw_float or depth.dtype.kind == "f"
        m = median_depth_m(depth, 1.0)
        if math.isfinite(m):
            medians.append(m)
    if not medians:
        return None
    raw = float(np.median(medians))
    metres = raw / float(depth_scale)
    lo, hi = PLAUSIBLE_DEPTH_M
    if lo <= metres <= hi:
        return None
    if raw_float:
        return (
            f"median depth {metres:.3g} m (depth scale {depth_scale:g}) is outside "
            f"{lo:g}..{hi:g} m; check the depth data and --depth-scale"
        )
    likely = min(COMMON_DEPTH_SCALES, key=lambda s: abs(math.log(raw / s / 2.0)))
    return (
        f"median depth {metres:.3g} m with depth scale {depth_scale:g} is outside {lo:g}..{hi:g} m;"
        f" the depth is likely in units of 1/{likely:g} m (median {raw / likely:.3g} m): "
        f"try --depth-scale {likely:g}"
    )
