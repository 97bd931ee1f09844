"""Adapters that put densevo and its peers behind one frame-to-frame interface.

Every pairwise method is a class with

* ``set_threads(n)``: called once, before the first frame, in a fresh process;
* ``prepare(rgb, depth, camera, depth_scale) -> frame``: everything from decoded arrays
  (``rgb`` uint8 (H, W, 3), ``depth`` uint16, metres = value / ``depth_scale``, 0 = missing) to
  the method's own frame object, including its image pyramid where the method lets a caller
  build one ahead of the alignment;
* ``align(ref_frame, cur_frame, initial) -> (T_cur_ref, ok)``: the alignment call. ``T_cur_ref``
  maps points of the reference camera into the current camera (densevo's convention,
  ``p_cur = T_cur_ref @ p_ref``); ``initial`` is a guess in the same convention.

``camera`` is a :class:`densevo.io.CameraSpec`. Only densevo models lens distortion; the peers
use its pinhole part. :func:`self_check` verifies an adapter's convention on a rendered pair of
known motion; the benchmark refuses to run an adapter that fails it.

Peer versions targeted: OpenCV 5 (``cv2.Odometry``) and Open3D >= 0.17 (legacy
``o3d.pipelines.odometry`` and tensor ``o3d.t.pipelines.odometry``). Settings are each
library's defaults except where noted on the class.

``python bench/peers.py`` runs the self-check of every installed adapter, and checks that the
self-check rejects an adapter that returns the inverse motion.
"""

from __future__ import annotations

import importlib.util
import math
from typing import Callable, Dict, List, Tuple

import numpy as np

Pose = np.ndarray


def _as_pose(T) -> Pose:
    return np.array(T, dtype=np.float64).reshape(4, 4)


class PairMethod:
    """Base class of the frame-to-frame adapters (see the module docstring)."""

    #: Key used on the command line and in the results.
    name: str = ""
    #: Row label in the report.
    label: str = ""
    #: Library family (plot marker).
    family: str = ""
    #: Top-level module that must be importable.
    module: str = ""
    #: Whether ``align`` uses ``initial``; if not, it is ignored (and the report says so).
    supports_initial: bool = True

    def __init__(self) -> None:
        #: Free-form status of the last ``align`` call (e.g. densevo's AlignResult.status).
        self.last_status: str = ""

    def set_threads(self, n: int) -> None:
        raise NotImplementedError

    def prepare(self, rgb: np.ndarray, depth: np.ndarray, camera, depth_scale: float):
        raise NotImplementedError

    def align(self, ref, cur, initial: Pose) -> Tuple[Pose, bool]:
        raise NotImplementedError

    @staticmethod
    def versions() -> Dict[str, str]:
        return {}


# --------------------------------------------------------------------------------------------
# densevo
# --------------------------------------------------------------------------------------------


class DensevoAlign(PairMethod):
    """``densevo.align`` with default :class:`densevo.AlignOptions` except the given fields.

    The frame's pyramid is built lazily by densevo on first use; ``prepare`` touches the
    coarsest level used by the alignment so that the pyramid is built there, as it is in the
    peers' ``prepare``. Gradients and reference points stay lazy and are built inside ``align``
    (so part of densevo's per-frame preparation is counted as alignment; the totals compare).
    """

    family = "densevo"
    module = "densevo"

    def __init__(self, name: str, label: str, **options) -> None:
        super().__init__()
        self.name, self.label = name, label
        self._option_fields = dict(options)
        self._options = None
        self._camera_key = None
        self._camera = None

    def set_threads(self, n: int) -> None:
        import densevo

        self._options = densevo.AlignOptions(threads=int(n), **self._option_fields)

    def _pinhole(self, camera):
        import densevo

        key = (camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height,
               camera.distortion)
        if key != self._camera_key:
            self._camera_key = key
            self._camera = densevo.PinholeCamera(
                camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height,
                distortion=None if camera.distortion is None else list(camera.distortion))
        return self._camera

    def prepare(self, rgb, depth, camera, depth_scale):
        import densevo

        if self._options is None:
            self.set_threads(1)
        frame = densevo.RgbdFrame(rgb, depth, self._pinhole(camera), depth_scale=depth_scale,
                                  threads=self._options.threads,
                                  finest_level=self._options.finest_level)
        coarsest = min(self._options.levels, frame.max_levels) - 1
        frame.intensity(coarsest)
        return frame

    def align(self, ref, cur, initial):
        import densevo

        r = densevo.align(ref, cur, self._options, initial=np.asarray(initial, dtype=np.float64))
        self.last_status = r.status
        return _as_pose(r.T_cur_ref), bool(r.ok)

    @staticmethod
    def versions() -> Dict[str, str]:
        import densevo

        return {"densevo": getattr(densevo, "__version__", "unknown")}


