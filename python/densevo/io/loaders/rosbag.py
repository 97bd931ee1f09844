"""ROS recordings without ROS: ROS 1 ``.bag`` and ROS 2 ``.db3`` / ``.mcap`` (a bag folder with
``metadata.yaml`` or the bare storage file), read with the pure-Python ``rosbags`` library.

Topics: colour and depth are ``sensor_msgs/Image`` topics told apart by their encoding (colour:
``rgb8``, ``bgr8``, ``rgba8``, ``bgra8``, ``mono8``; depth: ``16UC1``, ``32FC1``), the intrinsics
a ``sensor_msgs/CameraInfo`` topic (the one beside the colour topic when there are several). Any
of them can be named instead (``rgb_topic``, ``depth_topic``, ``info_topic``; on the command line
``--rgb-topic``, ``--depth-topic``, ``--camera-info-topic``).

Depth follows REP 118 (https://www.ros.org/reps/rep-0118.html): ``16UC1`` in millimetres (depth
scale 1000), ``32FC1`` in metres (returned as float32 metres, depth scale 1; NaN and inf become
0 = missing). Colour and depth are paired by their header stamps with TUM's association rule
(:func:`densevo.io.associate`, within ``max_difference`` seconds). The depth is taken to be
registered to the colour camera, whose ``CameraInfo`` gives the intrinsics (``K``, and ``D``
when the model is ``plumb_bob`` or ``rational_polynomial`` with five coefficients).

Messages are indexed once (header stamps) and read again by their log time when a frame is
needed, so a long recording is not held in memory.
"""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any, Dict, List, Optional, Tuple

import numpy as np

from ...errors import InputError
from .._text import PathLike
from ..camera_presets import CAMERA_PRESETS, CameraSpec
from ..tum import associate
from .base import FrameSource, scaled_camera

__all__ = ["RosBag", "decode_image", "looks_like_rosbag"]

IMAGE = "sensor_msgs/msg/Image"
CAMERA_INFO = "sensor_msgs/msg/CameraInfo"
COLOUR_ENCODINGS = ("rgb8", "bgr8", "rgba8", "bgra8", "mono8")
DEPTH_ENCODINGS = ("16uc1", "32fc1", "mono16")
ROS2_SUFFIXES = (".db3", ".mcap")


def looks_like_rosbag(path: Path) -> bool:
    """A ``.bag`` file, a ``.db3`` / ``.mcap`` file or a folder with ``metadata.yaml``."""
    if path.is_file():
        return path.suffix.lower() in (".bag",) + ROS2_SUFFIXES
    return path.is_dir() and (path / "metadata.yaml").is_file()


def _stamp(msg: Any) -> float:
    s = msg.header.stamp
    nsec = getattr(s, "nanosec", None)
    if nsec is None:
        nsec = getattr(s, "nsec", 0)
    return float(getattr(s, "sec", 0)) + 1e-9 * float(nsec)


def _rows(msg: Any, dtype: str, channels: int, where: str) -> np.ndarray:
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    item = np.dtype(dtype).itemsize * channels
    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data,
                         dtype=np.uint8)
    if step < w * item or data.size < step * h:
        raise InputError(
            f"{where}: image data of {data.size} bytes does not hold {w}x{h} pixels of "
            f"{item} bytes with a row step of {step}"
        )
    rows = data[: step * h].reshape(h, step)[:, : w * item]
    out = np.ascontiguousarray(rows).view(dtype)
    if bool(getattr(msg, "is_bigendian", 0)) and np.dtype(dtype).itemsize > 1:
        out = out.byteswap()
    return out.reshape(h, w, channels) if channels > 1 else out.reshape(h, w)


