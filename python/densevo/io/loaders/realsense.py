"""RealSense recordings (``.bag`` from librealsense before 2.59, ``.db3`` from 2.59 on), read
with ``pyrealsense2`` (the optional extra ``densevo[realsense]``).

The recording is played back once, not in real time (every recorded frame is delivered, however
long decoding takes), through the sensors' callbacks; colour and depth frames are collected by
their own timestamps and paired with TUM's association rule, so a frame that does not come back
only loses its pair. When the depth stream's intrinsics differ from the colour stream's, depth is
registered to the colour camera (:class:`_Registration`). The depth scale comes from the device
(its depth units in metres; the scale is their inverse), the intrinsics from the colour stream
profile. Decoded frames are kept in a temporary folder (``.npy``), removed by :meth:`close`.

librealsense 2.59 records only ``.db3``; reading a ``.bag`` of an earlier version goes through the
same playback, but this version cannot write one to test it.
"""

from __future__ import annotations

import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Dict, Tuple

import numpy as np

from ...errors import InputError
from .._text import PathLike
from ..camera_presets import CameraSpec
from ..tum import associate
from .base import FrameSource

__all__ = ["RealSenseRecording", "looks_like_realsense"]


def looks_like_realsense(path: Path) -> bool:
    """A ``.bag`` / ``.db3`` whose topics are librealsense's (``/device_0/...``). Reading the
    topic list needs ``rosbags``; without it nothing is taken for a RealSense recording."""
    if not (path.is_file() and path.suffix.lower() in (".bag", ".db3")):
        return False
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        return False
    try:
        with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as reader:
            return any(c.topic.startswith("/device_0/") for c in reader.connections)
    except Exception:  # noqa: BLE001 - not a readable bag: let the ros loader report it
        return False


def _depth_scale_from_units(units: float) -> float:
    """Units per metre from metres per unit; 1e-4 m -> 10000 exactly (the device stores a
    float32, whose inverse is off by a few 1e-4)."""
    scale = 1.0 / float(units)
    return float(round(scale)) if abs(scale - round(scale)) < 1e-3 * scale else scale


class RealSenseRecording(FrameSource):
    """A RealSense recording (see the module docstring)."""

    loader = "realsense"

    def __init__(self, path: PathLike, max_difference: float = 0.02) -> None:
        try:
            import pyrealsense2 as rs
        except ImportError:
            raise InputError(
                "reading RealSense recordings needs pyrealsense2: "
                "pip install \"densevo[realsense]\""
            ) from None
        p = Path(path)
        if not p.is_file():
            raise InputError(f"RealSense recording not found: {p}")
        self.root = p.resolve()
        self.name = p.stem
        self._tmp = Path(tempfile.mkdtemp(prefix="densevo_realsense_"))
        try:
            self._decode(rs, p, max_difference)
        except BaseException:
            self.close()
            raise

    def _decode(self, rs, p: Path, max_difference: float) -> None:
        where = str(self.root)
        try:
            device = rs.context().load_device(str(p))
        except RuntimeError as exc:
            raise InputError(f"cannot play RealSense recording {p}: {exc}") from None
        playback = device.as_playback()
        playback.set_real_time(False)
        sensors = playback.query_sensors()
        profiles = {}
        units = 0.0
        for sensor in sensors:
            for prof in sensor.get_stream_profiles():
                if prof.is_video_stream_profile() and prof.stream_type() in (
                        rs.stream.color, rs.stream.depth):
                    profiles[prof.stream_type()] = (sensor, prof.as_video_stream_profile())
            if sensor.is_depth_sensor():
                try:
                    units = sensor.as_depth_sensor().get_depth_scale()
                except RuntimeError:
                    units = 0.0
        if rs.stream.color not in profiles or rs.stream.depth not in profiles:
            raise InputError(
                f"{where}: needs a colour and a depth stream, found "
                f"{', '.join(str(s) for s in profiles) or 'none'}"
            )
        if not units > 0:
            raise InputError(f"{where}: the recording has no depth scale (depth units); it "
                             "cannot be read without one")
        colour_profile = profiles[rs.stream.color][1]
        depth_profile = profiles[rs.stream.depth][1]
        fmt = colour_profile.format()
        if fmt not in (rs.format.rgb8, rs.format.bgr8, rs.format.rgba8, rs.format.bgra8,
                       rs.format.y8):
            raise InputError(f"{where}: colour format {fmt} is not supported "
                             "(rgb8, bgr8, rgba8, bgra8, y8)")
        if depth_profile.format() != rs.format.z16:
            raise InputError(f"{where}: depth format {depth_profile.format()} is not z16")
        ci, di = colour_profile.get_intrinsics(), depth_profile.get_intrinsics()
        register = None
        if (ci.width, ci.height, ci.fx, ci.fy, ci.ppx, ci.ppy) != (
                di.width, di.height, di.fx, di.fy, di.ppx, di.ppy):
            register = _Registration(di, ci, depth_profile.get_extrinsics_to(colour_profile), units)

        colour: Dict[float, Path] = {}
        depth: Dict[float, Path] = {}
        lock = threading.Lock()
        errors = []

        def on_frame(frame) -> None:
            try:
                kind = frame.get_profile().stream_type()
                stamp = frame.get_timestamp()
                data = np.asanyarray(frame.get_data())
                with lock:
                    if kind == rs.stream.color and stamp not in colour:
                        colour[stamp] = self._store(f"c{len(colour)}", _rgb(rs, data, fmt))
                    elif kind == rs.stream.depth and stamp not in depth:
                        d = data.astype(np.uint16)
                        depth[stamp] = self._store(f"d{len(depth)}",
                                                   d if register is None else register(d))
            except Exception as exc:  # noqa: BLE001 - reported after playback
                errors.append(exc)

        used = {profiles[k][0] for k in profiles}
        opened = []
        try:
            for sensor in used:
                sensor.open([prof for k, (s, prof) in profiles.items() if s == sensor])
                opened.append(sensor)
            # Paused while the sensors start, so that no stream's first frames play unheard.
            playback.pause()
            for sensor in opened:
                sensor.start(on_frame)
            playback.resume()
            while playback.current_status() != rs.playback_status.stopped:
                time.sleep(0.005)
        finally:
            for sensor in opened:
                try:
                    sensor.stop()
                except RuntimeError:
                    pass
                sensor.close()
        if errors:
            raise InputError(f"{where}: cannot decode a frame: {errors[0]}")
        c_stamps = sorted(colour)
        d_stamps = sorted(depth)
        pairs = associate(np.array(c_stamps) / 1e3, np.array(d_stamps) / 1e3, max_difference)
        if not pairs:
            raise InputError(
                f"{where}: colour and depth have no frames in common ({len(c_stamps)} colour, "
                f"{len(d_stamps)} depth frames played back, none within {max_difference} s)"
            )
        self._colour = [colour[c_stamps[i]] for i, _ in pairs]
        self._depth = [depth[d_stamps[j]] for _, j in pairs]
        self.rgb_stamps = np.array([c_stamps[i] for i, _ in pairs]) / 1e3
        self.depth_stamps = np.array([d_stamps[j] for _, j in pairs]) / 1e3
        self.rgb_paths = [f"{self.root}@{t:.6f}" for t in self.rgb_stamps]
        self.depth_scale = _depth_scale_from_units(units)
        self.depth_scale_source = f"the device's depth units ({units:.6g} m)"
        coeffs = [float(x) for x in ci.coeffs]
        distortion = None
        if any(coeffs):
            if ci.model not in (rs.distortion.brown_conrady, rs.distortion.modified_brown_conrady):
                raise InputError(f"{where}: colour distortion model {ci.model} is not supported "
                                 "(Brown-Conrady); give --camera fx,fy,cx,cy")
            distortion = tuple(coeffs[:5])
        self.camera = CameraSpec(ci.fx, ci.fy, ci.ppx, ci.ppy, ci.width, ci.height, distortion)
        self.camera_source = "the colour stream profile"
        self.registered = register is not None

    def _store(self, name: str, array: np.ndarray) -> Path:
        path = self._tmp / f"{name}.npy"
        np.save(path, array)
        return path

    def _read(self, index: int) -> Tuple[np.ndarray, np.ndarray]:
        return np.load(self._colour[index]), np.load(self._depth[index])

    def close(self) -> None:
        tmp = getattr(self, "_tmp", None)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
            self._tmp = None