# --------------------------------------------------------------------------------------------
# OpenCV
# --------------------------------------------------------------------------------------------


class OpenCVOdometry(PairMethod):
    """OpenCV's RGB-D odometry (Steinbruecker et al. 2011 photometric, ICP, or both).

    OpenCV 5: ``cv2.Odometry(cv2.OdometryType_<kind>, settings, cv2.OdometryAlgoType_COMMON)``
    with default :class:`cv2.OdometrySettings` plus the camera matrix; frames are
    ``cv2.OdometryFrame(depth, gray)`` prepared once with ``prepareFrame`` (pyramids, normals),
    so a frame serves as destination and then as source. ``compute(src, dst)`` returns ``Rt``
    with ``Rt * src = dst``: with src = reference and dst = current that is ``T_cur_ref``.
    ``compute`` takes no initial guess in OpenCV 5 (an ``Rt`` passed in is overwritten), so
    ``initial`` is ignored. Only the OpenCV 5 API is supported (the 4.x ``cv2.rgbd`` classes
    differ in construction and frame caching and are not exercised here).

    Gray images come from ``cv2.cvtColor(rgb, COLOR_RGB2GRAY)`` (the same BT.601 weights as
    densevo's), depth is float32 metres with 0 for missing values.
    """

    family = "OpenCV"
    module = "cv2"

    _KINDS = ("RGB", "RGB_DEPTH", "DEPTH")
    supports_initial = False

    def __init__(self, name: str, label: str, kind: str) -> None:
        super().__init__()
        if kind not in self._KINDS:
            raise ValueError(f"kind must be one of {list(self._KINDS)}, got {kind!r}")
        self.name, self.label, self.kind = name, label, kind
        self._odo = None
        self._K = None
        import cv2

        if not (hasattr(cv2, "Odometry") and hasattr(cv2, "OdometryFrame")):
            raise RuntimeError(f"OpenCV {cv2.__version__} has no cv2.Odometry (OpenCV 5 API)")

    def set_threads(self, n: int) -> None:
        import cv2

        cv2.setNumThreads(int(n))

    def _odometry(self, camera):
        import cv2

        K = np.array([[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]])
        if self._odo is not None and np.array_equal(K, self._K):
            return self._odo
        self._K = K
        settings = cv2.OdometrySettings()
        settings.setCameraMatrix(K.astype(np.float32))
        self._odo = cv2.Odometry(getattr(cv2, "OdometryType_" + self.kind), settings,
                                 cv2.OdometryAlgoType_COMMON)
        return self._odo

    def prepare(self, rgb, depth, camera, depth_scale):
        import cv2

        odo = self._odometry(camera)
        z = depth.astype(np.float32) * np.float32(1.0 / depth_scale)
        gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY) if self.kind != "DEPTH" else None
        frame = cv2.OdometryFrame(z, gray) if gray is not None else cv2.OdometryFrame(z)
        odo.prepareFrame(frame)
        return frame

    def align(self, ref, cur, initial):
        ok, Rt = self._odo.compute(ref, cur)
        T = _as_pose(Rt) if Rt is not None and np.size(Rt) == 16 else np.eye(4)
        return T, bool(ok) and bool(np.all(np.isfinite(T)))

    @staticmethod
    def versions() -> Dict[str, str]:
        import cv2

        return {"opencv": cv2.__version__}


