"""Logging a run to rerun (https://rerun.io): images, depth, poses and the trajectory, per frame.

Entities (world frame = the first camera's frame: x right, y down, z forward)::

    world                          ViewCoordinates RDF (static)
    world/camera                   Transform3D: T_world_cam of the frame (camera -> world)
    world/camera/image             Pinhole: the undistorted intrinsics (static)
    world/camera/image/rgb         the undistorted colour image (JPEG)
    world/camera/image/depth       DepthImage: the undistorted depth (millimetres, meter=1000),
                                   under the Pinhole, so the viewer shows it in 3D
    world/trajectory               LineStrips3D: the camera positions so far
    world/keyframes                Points3D: keyframe positions (keyframe mode, or given)
    world/loop_edges               LineStrips3D: loop/graph edges between keyframes (given)
    residuals/photometric          the residual image, reference pixels (with residuals=True)
    residuals/weight               the robust weight image (with residuals=True)
    tracking/{ms,inlier_ratio,failed}  Scalars per frame

Timelines: ``frame`` (sequence index) and ``time`` (the frame's timestamp, as seconds since
1970 like TUM's stamps).

The images of a frame are read again from the sequence when it is logged (so tracking itself
is unchanged), and undistorted as the tracker does (:mod:`densevo.recon.frames`). The residual
images are recomputed in numpy (:mod:`densevo.viz.residuals`).

Keyframes and loop edges of a pose graph (e.g. SLAM) are logged through
:meth:`RerunLogger.log_graph`: keyframe poses ``{id: T_world_cam}`` and edges ``[(id_a, id_b),
...]``; it can be called at any time (the current frame time) and replaces the previous graph.

rerun is the optional extra ``[viz]`` (``rerun-sdk>=0.41,<0.42``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Callable, Dict, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from ..extras import require
from ..io.camera_presets import CameraSpec
from ..odometry import FrameResult
from ..recon.frames import FrameUndistorter
from .residuals import photometric_residuals

__all__ = ["RerunLogger", "residual_colours"]

#: rerun entity paths (see the module docstring).
CAMERA = "world/camera"
IMAGE = "world/camera/image"
RGB = "world/camera/image/rgb"
DEPTH = "world/camera/image/depth"
TRAJECTORY = "world/trajectory"
KEYFRAMES = "world/keyframes"
LOOP_EDGES = "world/loop_edges"
RESIDUAL = "residuals/photometric"
WEIGHT = "residuals/weight"


def residual_colours(residual: np.ndarray, limit: float) -> np.ndarray:
    """A signed residual image as RGB uint8: blue negative, white 0, red positive, saturated at
    ``+-limit``; black where there is no residual (NaN)."""
    t = np.clip(np.nan_to_num(residual, nan=0.0) / max(limit, 1e-12), -1.0, 1.0)
    out = np.empty(residual.shape + (3,), dtype=np.float64)
    pos, neg = np.clip(t, 0, 1), np.clip(-t, 0, 1)
    out[..., 0] = 1.0 - neg
    out[..., 1] = 1.0 - pos - neg
    out[..., 2] = 1.0 - pos
    out[~np.isfinite(residual)] = 0.0
    return (out * 255.0 + 0.5).astype(np.uint8)


class RerunLogger:
    """Logs a run to a rerun recording: saved to ``save`` (an ``.rrd`` file), or sent to the
    viewer listening on rerun's default port (``connect=True``), or to a new viewer
    (``spawn=True``).

    Args:
        camera: the camera of the raw images.
        read_frame: ``index -> (rgb, raw depth)`` (e.g. ``sequence.read_frame``).
        depth_scale, min_depth, max_depth: the tracker's depth settings.
        keyframes: log keyframe positions from :attr:`FrameResult.keyframe` (keyframe mode;
            in frame mode every frame is a reference, so this is off).
        residuals: also log the residual and weight images of every tracked frame.
        min_gradient: the tracker's point selection threshold (for the residual images).
        jpeg_quality: quality of the compressed colour images (None: uncompressed).
    """

    def __init__(
        self,
        camera: CameraSpec,
        read_frame: Callable[[int], Tuple[np.ndarray, np.ndarray]],
        *,
        save: Optional[Path] = None,
        connect: bool = False,
        spawn: bool = False,
        depth_scale: float = 5000.0,
        min_depth: float = 0.1,
        max_depth: float = 10.0,
        keyframes: bool = False,
        residuals: bool = False,
        min_gradient: float = 0.025,
        jpeg_quality: Optional[int] = 85,
        name: str = "densevo",
        feature: str = "--rerun",
    ) -> None:
        rr = require("viz", feature)
        self._rr = rr
        self.rec = rr.RecordingStream("densevo")
        self.rec.send_recording_name(name)
        if save is not None:
            self.rec.save(str(save))
        elif connect:
            self.rec.connect_grpc()
        elif spawn:
            self.rec.spawn(connect=True)
        self._read_frame = read_frame
        self._undistort = FrameUndistorter(camera, depth_scale, min_depth, max_depth)
        self._keyframes = bool(keyframes)
        self._residuals = bool(residuals)
        self._min_gradient = float(min_gradient)
        self._jpeg = jpeg_quality
        self._positions: List[np.ndarray] = []
        self._keyframe_positions: List[np.ndarray] = []
        self._reference: Optional[Tuple[int, Any]] = None  # (index, RgbdFrame) of the reference
        K = self._undistort.K
        self.rec.log("world", rr.ViewCoordinates.RDF, static=True)
        self.rec.log(IMAGE, rr.Pinhole(image_from_camera=K, resolution=[camera.width,
                                                                         camera.height],
                                       camera_xyz=rr.ViewCoordinates.RDF), static=True)
        self.frames = 0

    # -- per frame --------------------------------------------------------------------------------

    def set_time(self, index: int, timestamp: float) -> None:
        self.rec.set_time("frame", sequence=int(index))
        self.rec.set_time("time", timestamp=float(timestamp))  # seconds since 1970

    def log_result(self, result: FrameResult) -> None:
        """Log one tracked frame (the ``on_frame`` hook of a run)."""
        rr = self._rr
        rec = self.rec
        self.set_time(result.index, result.timestamp)
        T = np.asarray(result.T_world_cam, dtype=np.float64)
        rec.log(CAMERA, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        rgb, raw_depth = self._read_frame(result.index)
        frame = self._undistort.frame(rgb, raw_depth)
        colour = self._undistort.colour(rgb)
        image = rr.Image(colour)
        rec.log(RGB, image.compress(jpeg_quality=self._jpeg) if self._jpeg else image)
        depth = self._undistort.depth(frame)
        depth_mm = np.clip(np.round(depth * 1000.0), 0, 65535).astype(np.uint16)
        rec.log(DEPTH, rr.DepthImage(depth_mm, meter=1000.0))
        self._positions.append(T[:3, 3].copy())
        rec.log(TRAJECTORY, rr.LineStrips3D([np.array(self._positions)], colors=[[255, 160, 0]]))
        if self._keyframes and result.keyframe:
            self._keyframe_positions.append(T[:3, 3].copy())
            rec.log(KEYFRAMES, rr.Points3D(np.array(self._keyframe_positions), radii=0.01,
                                           colors=[[0, 200, 255]]))
        rec.log("tracking/ms", rr.Scalars(float(result.ms)))
        rec.log("tracking/failed", rr.Scalars(0.0 if result.ok else 1.0))
        if np.isfinite(result.inlier_ratio):
            rec.log("tracking/inlier_ratio", rr.Scalars(float(result.inlier_ratio)))
        if self._residuals:
            self._log_residuals(result, frame)
        if result.keyframe:
            self._reference = (int(result.index), frame)
        self.frames += 1

    def _log_residuals(self, result: FrameResult, frame: Any) -> None:
        rr = self._rr
        ref = self._reference
        if ref is None or ref[0] != result.reference_index or not result.ok:
            return  # first frame, reference not seen (resumed run), or no estimate
        residual, weight, sigma = photometric_residuals(
            ref[1].intensity(0), ref[1].depth(0), frame.intensity(0), self._undistort.K,
            result.T_cur_ref, min_gradient=self._min_gradient,
        )
        limit = 3.0 * sigma if np.isfinite(sigma) and sigma > 0 else 0.1
        self.rec.log(RESIDUAL, rr.Image(residual_colours(residual, limit)))
        w8 = (np.nan_to_num(weight, nan=0.0) * 255.0 + 0.5).astype(np.uint8)
        self.rec.log(WEIGHT, rr.Image(w8))
        self.rec.log("tracking/sigma", rr.Scalars(float(sigma)))

    # -- pose graph (SLAM) ------------------------------------------------------------------------

    def log_graph(self, keyframe_poses: Mapping[Any, np.ndarray],
                  edges: Sequence[Tuple[Any, Any]] = ()) -> None:
        """Keyframes ``{id: T_world_cam}`` and edges ``[(id_a, id_b), ...]`` between them (e.g.
        loop closures), at the current time; replaces what the last call logged."""
        rr = self._rr
        ids = list(keyframe_poses)
        positions = {k: np.asarray(keyframe_poses[k], dtype=np.float64)[:3, 3] for k in ids}
        self.rec.log(KEYFRAMES, rr.Points3D(np.array([positions[k] for k in ids]).reshape(-1, 3),
                                            radii=0.01, colors=[[0, 200, 255]]))
        strips = [np.array([positions[a], positions[b]]) for a, b in edges
                  if a in positions and b in positions]
        self.rec.log(LOOP_EDGES, rr.LineStrips3D(strips, colors=[[255, 0, 200]]))

    def close(self) -> Optional[str]:
        """Flush and close the recording (the ``.rrd`` file is complete afterwards). Returns
        None, or a one-line message when the data could not be delivered (a viewer that went
        away): the run's own results do not depend on it."""
        try:
            self.rec.flush(timeout_sec=30.0)
        except RuntimeError as exc:
            return f"rerun: the recording could not be delivered: {' '.join(str(exc).split())}"
        finally:
            self.rec.disconnect()
        return None


def read_entities(path: Path) -> Dict[str, Dict[str, Any]]:
    """What an ``.rrd`` holds, read with rerun's own reader: ``{entity path: {"rows": rows,
    "static": bool, "columns": set, "frames": [frame indices logged]}}``. For tests and checks."""
    rr = require("viz", "reading a recording")
    del rr
    from rerun.chunk import RrdReader

    out: Dict[str, Dict[str, Any]] = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        entry = out.setdefault(chunk.entity_path.lstrip("/"),
                               {"rows": 0, "static": True, "columns": set(), "frames": []})
        batch = chunk.to_record_batch()
        entry["rows"] += chunk.num_rows
        entry["static"] = entry["static"] and chunk.is_static
        entry["columns"].update(batch.schema.names)
        if "frame" in batch.schema.names:
            entry["frames"] += batch.column("frame").to_pylist()
    return out