class _Registration:
    """Depth registered to the colour camera: every depth pixel back-projected with the depth
    intrinsics, moved by the depth-to-colour extrinsics and projected with the colour
    intrinsics (pinhole; lens distortion is not modelled here), the nearest depth winning where
    several land on one colour pixel."""

    def __init__(self, di, ci, extrinsics, units: float) -> None:
        self.units = float(units)
        # librealsense stores the rotation column-major (rs2_transform_point_to_point).
        self.R = np.array(extrinsics.rotation, dtype=np.float64).reshape(3, 3).T
        self.t = np.array(extrinsics.translation, dtype=np.float64)
        v, u = np.mgrid[0:di.height, 0:di.width].astype(np.float64)
        self.rays = np.stack([(u - di.ppx) / di.fx, (v - di.ppy) / di.fy, np.ones_like(u)], -1)
        self.ci = ci

    def __call__(self, raw: np.ndarray) -> np.ndarray:
        ci = self.ci
        valid = raw > 0
        z = raw[valid].astype(np.float64) * self.units  # metres, as the translation
        p = (self.rays[valid] * z[:, None]) @ self.R.T + self.t
        out = np.zeros((ci.height, ci.width), dtype=np.uint16)
        if z.size == 0:
            return out
        front = p[:, 2] > 0
        p = p[front]
        u = np.round(ci.fx * p[:, 0] / p[:, 2] + ci.ppx).astype(np.int64)
        v = np.round(ci.fy * p[:, 1] / p[:, 2] + ci.ppy).astype(np.int64)
        inside = (u >= 0) & (u < ci.width) & (v >= 0) & (v < ci.height)
        u, v, zc = u[inside], v[inside], p[inside, 2]
        order = np.argsort(-zc)  # far first, so that the nearest is written last
        raw_out = np.clip(np.round(zc[order] / self.units), 0, 0xFFFF).astype(np.uint16)
        out[v[order], u[order]] = raw_out
        return out


def _rgb(rs, data: np.ndarray, fmt) -> np.ndarray:
    if fmt == rs.format.y8:
        return np.repeat(data[..., None], 3, axis=2).astype(np.uint8)
    if fmt in (rs.format.bgr8, rs.format.bgra8):
        return np.ascontiguousarray(data[..., 2::-1])
    return np.ascontiguousarray(data[..., :3])