# --------------------------------------------------------------------------------------------
# Open3D
# --------------------------------------------------------------------------------------------


def _open3d_threads(n: int) -> None:
    import open3d as o3d

    # Open3D's CPU kernels are OpenMP loops sized by its max-threads setting; OMP_NUM_THREADS is
    # also set by the benchmark before the process starts.
    if hasattr(o3d.utility, "set_max_threads"):
        o3d.utility.set_max_threads(int(n))


class Open3DLegacy(PairMethod):
    """``o3d.pipelines.odometry.compute_rgbd_odometry`` with a default ``OdometryOption``.

    ``compute_rgbd_odometry(source, target, ...)`` returns the motion that maps source points
    into the target camera: with source = reference, target = current that is ``T_cur_ref``;
    ``odo_init`` takes ``initial`` in the same convention. Frames are ``RGBDImage`` made by
    ``create_from_color_and_depth`` (intensity conversion, depth to float metres), truncated at
    the option's default ``depth_max`` so that the conversion does not discard depth the
    odometry would use. The pyramid is built inside the call (not exposed by the API).
    """

    family = "Open3D legacy"
    module = "open3d"

    def __init__(self, name: str, label: str, term: str) -> None:
        super().__init__()
        if term not in ("color", "hybrid"):
            raise ValueError(f"term must be 'color' or 'hybrid', got {term!r}")
        self.name, self.label, self.term = name, label, term
        self._intrinsic = None
        self._key = None
        self._option = None
        self._jacobian = None

    def set_threads(self, n: int) -> None:
        _open3d_threads(n)

    def prepare(self, rgb, depth, camera, depth_scale):
        import open3d as o3d

        key = (camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height)
        if key != self._key:
            self._key = key
            self._intrinsic = o3d.camera.PinholeCameraIntrinsic(
                camera.width, camera.height, camera.fx, camera.fy, camera.cx, camera.cy)
            odo = o3d.pipelines.odometry
            self._option = odo.OdometryOption()
            self._jacobian = (odo.RGBDOdometryJacobianFromColorTerm() if self.term == "color"
                              else odo.RGBDOdometryJacobianFromHybridTerm())
        return o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(rgb)),
            o3d.geometry.Image(np.ascontiguousarray(depth)),
            depth_scale=float(depth_scale), depth_trunc=float(self._option.depth_max),
            convert_rgb_to_intensity=True)

    def align(self, ref, cur, initial):
        import open3d as o3d

        ok, T, _info = o3d.pipelines.odometry.compute_rgbd_odometry(
            ref, cur, self._intrinsic, np.asarray(initial, dtype=np.float64), self._jacobian,
            self._option)
        T = _as_pose(T)
        return T, bool(ok) and bool(np.all(np.isfinite(T)))

    @staticmethod
    def versions() -> Dict[str, str]:
        import open3d as o3d

        return {"open3d": o3d.__version__}


