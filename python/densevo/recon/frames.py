"""Frames as fusion and the viewer use them: colour and metric depth in the undistorted pinhole
camera that the tracker works in.

The tracker undistorts every frame once, when it builds a :class:`densevo.RgbdFrame` (depth
without mixing valid and missing samples, see docs/conventions.md). The depth used here is that
same undistorted depth, read back from the frame, so fusion and the viewer see exactly the depth
the poses were estimated from, with the intrinsics ``fx, fy, cx, cy`` and no distortion. The
colour image is resampled through the same Brown-Conrady model (bilinearly, in numpy), since the
core keeps only intensity.

Needs numpy and the core only (no optional extra).
"""

from __future__ import annotations

from typing import Optional, Tuple

import numpy as np

from .._core import PinholeCamera, RgbdFrame
from ..io.camera_presets import CameraSpec

__all__ = ["FrameUndistorter", "distort_normalised"]


def distort_normalised(
    x: np.ndarray, y: np.ndarray, k: Tuple[float, float, float, float, float]
) -> Tuple[np.ndarray, np.ndarray]:
    """Brown-Conrady forward model on normalised coordinates (the core's ``Distortion``):
    ``r^2 = x^2 + y^2``, ``s = 1 + k1 r^2 + k2 r^4 + k3 r^6``,
    ``x_d = x s + 2 p1 x y + p2 (r^2 + 2 x^2)``, ``y_d = y s + p1 (r^2 + 2 y^2) + 2 p2 x y``."""
    k1, k2, p1, p2, k3 = k
    r2 = x * x + y * y
    s = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return (x * s + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * s + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y)


class FrameUndistorter:
    """Undistorted colour, depth and :class:`~densevo.RgbdFrame` of raw frames of one camera.

    Args:
        camera: the camera of the raw images (with or without distortion).
        depth_scale, min_depth, max_depth: as in :class:`densevo.OdometryOptions` (raw uint16
            units per metre; depths outside the range count as missing).
    """

    def __init__(self, camera: CameraSpec, depth_scale: float = 5000.0,
                 min_depth: float = 0.1, max_depth: float = 10.0) -> None:
        self.spec = camera
        self.depth_scale = float(depth_scale)
        self.min_depth = float(min_depth)
        self.max_depth = float(max_depth)
        self.camera = PinholeCamera(camera.fx, camera.fy, camera.cx, camera.cy, camera.width,
                                    camera.height, camera.distortion)
        #: 3x3 intrinsics of the undistorted images (the same numbers, no distortion).
        self.K = np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy],
                           [0.0, 0.0, 1.0]])
        self._map: Optional[Tuple[np.ndarray, ...]] = None
        d = camera.distortion
        if d is not None and any(c != 0.0 for c in d):
            self._map = self._bilinear_map(camera, tuple(float(c) for c in d))

    @staticmethod
    def _bilinear_map(spec: CameraSpec, k: Tuple[float, ...]) -> Tuple[np.ndarray, ...]:
        """For every undistorted pixel: the raw pixel it comes from, as the flat index of the
        top-left neighbour, the bilinear weights, and whether all four neighbours exist."""
        v, u = np.mgrid[0:spec.height, 0:spec.width].astype(np.float64)
        xd, yd = distort_normalised((u - spec.cx) / spec.fx, (v - spec.cy) / spec.fy, k)
        su, sv = xd * spec.fx + spec.cx, yd * spec.fy + spec.cy
        u0, v0 = np.floor(su), np.floor(sv)
        inside = (u0 >= 0) & (v0 >= 0) & (u0 + 1 < spec.width) & (v0 + 1 < spec.height)
        u0 = np.where(inside, u0, 0).astype(np.intp)
        v0 = np.where(inside, v0, 0).astype(np.intp)
        au = (su - np.floor(su)).astype(np.float32)[..., None]
        av = (sv - np.floor(sv)).astype(np.float32)[..., None]
        return v0 * spec.width + u0, au, av, inside

    def colour(self, rgb: np.ndarray) -> np.ndarray:
        """The undistorted ``(H, W, 3)`` uint8 colour image (black where the raw image does not
        reach). Gray images come back as three equal channels."""
        img = np.asarray(rgb)
        if img.ndim == 2:
            img = np.repeat(img[..., None], 3, axis=2)
        img = img[..., :3]
        if img.dtype != np.uint8:
            img = np.clip(np.asarray(img, dtype=np.float64) * (255.0 if img.max() <= 1.0 else 1.0),
                          0, 255).astype(np.uint8)
        if self._map is None:
            return np.ascontiguousarray(img)
        base, au, av, inside = self._map
        w = self.spec.width
        flat = img.reshape(-1, 3).astype(np.float32)
        top = flat[base] * (1 - au) + flat[base + 1] * au
        bottom = flat[base + w] * (1 - au) + flat[base + w + 1] * au
        out = top * (1 - av) + bottom * av
        out[~inside] = 0.0
        return np.clip(out + 0.5, 0, 255).astype(np.uint8)

    def frame(self, rgb: np.ndarray, depth: np.ndarray) -> RgbdFrame:
        """The tracker's frame of the raw images (undistorted once, by the core)."""
        return RgbdFrame(rgb, depth, self.camera, depth_scale=self.depth_scale,
                         min_depth=self.min_depth, max_depth=self.max_depth)

    def depth(self, frame: RgbdFrame) -> np.ndarray:
        """Undistorted depth in metres, float32, 0 where missing (Open3D's convention)."""
        z = frame.depth(0)
        return np.where(np.isfinite(z), z, 0.0).astype(np.float32)