def decode_image(msg: Any, where: str, depth_scale: Optional[float] = None) -> np.ndarray:
    """A ``sensor_msgs/Image`` as a numpy array: colour as ``(H, W, 3)`` uint8 RGB, ``16UC1`` /
    ``mono16`` as uint16, ``32FC1`` as float32 metres (non-finite -> 0). ``where`` names the
    message in errors."""
    enc = str(msg.encoding).lower()
    if enc in ("rgb8", "bgr8"):
        img = _rows(msg, "u1", 3, where)
        return np.ascontiguousarray(img[..., ::-1]) if enc == "bgr8" else img
    if enc in ("rgba8", "bgra8"):
        img = _rows(msg, "u1", 4, where)[..., :3]
        return np.ascontiguousarray(img[..., ::-1] if enc == "bgra8" else img)
    if enc == "mono8":
        g = _rows(msg, "u1", 1, where)
        return np.repeat(g[..., None], 3, axis=2)
    if enc in ("16uc1", "mono16"):
        return _rows(msg, "<u2", 1, where).astype(np.uint16, copy=False)
    if enc == "32fc1":
        d = _rows(msg, "<f4", 1, where).astype(np.float32, copy=True)
        d[~np.isfinite(d)] = 0.0
        return d
    raise InputError(
        f"{where}: image encoding {msg.encoding!r} is not supported (colour: "
        f"{', '.join(COLOUR_ENCODINGS)}; depth: 16UC1, 32FC1)"
    )


def _camera_from_info(msg: Any, where: str) -> CameraSpec:
    K = np.asarray(getattr(msg, "k", None) if hasattr(msg, "k") else msg.K, dtype=np.float64)
    D = np.asarray(getattr(msg, "d", None) if hasattr(msg, "d") else msg.D, dtype=np.float64)
    model = str(getattr(msg, "distortion_model", "")).lower()
    if K.size != 9 or not np.all(np.isfinite(K)) or K[0] <= 0 or K[4] <= 0:
        raise InputError(f"{where}: CameraInfo K is not a valid camera matrix: {K.tolist()}")
    distortion = None
    if D.size and np.any(D != 0):
        if model not in ("plumb_bob", "rational_polynomial") or D.size < 5 or np.any(D[5:] != 0):
            raise InputError(
                f"{where}: distortion model {model!r} with {D.size} coefficients is not "
                "supported (plumb_bob k1 k2 p1 p2 k3); give --camera fx,fy,cx,cy[,k1,...]"
            )
        distortion = tuple(float(x) for x in D[:5])
    try:
        return CameraSpec(K[0], K[4], K[2], K[5], int(msg.width), int(msg.height), distortion)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None