class Open3DTensor(PairMethod):
    """``o3d.t.pipelines.odometry.rgbd_odometry_multi_scale`` on the CPU device.

    Defaults of the call (``depth_max`` 3 m, criteria 10/5/3 iterations, default
    ``OdometryLossParams``) except ``depth_scale``, which is a property of the data. The
    transform is ``init_source_to_target`` refined: with source = reference it is
    ``T_cur_ref``. The tensor API returns no success flag: ``ok`` is a finite transform with
    non-zero fitness (inlier fraction) and no exception. Frames are ``t.geometry.RGBDImage`` of
    the uint8 colour and uint16 depth; the pyramid is built inside the call.
    """

    family = "Open3D tensor"
    module = "open3d"

    def __init__(self, name: str, label: str, method: str) -> None:
        super().__init__()
        if method not in ("Intensity", "Hybrid"):
            raise ValueError(f"method must be 'Intensity' or 'Hybrid', got {method!r}")
        self.name, self.label, self.method_name = name, label, method
        self._K = None
        self._key = None
        self._depth_scale = 5000.0

    def set_threads(self, n: int) -> None:
        _open3d_threads(n)

    def prepare(self, rgb, depth, camera, depth_scale):
        import open3d as o3d

        key = (camera.fx, camera.fy, camera.cx, camera.cy)
        if key != self._key:
            self._key = key
            self._K = o3d.core.Tensor(np.array(
                [[camera.fx, 0.0, camera.cx], [0.0, camera.fy, camera.cy], [0.0, 0.0, 1.0]]))
        self._depth_scale = float(depth_scale)
        return o3d.t.geometry.RGBDImage(
            o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(rgb))),
            o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(depth))))

    def align(self, ref, cur, initial):
        import open3d as o3d

        odo = o3d.t.pipelines.odometry
        try:
            r = odo.rgbd_odometry_multi_scale(
                ref, cur, self._K, o3d.core.Tensor(np.asarray(initial, dtype=np.float64)),
                depth_scale=self._depth_scale, method=getattr(odo.Method, self.method_name))
        except RuntimeError as exc:
            self.last_status = f"exception: {exc}"[:200]
            return np.eye(4), False
        T = _as_pose(r.transformation.numpy())
        self.last_status = f"fitness={r.fitness:.3f}"
        return T, bool(np.all(np.isfinite(T))) and r.fitness > 0.0

    @staticmethod
    def versions() -> Dict[str, str]:
        import open3d as o3d

        return {"open3d": o3d.__version__}


# --------------------------------------------------------------------------------------------
# Registry
# --------------------------------------------------------------------------------------------


def _registry() -> Dict[str, Callable[[], PairMethod]]:
    def make(cls, name, *args, **kwargs):
        return lambda: cls(name, _LABELS[name], *args, **kwargs)

    # Photometric + geometric: the depth residuals, each term normalised by its own Student-t
    # scale, weighted 0.1. On fr1/xyz weight 1.0 gave 9.4 mm ATE, 0.3 gave 7.6 mm and 0.1
    # 4.9 mm (photometric alone 4.9 mm): Kinect depth carries systematic errors that an equal
    # weight lets dominate the photometric term.
    return {
        "densevo_photo_l0": make(DensevoAlign, "densevo_photo_l0"),
        "densevo_photo_l1": make(DensevoAlign, "densevo_photo_l1", finest_level=1),
        # The fixed-threshold selection of earlier versions, without a brightness model as they
        # were, for comparisons with them.
        "densevo_photo_l0_threshold": make(DensevoAlign, "densevo_photo_l0_threshold",
                                           selection="threshold", brightness="none"),
        "densevo_photo_l1_threshold": make(DensevoAlign, "densevo_photo_l1_threshold",
                                           selection="threshold", brightness="none",
                                           finest_level=1),
        "densevo_geo_l0": make(DensevoAlign, "densevo_geo_l0", geometric_weight=0.1),
        "densevo_geo_l1": make(DensevoAlign, "densevo_geo_l1", geometric_weight=0.1,
                               finest_level=1),
        # The joint photometric + depth term with a depth row on every tenth point and none at
        # steep depth, the most accurate configuration of docs/accuracy.md.
        "densevo_joint_l0": make(DensevoAlign, "densevo_joint_l0", joint_depth=True, joint_depth_stride=10,
                                 joint_max_depth_slope=2.0),
        "opencv_rgb": make(OpenCVOdometry, "opencv_rgb", "RGB"),
        "opencv_rgbd": make(OpenCVOdometry, "opencv_rgbd", "RGB_DEPTH"),
        "opencv_icp": make(OpenCVOdometry, "opencv_icp", "DEPTH"),
        "o3d_legacy_color": make(Open3DLegacy, "o3d_legacy_color", "color"),
        "o3d_legacy_hybrid": make(Open3DLegacy, "o3d_legacy_hybrid", "hybrid"),
        "o3d_t_intensity": make(Open3DTensor, "o3d_t_intensity", "Intensity"),
        "o3d_t_hybrid": make(Open3DTensor, "o3d_t_hybrid", "Hybrid"),
    }


