"""Per-frame folders as 7-Scenes and tsdf-fusion ship them.

Layout::

    <folder>/frame-000000.color.png   (or .jpg) 8-bit colour
    <folder>/frame-000000.depth.png   16-bit depth in millimetres (0 or 65535 = missing)
    <folder>/frame-000000.pose.txt    optional: 4x4 camera-to-world matrix (T_world_cam)
    <folder>/camera-intrinsics.txt    optional: the 3x3 matrix K (tsdf-fusion keeps it in the
                                      folder above the frames, which is looked at too)

7-Scenes (Shotton et al., CVPR 2013;
https://www.microsoft.com/en-us/research/project/rgb-d-dataset-7-scenes/) ships no intrinsics
file; its page gives the default intrinsics its KinectFusion pipeline used for the depth camera,
principal point (320, 240) and focal length (585, 585), used here as the fallback, with a
warning (that page also says colour and depth are not calibrated against each other, so
7-Scenes frames are tracked as if registered). Neither dataset stores timestamps: frame
``k`` gets ``k / 30`` s (both were recorded with a 30 Hz Kinect). Depth in millimetres means a
depth scale of 1000 units per metre (the 7-Scenes page and tsdf-fusion's README).
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Dict, List, Optional, Tuple

import numpy as np

from ...errors import InputError
from .._text import PathLike
from ..camera_presets import CameraSpec
from ..trajectory import Trajectory
from ..tum import read_depth, read_rgb
from .base import FrameSource, scaled_camera

__all__ = ["SEVEN_SCENES_CAMERA", "FramesFolder", "looks_like_frames", "read_intrinsics_matrix"]

#: 7-Scenes' published (depth) intrinsics (dataset page): fx = fy = 585, (cx, cy) = (320, 240).
SEVEN_SCENES_CAMERA = CameraSpec(585.0, 585.0, 320.0, 240.0, 640, 480)
DEPTH_SCALE_MM = 1000.0
FRAME_RATE_HZ = 30.0
INTRINSICS_FILE = "camera-intrinsics.txt"

_FRAME = re.compile(r"^frame-(\d+)\.(color\.png|color\.jpg|depth\.png|pose\.txt)$", re.IGNORECASE)


def _scan(root: Path) -> Dict[str, Dict[int, Path]]:
    found: Dict[str, Dict[int, Path]] = {"color": {}, "depth": {}, "pose": {}}
    for p in root.iterdir():
        m = _FRAME.match(p.name)
        if m:
            kind = m.group(2).split(".")[0].lower()
            found[kind][int(m.group(1))] = p
    return found


def looks_like_frames(path: Path) -> bool:
    """``True`` for a folder holding ``frame-XXXXXX.color.*`` images."""
    if not path.is_dir():
        return False
    return any(_FRAME.match(p.name) and ".color." in p.name.lower() for p in path.iterdir())


def read_intrinsics_matrix(path: PathLike, width: int, height: int) -> CameraSpec:
    """A 3x3 ``K`` (nine numbers, rows in order; ``#`` comments) as a :class:`CameraSpec` for
    images of ``width x height``. A matrix that is not ``[[fx 0 cx] [0 fy cy] [0 0 1]]`` with
    positive focal lengths raises :class:`InputError` naming the file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read intrinsics {p}: {exc}") from None
    tokens = [t for line in text.splitlines() if not line.strip().startswith("#")
              for t in line.replace(",", " ").split()]
    try:
        values = [float(t) for t in tokens]
    except ValueError:
        raise InputError(f"{p}: expected the 9 numbers of a 3x3 matrix K") from None
    if len(values) != 9 or not np.all(np.isfinite(values)):
        raise InputError(f"{p}: expected the 9 finite numbers of a 3x3 matrix K, got {len(values)}")
    K = np.array(values).reshape(3, 3)
    if abs(K[0, 1]) > 1e-9 or abs(K[1, 0]) > 1e-9 or not np.allclose(K[2], [0, 0, 1]):
        raise InputError(f"{p}: expected K = [[fx 0 cx] [0 fy cy] [0 0 1]], got {K.tolist()}")
    try:
        return CameraSpec(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height)
    except InputError as exc:
        raise InputError(f"{p}: {exc}") from None


def _read_pose(path: Path) -> Optional[np.ndarray]:
    try:
        values = np.array(path.read_text(encoding="utf-8").split(), dtype=np.float64)
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"cannot read pose {path}: {exc}") from None
    if values.size != 16:
        raise InputError(f"{path}: expected a 4x4 matrix (16 numbers), got {values.size}")
    T = values.reshape(4, 4)
    # 7-Scenes marks frames without a pose by non-finite entries; they are left out.
    return T if np.all(np.isfinite(T)) else None


class FramesFolder(FrameSource):
    """A 7-Scenes / tsdf-fusion folder (see the module docstring)."""

    loader = "frames"

    def __init__(self, folder: PathLike) -> None:
        root = Path(folder)
        if not root.is_dir():
            raise InputError(f"dataset folder not found: {root}")
        found = _scan(root)
        if not found["color"]:
            raise InputError(f"{root}: no frame-XXXXXX.color.png or .jpg images")
        if not found["depth"]:
            raise InputError(f"{root}: no frame-XXXXXX.depth.png images")
        common = sorted(set(found["color"]) & set(found["depth"]))
        if not common:
            raise InputError(
                f"{root}: colour and depth have no frames in common ({len(found['color'])} "
                f"colour images, {len(found['depth'])} depth images, no shared frame number)"
            )
        self.root = root.resolve()
        self.name = self.root.name
        self._color = [found["color"][k] for k in common]
        self._depth = [found["depth"][k] for k in common]
        self.rgb_paths = list(self._color)
        stamps = np.array(common, dtype=np.float64) / FRAME_RATE_HZ
        self.rgb_stamps = stamps
        self.depth_stamps = stamps.copy()
        self.depth_scale = DEPTH_SCALE_MM
        self.depth_scale_source = "millimetres (7-Scenes / tsdf-fusion layout)"
        self.depth_scale_fallback = False

        first = read_rgb(self._color[0])
        height, width = first.shape[:2]
        intrinsics = next((d / INTRINSICS_FILE for d in (root, root.parent)
                           if (d / INTRINSICS_FILE).is_file()), None)
        if intrinsics is not None:
            self.camera = read_intrinsics_matrix(intrinsics, width, height)
            self.camera_source = str(intrinsics)
            self.camera_fallback = False
        else:
            self.camera = scaled_camera(SEVEN_SCENES_CAMERA, width, height)
            self.camera_source = "7-Scenes' published intrinsics (no camera-intrinsics.txt)"
            self.camera_fallback = True

        poses: List[Tuple[float, np.ndarray]] = []
        for k, t in zip(common, stamps):
            path = found["pose"].get(k)
            T = _read_pose(path) if path is not None else None
            if T is not None:
                poses.append((float(t), T))
        self.groundtruth = (
            Trajectory(np.array([p[0] for p in poses]), np.stack([p[1] for p in poses]))
            if poses else None
        )

    def _read(self, index: int) -> Tuple[np.ndarray, np.ndarray]:
        rgb = read_rgb(self._color[index])
        depth = read_depth(self._depth[index])
        if rgb.shape[:2] != depth.shape:
            raise InputError(
                f"image sizes differ: {self._color[index]} is {rgb.shape[1]}x{rgb.shape[0]}, "
                f"{self._depth[index]} is {depth.shape[1]}x{depth.shape[0]}"
            )
        # 7-Scenes writes 65535 where the Kinect measured nothing.
        depth[depth == 0xFFFF] = 0
        return rgb, depth