class RosBag(FrameSource):
    """A ROS 1 or ROS 2 recording (see the module docstring)."""

    loader = "ros"

    def __init__(
        self,
        path: PathLike,
        rgb_topic: Optional[str] = None,
        depth_topic: Optional[str] = None,
        info_topic: Optional[str] = None,
        depth_scale: Optional[float] = None,
        max_difference: float = 0.02,
    ) -> None:
        try:
            from rosbags.highlevel import AnyReader
            from rosbags.typesys import Stores, get_typestore
        except ImportError:
            raise InputError(
                "reading ROS bags needs the 'rosbags' package: pip install \"densevo[ros]\""
            ) from None
        p = Path(path)
        if not p.exists():
            raise InputError(f"ROS bag not found: {p}")
        self.root = p.resolve()
        self.name = p.stem if p.is_file() else p.name
        self._lock = threading.Lock()
        self._reader = AnyReader([p], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        try:
            self._reader.open()
        except Exception as exc:  # rosbags raises its own error classes per format
            raise InputError(f"cannot open ROS bag {p}: {exc}") from None
        try:
            self._index(rgb_topic, depth_topic, info_topic, depth_scale, max_difference)
        except BaseException:
            self.close()
            raise

    # -- indexing ---------------------------------------------------------------------------

    def _first(self, conn: Any) -> Any:
        for c, _, raw in self._reader.messages(connections=[conn]):
            return self._reader.deserialize(raw, c.msgtype)
        return None

    def _pick(self, kind: str, named: Optional[str], candidates: List[Any],
              hints: Tuple[str, ...], flag: str, by_topic: Dict[str, List[Any]]) -> Any:
        where = str(self.root)
        if named is not None:
            conns = by_topic.get(named)
            if not conns:
                raise InputError(
                    f"{where}: no topic {named!r} ({flag}); topics: {', '.join(sorted(by_topic))}"
                )
            return conns[0]
        if not candidates:
            raise InputError(f"{where}: no {kind} topic found; name it with {flag}")
        if len(candidates) > 1:
            hinted = [c for c in candidates if any(h in c.topic.lower() for h in hints)]
            if len(hinted) == 1:
                return hinted[0]
            raise InputError(
                f"{where}: several {kind} topics ({', '.join(c.topic for c in candidates)}); "
                f"choose one with {flag}"
            )
        return candidates[0]

    def _index(self, rgb_topic: Optional[str], depth_topic: Optional[str],
               info_topic: Optional[str], depth_scale: Optional[float],
               max_difference: float) -> None:
        where = str(self.root)
        by_topic: Dict[str, List[Any]] = {}
        for c in self._reader.connections:
            by_topic.setdefault(c.topic, []).append(c)
        colour, depth = [], []
        encodings: Dict[str, str] = {}
        for topic, conns in by_topic.items():
            if conns[0].msgtype != IMAGE or topic in (rgb_topic, depth_topic):
                continue
            first = self._first(conns[0])
            if first is None:
                continue
            enc = str(first.encoding).lower()
            encodings[topic] = enc
            if enc in COLOUR_ENCODINGS:
                colour.append(conns[0])
            elif enc in DEPTH_ENCODINGS:
                depth.append(conns[0])
        rgb_conn = self._pick("colour image", rgb_topic, colour, ("rgb", "color", "colour"),
                              "--rgb-topic", by_topic)
        depth_conn = self._pick("depth image", depth_topic, depth,
                                ("registered", "aligned", "depth"), "--depth-topic", by_topic)
        for conn, flag in ((rgb_conn, "--rgb-topic"), (depth_conn, "--depth-topic")):
            if conn.msgtype != IMAGE:
                raise InputError(f"{where}: topic {conn.topic} ({flag}) is a {conn.msgtype}, "
                                 f"not a {IMAGE}")

        stamps: Dict[str, List[Tuple[float, int, int]]] = {rgb_conn.topic: [], depth_conn.topic: []}
        seen: Dict[Tuple[str, int], int] = {}
        depth_encoding = None
        for c, logtime, raw in self._reader.messages(connections=[rgb_conn, depth_conn]):
            msg = self._reader.deserialize(raw, c.msgtype)
            k = seen.get((c.topic, logtime), 0)
            seen[(c.topic, logtime)] = k + 1
            stamps[c.topic].append((_stamp(msg), logtime, k))
            if c is depth_conn and depth_encoding is None:
                depth_encoding = str(msg.encoding).lower()
        rgb_list, depth_list = stamps[rgb_conn.topic], stamps[depth_conn.topic]
        if not rgb_list or not depth_list:
            raise InputError(
                f"{where}: colour and depth have no frames in common ({rgb_conn.topic}: "
                f"{len(rgb_list)} messages, {depth_conn.topic}: {len(depth_list)} messages)"
            )
        pairs = associate([s[0] for s in rgb_list], [s[0] for s in depth_list], max_difference)
        if not pairs:
            raise InputError(
                f"{where}: colour and depth have no frames in common: no header stamps of "
                f"{rgb_conn.topic} ({len(rgb_list)}) and {depth_conn.topic} ({len(depth_list)}) "
                f"within {max_difference} s"
            )
        self.rgb_topic, self.depth_topic = rgb_conn.topic, depth_conn.topic
        self._rgb_conn, self._depth_conn = rgb_conn, depth_conn
        self._rgb_at = [rgb_list[i][1:] for i, _ in pairs]
        self._depth_at = [depth_list[j][1:] for _, j in pairs]
        self.rgb_stamps = np.array([rgb_list[i][0] for i, _ in pairs])
        self.depth_stamps = np.array([depth_list[j][0] for _, j in pairs])
        self.rgb_paths = [f"{self.root}:{self.rgb_topic}@{t:.6f}" for t in self.rgb_stamps]

        # Depth scale: from the encoding (REP 118), else the caller's.
        if depth_encoding == "32fc1":
            self.depth_scale, self.depth_scale_source = 1.0, "32FC1 depth in metres (REP 118)"
        elif depth_encoding == "16uc1":
            self.depth_scale = 1000.0
            self.depth_scale_source = "16UC1 depth in millimetres (REP 118)"
        elif depth_scale is not None:
            self.depth_scale, self.depth_scale_source = float(depth_scale), "--depth-scale"
        else:
            raise InputError(
                f"{where}: depth topic {self.depth_topic} has encoding {depth_encoding!r}, which "
                "does not say its depth scale; give --depth-scale (units per metre)"
            )
        self.depth_scale_fallback = False

        # Camera: the CameraInfo topic.
        infos = [cs[0] for t, cs in by_topic.items() if cs[0].msgtype == CAMERA_INFO]
        if info_topic is not None:
            conn = self._pick("CameraInfo", info_topic, infos, (), "--camera-info-topic", by_topic)
        elif len(infos) > 1:
            parent = self.rgb_topic.rsplit("/", 1)[0]
            beside = [c for c in infos if c.topic.rsplit("/", 1)[0] == parent]
            conn = beside[0] if len(beside) == 1 else self._pick(
                "CameraInfo", None, infos, (), "--camera-info-topic", by_topic)
        else:
            conn = infos[0] if infos else None
        rgb0, _ = self._read(0)
        height, width = rgb0.shape[:2]
        if conn is not None:
            info = self._first(conn)
            if info is None:
                raise InputError(f"{where}: CameraInfo topic {conn.topic} has no messages")
            self.camera = _camera_from_info(info, f"{where}:{conn.topic}")
            if (self.camera.width, self.camera.height) != (width, height):
                raise InputError(
                    f"{where}: {conn.topic} is for {self.camera.width}x{self.camera.height} "
                    f"images, but {self.rgb_topic} has {width}x{height}"
                )
            self.camera_source, self.camera_fallback = f"{conn.topic} (CameraInfo)", False
        else:
            self.camera = scaled_camera(CAMERA_PRESETS["ros"], width, height)
            self.camera_source = "TUM's default preset ros (the bag has no CameraInfo)"
            self.camera_fallback = True

    # -- reading ----------------------------------------------------------------------------

    def _message(self, conn: Any, at: Tuple[int, int], index: int) -> Any:
        logtime, k = at
        with self._lock:
            found = 0
            for c, _, raw in self._reader.messages(connections=[conn], start=logtime,
                                                   stop=logtime + 1):
                if found == k:
                    return self._reader.deserialize(raw, c.msgtype)
                found += 1
        raise InputError(f"{self.root}: message of frame {index} on {conn.topic} not found")

    def _read(self, index: int) -> Tuple[np.ndarray, np.ndarray]:
        where = f"{self.root}:{{}} frame {index}"
        rgb_msg = self._message(self._rgb_conn, self._rgb_at[index], index)
        depth_msg = self._message(self._depth_conn, self._depth_at[index], index)
        rgb = decode_image(rgb_msg, where.format(self.rgb_topic))
        if str(rgb_msg.encoding).lower() not in COLOUR_ENCODINGS:
            raise InputError(f"{where.format(self.rgb_topic)}: encoding {rgb_msg.encoding!r} is "
                             "not a colour encoding")
        depth = decode_image(depth_msg, where.format(self.depth_topic))
        if depth.ndim != 2:
            raise InputError(f"{where.format(self.depth_topic)}: encoding "
                             f"{depth_msg.encoding!r} is not a depth encoding")
        if rgb.shape[:2] != depth.shape:
            raise InputError(
                f"image sizes differ in {self.root} frame {index}: {self.rgb_topic} is "
                f"{rgb.shape[1]}x{rgb.shape[0]}, {self.depth_topic} is "
                f"{depth.shape[1]}x{depth.shape[0]}"
            )
        return rgb, depth

    def close(self) -> None:
        reader = getattr(self, "_reader", None)
        if reader is not None and getattr(reader, "isopen", True):
            try:
                reader.close()
            except Exception:  # noqa: BLE001 - closing a half-opened reader
                pass
            self._reader = None