#: Sequence-level methods (the densevo odometry pipeline); see :func:`odometry_methods`.
ODOMETRY_METHODS = ("densevo_odometry_frame", "densevo_odometry_keyframe", "densevo_slam")

#: Family and required module of every method name, without importing anything.
METHOD_INFO: Dict[str, Tuple[str, str]] = {
    "densevo_photo_l0": ("densevo", "densevo"), "densevo_photo_l1": ("densevo", "densevo"),
    "densevo_photo_l0_threshold": ("densevo", "densevo"),
    "densevo_photo_l1_threshold": ("densevo", "densevo"),
    "densevo_geo_l0": ("densevo", "densevo"), "densevo_geo_l1": ("densevo", "densevo"),
    "densevo_joint_l0": ("densevo", "densevo"),
    "densevo_odometry_frame": ("densevo", "densevo"),
    "densevo_odometry_keyframe": ("densevo", "densevo"),
    "densevo_slam": ("densevo", "gtsam"),
    "opencv_rgb": ("OpenCV", "cv2"), "opencv_rgbd": ("OpenCV", "cv2"),
    "opencv_icp": ("OpenCV", "cv2"),
    "o3d_legacy_color": ("Open3D legacy", "open3d"), "o3d_legacy_hybrid": ("Open3D legacy", "open3d"),
    "o3d_t_intensity": ("Open3D tensor", "open3d"), "o3d_t_hybrid": ("Open3D tensor", "open3d"),
}

ALL_METHODS: Tuple[str, ...] = tuple(METHOD_INFO)


def availability(name: str) -> Tuple[bool, str]:
    """Whether method ``name`` can run here, and why not (without importing heavy modules)."""
    if name not in METHOD_INFO:
        return False, f"unknown method {name!r}"
    module = METHOD_INFO[name][1]
    if importlib.util.find_spec(module) is None:
        return False, f"module {module!r} is not installed"
    if name in ODOMETRY_METHODS:
        return odometry_available()
    return True, ""


def create(name: str):
    """Instantiate the adapter ``name`` (imports its library): a :class:`PairMethod`, or a
    :class:`DensevoOdometry` for the names in :data:`ODOMETRY_METHODS`."""
    if name in ODOMETRY_METHODS:
        return create_odometry(name)
    reg = _registry()
    if name not in reg:
        raise KeyError(f"{name!r} is not a pairwise method; pairwise: {sorted(reg)}")
    return reg[name]()


# --------------------------------------------------------------------------------------------
# densevo's odometry pipeline (sequence level)
# --------------------------------------------------------------------------------------------


def odometry_available() -> Tuple[bool, str]:
    """Whether ``densevo.odometry.Odometry`` can be imported."""
    try:
        from densevo.odometry import Odometry, OdometryOptions  # noqa: F401
    except ImportError as exc:
        return False, f"densevo.Odometry is not available ({exc})"
    return True, ""


