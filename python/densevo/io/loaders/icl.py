"""ICL-NUIM sequences in TUM layout ("TUM RGB-D compatible PNGs").

ICL-NUIM (Handa et al., ICRA 2014; https://www.doc.ic.ac.uk/~ahanda/VaFRIC/iclnuim.html) renders
with POV-Ray and publishes the intrinsics

    K = [[481.20, 0, 319.5], [0, -480.00, 239.5], [0, 0, 1]]

for 640x480 images, depth in units of 1/5000 m as TUM's. The negative ``fy`` says that image rows
run *against* the camera's y axis: a point with camera coordinates ``(X, Y, Z)`` is seen at
``v = fy Y / Z + cy`` with ``fy < 0``. Flipping the rows, ``v' = (H - 1) - v``, gives
``v' = |fy| Y / Z + (H - 1 - cy)``: an ordinary pinhole camera in the *same* camera coordinates.
So this loader flips colour and depth upside down and reports ``fy' = |fy|``,
``cy' = H - 1 - cy``; the estimated ``T_world_cam`` is then in the camera frame that ``K``
defines (the frame of the dataset's POV-Ray poses). Taking ``|fy|`` without the flip would track
in the mirror image of that frame (``y`` negated), a different trajectory.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Optional, Sequence, Tuple

import numpy as np

from ...errors import InputError
from .._text import PathLike
from ..camera_presets import CameraSpec
from ..tum import DEPTH_SCALE, load_sequence
from .base import FrameSource

__all__ = ["ICL_NUIM_INTRINSICS", "IclSequence", "looks_like_icl"]

#: (fx, fy, cx, cy) published for ICL-NUIM's 640x480 images (negative fy: see the module).
ICL_NUIM_INTRINSICS = (481.20, -480.00, 319.5, 239.5)

# Folder names of the ICL-NUIM downloads: living_room_traj0_frei_png, office_room_traj2_..,
# lr_kt1, of_kt3 (the "kt" names of the paper), or anything naming ICL.
_ICL_NAME = re.compile(r"icl|living_?room|office_?room|(?<![a-z])(lr|of)_?kt\d", re.IGNORECASE)


def looks_like_icl(path: Path) -> bool:
    """A TUM-layout folder whose name is one of ICL-NUIM's."""
    return path.is_dir() and bool(_ICL_NAME.search(path.resolve().name))


class IclSequence(FrameSource):
    """An ICL-NUIM folder in TUM layout; ``intrinsics`` ``(fx, fy, cx, cy)`` overrides the
    published ones (``fy`` may be negative, meaning flipped rows)."""

    loader = "icl"

    def __init__(self, folder: PathLike,
                 intrinsics: Optional[Sequence[float]] = None) -> None:
        tum = load_sequence(folder)
        self._tum = tum
        self.root = tum.root
        self.name = tum.root.name
        self.rgb_stamps = tum.rgb_stamps
        self.depth_stamps = tum.depth_stamps
        self.rgb_paths = list(tum.rgb_paths)
        self.groundtruth = tum.groundtruth
        self.depth_scale = DEPTH_SCALE
        self.depth_scale_source = "ICL-NUIM's TUM-compatible PNGs (1/5000 m)"
        rgb, _ = tum.read_frame(0)
        height, width = rgb.shape[:2]
        if intrinsics is None:
            fx, fy, cx, cy = ICL_NUIM_INTRINSICS
            if (width, height) != (640, 480):
                raise InputError(
                    f"{tum.rgb_paths[0]} is {width}x{height}, but ICL-NUIM's published "
                    "intrinsics are for 640x480; give --camera fx,fy,cx,cy"
                )
            self.camera_source = "ICL-NUIM's published intrinsics"
            self.camera_fallback = True
        else:
            if len(intrinsics) != 4:
                raise InputError(f"ICL-NUIM intrinsics: expected fx,fy,cx,cy, got {intrinsics!r}")
            fx, fy, cx, cy = (float(v) for v in intrinsics)
            self.camera_source = f"--camera {fx:g},{fy:g},{cx:g},{cy:g}"
            self.camera_fallback = False
        if fy == 0.0 or fx <= 0.0:
            raise InputError(f"ICL-NUIM intrinsics: need fx > 0 and fy != 0, got {fx:g}, {fy:g}")
        self.flip_rows = fy < 0
        if self.flip_rows:
            fy, cy = -fy, (height - 1) - cy
            self.camera_source += " (negative fy: rows flipped)"
        self.camera = CameraSpec(fx, fy, cx, cy, width, height)

    def _read(self, index: int) -> Tuple[np.ndarray, np.ndarray]:
        rgb, depth = self._tum.read_frame(index)
        if self.flip_rows:
            rgb, depth = np.ascontiguousarray(rgb[::-1]), np.ascontiguousarray(depth[::-1])
        return rgb, depth