class DensevoOdometry:
    """``densevo.odometry.Odometry`` in frame-to-frame or keyframe mode (a sequence method).

    Unlike the pairwise adapters it keeps its own state: ``track(frame, timestamp)`` returns
    the world pose ``T_world_cam`` of the frame and whether its alignment succeeded. It uses
    its own constant-velocity prediction as the initial guess and its own policy on failure
    (the predicted pose). Default :class:`OdometryOptions` except ``mode`` and the thread
    count of its :class:`AlignOptions`. ``prepare`` is ``Odometry.make_frame`` plus touching the
    coarsest pyramid level, as for :class:`DensevoAlign`.
    """

    family = "densevo"
    module = "densevo"
    supports_initial = True

    def __init__(self, name: str, label: str, mode: str) -> None:
        self.name, self.label, self.mode = name, label, mode
        self.last_status = ""
        self._threads = 1
        self._odo = None

    def set_threads(self, n: int) -> None:
        self._threads = int(n)

    def prepare(self, rgb, depth, camera, depth_scale):
        if self._odo is None:
            import densevo
            from densevo.odometry import Odometry, OdometryOptions

            pinhole = densevo.PinholeCamera(
                camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height,
                distortion=None if camera.distortion is None else list(camera.distortion))
            options = OdometryOptions(mode=self.mode,
                                      align=densevo.AlignOptions(threads=self._threads),
                                      depth_scale=float(depth_scale))
            self._odo = Odometry(pinhole, options)
            self._levels = options.align.levels
        frame = self._odo.make_frame(rgb, depth)
        frame.intensity(min(self._levels, frame.max_levels) - 1)
        return frame

    def track(self, frame, timestamp: float) -> Tuple[Pose, bool]:
        r = self._odo.track_frame(frame, float(timestamp))
        self.last_status = r.status
        return _as_pose(r.T_world_cam), bool(r.ok)

    @staticmethod
    def versions() -> Dict[str, str]:
        return DensevoAlign.versions()


class DensevoSlam(DensevoOdometry):
    """``densevo.slam.Slam`` with default :class:`SlamOptions` (the ``--mode slam`` of
    ``densevo run``). ``track`` returns the live estimate, with the back end optimising in its
    thread; ``finish()`` runs the final optimisation and returns the optimised poses of all
    frames (which are the ones evaluated), with the back end's statistics."""

    def prepare(self, rgb, depth, camera, depth_scale):
        if self._odo is None:
            import densevo
            from densevo.odometry import OdometryOptions
            from densevo.slam import Slam, SlamOptions

            pinhole = densevo.PinholeCamera(
                camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height,
                distortion=None if camera.distortion is None else list(camera.distortion))
            odometry = OdometryOptions(mode="keyframe",
                                       align=densevo.AlignOptions(threads=self._threads),
                                       depth_scale=float(depth_scale))
            self._odo = Slam(pinhole, SlamOptions(odometry=odometry))
            self._levels = odometry.align.levels
        frame = self._odo.make_frame(rgb, depth)
        frame.intensity(min(self._levels, frame.max_levels) - 1)
        return frame

    def finish(self) -> Tuple[List[Pose], Dict[str, float]]:
        slam = self._odo
        slam.optimize()
        s = slam.stats
        info = {"keyframes": len(slam.graph), "loop_edges": s.loops,
                "loop_checks": s.loop_checks, "backend_lag_max": s.lag_max,
                "backend_lag_mean": s.lag_mean, "backend_seconds": s.seconds}
        return [r.T_world_cam for r in slam.results()], info

    @staticmethod
    def versions() -> Dict[str, str]:
        out = DensevoAlign.versions()
        try:
            import gtsam

            out["gtsam"] = getattr(gtsam, "__version__", "installed")
        except ImportError:
            pass
        return out


def create_odometry(name: str) -> DensevoOdometry:
    """Instantiate one of :data:`ODOMETRY_METHODS`."""
    if name == "densevo_odometry_frame":
        return DensevoOdometry(name, "densevo Odometry, frame mode", "frame")
    if name == "densevo_odometry_keyframe":
        return DensevoOdometry(name, "densevo Odometry, keyframe mode", "keyframe")
    if name == "densevo_slam":
        return DensevoSlam(name, "densevo Slam (--mode slam)", "slam")
    raise KeyError(f"{name!r} is not an odometry method; choose from {ODOMETRY_METHODS}")


def label(name: str) -> str:
    """Row label of a method name (without importing its library)."""
    return _LABELS.get(name, name)


_LABELS = {
    "densevo_photo_l0": "densevo photometric, level 0",
    "densevo_photo_l1": "densevo photometric, level 1",
    "densevo_photo_l0_threshold": "densevo photometric, level 0, fixed-threshold selection",
    "densevo_photo_l1_threshold": "densevo photometric, level 1, fixed-threshold selection",
    "densevo_geo_l0": "densevo photo+geometric, level 0",
    "densevo_geo_l1": "densevo photo+geometric, level 1",
    "densevo_joint_l0": "densevo joint photometric + depth (every 10th point), level 0",
    "densevo_odometry_frame": "densevo Odometry, frame mode",
    "densevo_odometry_keyframe": "densevo Odometry, keyframe mode",
    "densevo_slam": "densevo Slam (--mode slam)",
    "opencv_rgb": "OpenCV RGB",
    "opencv_rgbd": "OpenCV RGB_DEPTH",
    "opencv_icp": "OpenCV DEPTH (ICP)",
    "o3d_legacy_color": "Open3D legacy color term",
    "o3d_legacy_hybrid": "Open3D legacy hybrid term",
    "o3d_t_intensity": "Open3D tensor Intensity",
    "o3d_t_hybrid": "Open3D tensor Hybrid",
}


# --------------------------------------------------------------------------------------------
# Convention self-check
# --------------------------------------------------------------------------------------------


def pose_error(T_est: Pose, T_ref: Pose) -> Tuple[float, float]:
    """Translation (m) and rotation angle (deg) of ``T_ref^-1 T_est``."""
    E = np.linalg.solve(T_ref, T_est)
    c = np.clip((np.trace(E[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.linalg.norm(E[:3, 3])), float(math.degrees(math.acos(c)))


def _motion_size(T: Pose) -> Tuple[float, float]:
    return pose_error(T, np.eye(4))


def self_check(method: PairMethod, pair: dict, depth_scale: float = 5000.0) -> Tuple[bool, str]:
    """Check that ``method`` returns ``T_cur_ref`` (not its inverse) on a pair of known motion.

    ``pair`` holds ``ref_rgb``, ``cur_rgb`` (uint8), ``ref_depth``, ``cur_depth`` (uint16, raw),
    ``T_cur_ref`` and ``camera`` (fx, fy, cx, cy, width, height). Passing requires, from the
    identity as initial guess (and, for a method that uses ``initial``, from the true motion),
    a finite result that is within half the motion of ``T_cur_ref`` or of its inverse (else
    the convention cannot be told) and closer to ``T_cur_ref`` in translation and rotation. A
    result more than a quarter of the motion off passes with a warning in the message. A sequence method
    (with ``track``; give it a fresh instance) tracks the two frames and its second pose must
    be the inverse of ``T_cur_ref``. Returns ``(passed, message)``.
    """
    from densevo.io import CameraSpec

    fx, fy, cx, cy, w, h = pair["camera"]
    camera = CameraSpec(fx, fy, cx, cy, int(w), int(h))
    T_true = _as_pose(pair["T_cur_ref"])
    t_size, r_size = _motion_size(T_true)
    ref = method.prepare(pair["ref_rgb"], pair["ref_depth"], camera, depth_scale)
    cur = method.prepare(pair["cur_rgb"], pair["cur_depth"], camera, depth_scale)
    lines: List[str] = []
    passed = True
    if hasattr(method, "track"):
        # Sequence method: the first frame defines the world, so the second frame's pose
        # T_world_cur = T_ref_cur must be the inverse of the true T_cur_ref.
        def run(init):
            method.track(ref, 0.0)
            T_world_cur, ok = method.track(cur, 1.0 / 30.0)
            return np.linalg.inv(T_world_cur), ok

        starts = [("its own prediction", None)]
    else:
        def run(init):
            return method.align(ref, cur, init.copy())

        starts = [("identity", np.eye(4))]
        if method.supports_initial:
            starts.append(("true motion", T_true))
    for what, init in starts:
        T, ok = run(init)
        if T.shape != (4, 4) or not np.all(np.isfinite(T)):
            return False, f"initial {what}: non-finite or malformed result"
        et, er = pose_error(T, T_true)
        it, ir = pose_error(T, np.linalg.inv(T_true))
        lines.append(f"initial {what}: ok={ok} error to T_cur_ref {et * 1000:.2f} mm / {er:.3f} deg, "
                     f"to its inverse {it * 1000:.2f} mm / {ir:.3f} deg")
        # The convention is shown only by a result that moved at least half-way towards one
        # of the two candidates; it is right when that one is T_cur_ref in both parts.
        decisive = min(et, it) < 0.5 * t_size and min(er, ir) < 0.5 * r_size
        if not decisive:
            passed = False
            lines.append("inconclusive: the result is near neither the motion nor its inverse")
        elif not (et < it and er < ir):
            passed = False
            lines.append("the result matches the inverse motion: the adapter's convention is wrong")
        elif et > 0.25 * t_size or er > 0.25 * r_size:
            lines.append("warning: convention right, but off by more than a quarter of the motion")
    head = (f"self-check on a rendered pair ({t_size * 1000:.1f} mm, {r_size:.2f} deg): "
            + ("passed" if passed else "FAILED"))
    return passed, head + "; " + "; ".join(lines)


def make_check_pair(path) -> dict:
    """Render the self-check pair (noise-free, with a fixed 6-DoF motion) and save it as .npz."""
    from densevo import synth

    xi = np.array([0.03, -0.01, 0.02, 0.01, -0.02, 0.015])  # [v; w]: ~3.7 cm, ~1.5 deg
    p = synth.render_pair(xi, noise=False)
    cam = p["camera"]
    data = {
        "ref_rgb": p["ref_rgb"], "cur_rgb": p["cur_rgb"],
        "ref_depth": _depth16(p["ref_depth"]), "cur_depth": _depth16(p["cur_depth"]),
        "T_cur_ref": p["T_cur_ref"],
        "camera": np.array([cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height], np.float64),
    }
    np.savez_compressed(path, **data)
    return data


def load_check_pair(path) -> dict:
    with np.load(path) as d:
        return {k: d[k] for k in d.files}


def _depth16(z: np.ndarray, scale: float = 5000.0) -> np.ndarray:
    z = np.asarray(z, dtype=np.float64)
    ok = np.isfinite(z) & (z > 0)
    return np.where(ok, np.round(np.where(ok, z, 0.0) * scale), 0).clip(0, 65535).astype(np.uint16)


class _Inverted(PairMethod):
    """An adapter with the wrong convention (returns ``T_ref_cur``), to test the self-check."""

    def __init__(self, inner: PairMethod) -> None:
        super().__init__()
        self.inner = inner
        self.name, self.label, self.supports_initial = inner.name + "_inverted", "", False

    def set_threads(self, n: int) -> None:
        self.inner.set_threads(n)

    def prepare(self, rgb, depth, camera, depth_scale):
        return self.inner.prepare(rgb, depth, camera, depth_scale)

    def align(self, ref, cur, initial):
        T, ok = self.inner.align(ref, cur, initial)
        return np.linalg.inv(T), ok


def _main(argv=None) -> int:
    import argparse
    import tempfile
    from pathlib import Path

    parser = argparse.ArgumentParser(description="Self-check every installed adapter.")
    parser.add_argument("--pair", type=Path, default=None,
                        help="self-check pair (.npz); rendered into a temporary file if missing")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = args.pair or Path(tmp) / "pair.npz"
        pair = load_check_pair(path) if path.exists() else make_check_pair(path)
        bad = 0
        for name in ALL_METHODS:
            ok, why = availability(name)
            if not ok:
                print(f"{name}: skipped ({why})")
                continue
            m = create(name)
            m.set_threads(1)
            passed, message = self_check(m, pair)
            bad += not passed
            print(f"{name}: {message}")
        wrong = _Inverted(create("densevo_photo_l0"))
        wrong.set_threads(1)
        passed, message = self_check(wrong, pair)
        print(f"inverted densevo adapter (must fail): {message}")
        bad += passed
    print("all adapters passed" if not bad else f"{bad} check(s) did not give the expected result")
    return 1 if bad else 0


if __name__ == "__main__":
    import sys

    sys.exit(_main())
