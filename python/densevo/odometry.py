"""Visual odometry: chaining pairwise dense alignments into a camera trajectory.

:class:`Odometry` tracks a stream of RGB-D frames. Every new frame is aligned
(:func:`densevo.align`) against a *reference* frame:

- ``mode='frame'``: the reference is the previous frame (frame-to-frame odometry, as evaluated in
  Kerl, Sturm, Cremers, "Robust Odometry Estimation for RGB-D Cameras", ICRA 2013).
- ``mode='keyframe'``: the reference is a keyframe that is kept while the alignment against it is
  still good, and replaced by the current frame when the camera has moved or turned too far from
  it, or when the uncertainty of the estimate has grown too much. The last test is the entropy
  ratio of Kerl, Sturm, Cremers, "Dense Visual SLAM for RGB-D Cameras", IROS 2013, Sec. IV-A:
  ``alpha = H(xi_{k:k+j}) / H(xi_{k:k+1})``, the differential entropy of the current estimate's
  covariance relative to that of the first frame tracked against the keyframe. Tracking against
  a keyframe drifts less than chaining every frame, because errors only add up when the
  keyframe changes.

Prediction (constant velocity): the relative motion of the last step, ``T_last_prev``, is assumed
to repeat. It is the initial guess of the next alignment and, with ``use_prior``, also the mean of
the motion prior (ICRA 2013, Sec. III-E). The state is kept as the world poses of the last two
frames (and of the reference) so that it can be restored exactly from written poses: the
velocity is always recomputed from those poses, in a live run as in a resumed one.

A frame *fails* when its alignment fails (``AlignResult.ok`` false; the frame is reported with
the alignment's status), when it has (almost) no valid depth (status ``'no_depth'``: it is not
aligned, because it could not serve as the reference of the next frame), or when the estimate
does not explain the current frame's depth (status ``'depth_mismatch'``, see
:func:`depth_agreement`). A failed frame takes the predicted pose and the covariance
:data:`UNKNOWN_COVARIANCE`, is counted in :attr:`Odometry.failures`, and becomes the new
reference (in keyframe mode a keyframe), so tracking goes on from it instead of from an older
frame the camera may have moved away from (after a jump, the frames that follow are tracked
against the first frame of the new place).

The depth check exists because the photometric consistency test of the alignment (the share of
residuals below ``AlignOptions.inlier_threshold``) can be met by chance: the intensities of
unrelated views of low-contrast scenes agree within 0.1 for 60-90 % of the pixels, so a
wrong estimate after a jump, or against a frame of another scene, can come back
``'converged'``. The depth of the current frame is not used by the photometric cost, so it is an
independent witness: a correct estimate moves the reference's points onto the current frame's
measured depth almost everywhere (>= 0.87 of them on TUM fr1/xyz, >= 0.97 on synthetic
sequences), a wrong one rarely (<= 0.25 in the same tests).

:func:`run_sequence` runs the odometry over a :class:`densevo.io.TumSequence`, decoding images in
a prefetching thread while the main thread aligns (the alignment releases the GIL).
"""

from __future__ import annotations

import difflib
import math
import time
import warnings
from collections import deque
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field, fields, replace
from typing import Any, Callable, Deque, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from ._core import AlignOptions, PinholeCamera, RgbdFrame, align
from .errors import InputError
from .io.camera_presets import CameraSpec
from .io.trajectory import Trajectory
from .io.tum import DEPTH_SCALE, TumSequence

__all__ = [
    "FrameResult",
    "FrameSkippedWarning",
    "Odometry",
    "OdometryOptions",
    "SequenceRun",
    "UNKNOWN_COVARIANCE",
    "align_options_from_dict",
    "align_options_to_dict",
    "depth_agreement",
    "differential_entropy",
    "run_sequence",
]

MODES = ("frame", "keyframe")

#: Default prior information (diagonal, ``[v; w]`` order, 1/m^2 and 1/rad^2). It has to be
#: weighed against the alignment's own information, which treats every pixel as an independent
#: measurement and is about 1e10 per axis for 640x480 TUM frames (a standard deviation of 10 um):
#: a prior with a physically plausible spread of millimetres (1e5) has no effect at all. 1e8 (a
#: 0.1 mm / 0.006 deg spread per frame, about 1 % of the image term) is the strongest value that
#: did not hurt on the first 37 frames of TUM fr1/xyz; 1e9 already doubled the ATE there.
DEFAULT_PRIOR_INFORMATION = (1.0e8, 1.0e8, 1.0e8, 1.0e8, 1.0e8, 1.0e8)

#: Covariance of a failed frame, whose pose is only the prediction: "nothing known" (1e6 m^2 and
#: rad^2 per axis), the value :func:`densevo.align` uses when it cannot compute one. Never the
#: covariance of the rejected estimate, which would claim a confidence the pose does not have.
UNKNOWN_COVARIANCE = np.eye(6) * 1.0e6

#: :func:`depth_agreement` needs at least this many comparable points to decide; with fewer
#: (sparse depth, little overlap) the depth check is not applied.
DEPTH_CHECK_MIN_POINTS = 100


# ------------------------------------------------------------------------------------------------
# options


def _align_field_names() -> Tuple[str, ...]:
    probe = AlignOptions()
    return tuple(
        name
        for name in dir(probe)
        if not name.startswith("_") and not callable(getattr(probe, name))
    )


#: Names of the :class:`densevo.AlignOptions` fields (settable attributes).
ALIGN_FIELDS: Tuple[str, ...] = _align_field_names()


def _plain(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def align_options_to_dict(options: AlignOptions) -> Dict[str, Any]:
    """All fields of an :class:`~densevo.AlignOptions` as plain Python values (JSON-ready).

    ``AlignOptions(**align_options_to_dict(o))`` is an equal copy of ``o``.
    """
    return {name: _plain(getattr(options, name)) for name in ALIGN_FIELDS}


def align_options_from_dict(values: Mapping[str, Any]) -> AlignOptions:
    """Build :class:`~densevo.AlignOptions` from a mapping of field names to values.

    Unknown names and bad values raise :class:`InputError` (a ``ValueError``) naming the field;
    type errors of the extension (e.g. a string for an integer field) are reported the same way.
    """
    unknown = sorted(set(values) - set(ALIGN_FIELDS))
    if unknown:
        raise InputError(
            f"unknown alignment option {unknown[0]!r} (known: {', '.join(ALIGN_FIELDS)})"
        )
    options = AlignOptions()
    for name, value in values.items():
        if isinstance(value, bool) and not isinstance(getattr(options, name), bool):
            # bool is an int in Python; "levels = true" in a config file is a mistake.
            raise InputError(f"alignment option {name}: expected a number, got {value!r}")
        try:
            setattr(options, name, value)
        except TypeError:
            current = getattr(options, name)
            expected = type(current).__name__ if not isinstance(current, np.ndarray) else "array"
            raise InputError(
                f"alignment option {name}: expected {expected}, got {value!r}"
            ) from None
        except ValueError as exc:
            raise InputError(f"alignment option {exc}") from None
    try:
        options.validate()
    except ValueError as exc:
        raise InputError(f"alignment options: {exc}") from None
    return options


def _copy_align(options: AlignOptions) -> AlignOptions:
    return align_options_from_dict(align_options_to_dict(options))


@dataclass
class OdometryOptions:
    """Settings of :class:`Odometry`.

    Attributes:
        mode: ``'frame'`` (align each frame with the previous one) or ``'keyframe'`` (align with
            the current keyframe). The default is the more accurate one on the TUM fr1/xyz data
            (37 frames of TUM fr1/xyz).
        align: :class:`densevo.AlignOptions` of every alignment (copied; its
            ``prior_information`` is replaced, see ``use_prior``).
        use_prior: use the constant-velocity prediction as a motion prior (ICRA 2013, Sec. III-E)
            with information ``prior_information``; when false the alignment has no prior.
        prior_information: 6 diagonal values (``[v; w]``, 1/m^2 and 1/rad^2) or a 6x6 matrix.
        keyframe_max_translation: keyframe mode: new keyframe when the camera is farther than
            this from the keyframe (metres).
        keyframe_max_rotation_deg: keyframe mode: new keyframe when the camera has turned more
            than this from the keyframe (degrees).
        keyframe_min_entropy_ratio: keyframe mode: new keyframe when the entropy ratio
            ``H(current) / H(first frame after the keyframe)`` falls below this (IROS 2013 uses
            0.9); 0 disables the test.
        depth_scale: raw uint16 depth units per metre (TUM: 5000).
        min_depth, max_depth: depth range kept by :class:`densevo.RgbdFrame` (metres).
        min_valid_depth: a frame with a smaller share of pixels with valid depth is not aligned
            and fails with status ``'no_depth'`` (0 disables the test).
        min_depth_agreement: an alignment that succeeded fails with status
            ``'depth_mismatch'`` when a smaller share of the reference points it moves into the
            current frame lands on the depth measured there (:func:`depth_agreement`; 0
            disables the test).
    """

    mode: str = "frame"
    align: AlignOptions = field(default_factory=AlignOptions)
    use_prior: bool = False
    prior_information: Any = DEFAULT_PRIOR_INFORMATION
    keyframe_max_translation: float = 0.15
    keyframe_max_rotation_deg: float = 10.0
    keyframe_min_entropy_ratio: float = 0.9
    depth_scale: float = DEPTH_SCALE
    min_depth: float = 0.1
    max_depth: float = 10.0
    min_valid_depth: float = 0.01
    min_depth_agreement: float = 0.5

    def validate(self) -> None:
        """Raise :class:`InputError` (a ``ValueError``) naming the first invalid field."""
        if self.mode not in MODES:
            raise InputError(f"mode must be 'frame' or 'keyframe', got {self.mode!r}")
        if not isinstance(self.align, AlignOptions):
            raise InputError(
                f"align must be a densevo.AlignOptions, got {type(self.align).__name__}"
            )
        if not isinstance(self.use_prior, (bool, np.bool_)):
            raise InputError(f"use_prior must be true or false, got {self.use_prior!r}")
        self.prior_matrix()
        for name, lo, allow_zero in (
            ("keyframe_max_translation", 0.0, False),
            ("keyframe_max_rotation_deg", 0.0, False),
            ("keyframe_min_entropy_ratio", 0.0, True),
            ("depth_scale", 0.0, False),
            ("min_depth", 0.0, True),
            ("max_depth", 0.0, False),
            ("min_valid_depth", 0.0, True),
            ("min_depth_agreement", 0.0, True),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float, np.number)):
                raise InputError(f"{name} must be a number, got {value!r}")
            try:
                value = float(value)
            except OverflowError:
                value = math.inf  # an integer beyond the float range: reported as not finite
            if not math.isfinite(value) or value < lo or (value == lo and not allow_zero):
                bound = ">= 0" if allow_zero else "> 0"
                raise InputError(f"{name} must be a finite number {bound}, got {value!r}")
        for name in ("min_valid_depth", "min_depth_agreement"):
            if float(getattr(self, name)) > 1.0:
                raise InputError(f"{name} must be a share in [0, 1], got {getattr(self, name)!r}")
        if self.keyframe_min_entropy_ratio >= 1.0:
            raise InputError(
                "keyframe_min_entropy_ratio must be below 1 (the first frame's ratio is 1), "
                f"got {self.keyframe_min_entropy_ratio!r}"
            )
        if self.min_depth >= self.max_depth:
            raise InputError(
                f"min_depth ({self.min_depth!r}) must be smaller than max_depth "
                f"({self.max_depth!r})"
            )

    def prior_matrix(self) -> np.ndarray:
        """``prior_information`` as a 6x6 symmetric positive semi-definite matrix."""
        try:
            P = np.asarray(self.prior_information, dtype=np.float64)
        except (TypeError, ValueError, OverflowError):
            raise InputError(
                f"prior_information must be 6 numbers or a 6x6 matrix, got "
                f"{self.prior_information!r}"
            ) from None
        if P.shape == (6,):
            P = np.diag(P)
        if P.shape != (6, 6):
            raise InputError(
                f"prior_information must be 6 numbers or a 6x6 matrix, got shape {P.shape}"
            )
        if not np.all(np.isfinite(P)):
            raise InputError("prior_information must be finite")
        if np.max(np.abs(P - P.T)) > 1e-9 * max(1.0, float(np.max(np.abs(P)))):
            raise InputError("prior_information must be symmetric")
        if np.min(np.linalg.eigvalsh(P)) < -1e-9 * max(1.0, float(np.max(np.abs(P)))):
            raise InputError("prior_information must be positive semi-definite")
        return P

    def effective_align(self) -> AlignOptions:
        """A copy of :attr:`align` with the prior information this odometry uses (zero without
        ``use_prior``)."""
        options = _copy_align(self.align)
        options.prior_information = self.prior_matrix() if self.use_prior else np.zeros((6, 6))
        return options

    def copy(self) -> "OdometryOptions":
        """A deep copy (the :class:`AlignOptions` too)."""
        return replace(self, align=_copy_align(self.align))

    def to_dict(self) -> Dict[str, Any]:
        """Plain values (JSON-ready): the odometry fields and ``align`` as a nested dict."""
        out: Dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            out[f.name] = align_options_to_dict(value) if f.name == "align" else _plain(value)
        return out

    @classmethod
    def field_names(cls) -> Tuple[str, ...]:
        """Names of the odometry fields (without ``align``)."""
        return tuple(f.name for f in fields(cls) if f.name != "align")

    @classmethod
    def from_dict(cls, values: Mapping[str, Any]) -> "OdometryOptions":
        """Build options from a flat or nested mapping, e.g. a parsed config file.

        Keys are odometry field names, :class:`AlignOptions` field names (flat), or ``align`` /
        ``odometry`` sub-mappings holding those. ``prior_information`` is the odometry field
        (it feeds the alignment when ``use_prior`` is on). Unknown keys and bad values raise
        :class:`InputError` naming the key.
        """
        odo: Dict[str, Any] = {}
        alg: Dict[str, Any] = {}
        names = cls.field_names()

        def take(key: str, value: Any, section: Optional[str]) -> None:
            # prior_information belongs to the odometry in any section: it is what use_prior
            # switches on, so an alignment-level copy would be silently overwritten.
            if key in names and (section != "align" or key == "prior_information"):
                odo[key] = value
            elif key in ALIGN_FIELDS and section != "odometry":
                alg[key] = value
            else:
                where = f"[{section}] " if section else ""
                known = {"align": ALIGN_FIELDS, "odometry": names}.get(
                    str(section), names + ALIGN_FIELDS
                )
                close = difflib.get_close_matches(str(key), known, n=1)
                hint = (
                    f"did you mean {close[0]!r}?" if close else
                    f"odometry options: {', '.join(names)}; alignment options: "
                    f"{', '.join(ALIGN_FIELDS)}"
                )
                raise InputError(f"unknown option {where}{key!r} ({hint})")

        for key, value in values.items():
            if key in ("align", "odometry") and isinstance(value, Mapping):
                for sub_key, sub_value in value.items():
                    take(sub_key, sub_value, key)
            else:
                take(key, value, None)
        for key in ("keyframe_max_translation", "keyframe_max_rotation_deg",
                    "keyframe_min_entropy_ratio", "depth_scale", "min_depth", "max_depth",
                    "min_valid_depth", "min_depth_agreement"):
            if key in odo and isinstance(odo[key], int) and not isinstance(odo[key], bool):
                try:
                    odo[key] = float(odo[key])
                except OverflowError:
                    raise InputError(f"{key} must be a finite number, got an integer beyond "
                                     "the range of floating point numbers") from None
        options = cls(align=align_options_from_dict(alg), **odo)
        options.validate()
        return options


# ------------------------------------------------------------------------------------------------
# results


@dataclass
class FrameResult:
    """Outcome of tracking one frame.

    Attributes:
        index: frame index (the sequence index in :func:`run_sequence`).
        timestamp: the frame's timestamp (s).
        T_world_cam: 4x4 estimated pose (maps camera points into the world frame).
        T_cur_ref: 4x4 motion from the reference frame (previous frame or keyframe) into this
            frame, as estimated, or as predicted when the alignment failed.
        covariance: 6x6 covariance of the alignment (``[v; w]``, of ``delta`` in
            ``T_true = T_cur_ref @ exp(delta)``), as returned by :func:`densevo.align`; zero for
            the first frame, whose pose defines the world frame; :data:`UNKNOWN_COVARIANCE`
            for a failed frame.
        status: ``'first'`` for the first frame; ``'no_depth'`` for a frame without usable
            depth (not aligned); ``'depth_mismatch'`` when the alignment succeeded but failed
            the depth check; else the alignment's status (``AlignResult.status``).
        ok: false when the frame failed (the pose is then the prediction).
        iterations: Gauss-Newton/LM iterations over all levels.
        keyframe: this frame became the reference of the following frames (every frame in
            frame mode; in keyframe mode the first frame, new keyframes and failed frames).
        ms: alignment time in milliseconds.
        reference_index: index of the frame it was aligned against (-1 for the first frame).
        entropy_ratio: keyframe mode: ``H(this) / H(first frame after the keyframe)``; NaN
            when not computed.
        inlier_ratio: the alignment's ``AlignResult.inlier_ratio``; NaN when not aligned.
        depth_agreement: :func:`depth_agreement` of the estimate; NaN when not computed.
    """

    index: int
    timestamp: float
    T_world_cam: np.ndarray
    T_cur_ref: np.ndarray
    covariance: np.ndarray
    status: str
    ok: bool
    iterations: int
    keyframe: bool
    ms: float
    reference_index: int = -1
    entropy_ratio: float = float("nan")
    inlier_ratio: float = float("nan")
    depth_agreement: float = float("nan")


class FrameSkippedWarning(UserWarning):
    """A frame of a sequence could not be read and was skipped."""


def differential_entropy(covariance: np.ndarray) -> float:
    """Differential entropy of a Gaussian with the given covariance (nats).

    ``H = 0.5 * ln((2 pi e)^n det(Sigma)) = 0.5 * (n (1 + ln 2 pi) + ln det Sigma)``
    (Kerl et al. IROS 2013, Eq. 15). NaN when ``Sigma`` is not positive definite.
    """
    C = np.asarray(covariance, dtype=np.float64)
    n = C.shape[0]
    sign, logdet = np.linalg.slogdet(C)
    if sign <= 0 or not math.isfinite(logdet):
        return float("nan")
    return 0.5 * (n * (1.0 + math.log(2.0 * math.pi)) + float(logdet))


def _check_level(frame: RgbdFrame) -> int:
    """Pyramid level of the depth check: the coarsest one at least 80 pixels wide (80x60 for
    640x480 frames), where a few thousand points decide in well under a millisecond."""
    level = 0
    while level + 1 < frame.max_levels and (frame.width >> (level + 1)) >= 80:
        level += 1
    return level


def depth_agreement(
    reference: RgbdFrame, current: RgbdFrame, T_cur_ref: np.ndarray,
    tolerance: float = 0.03, tolerance_abs: float = 0.01,
) -> Tuple[float, int]:
    """How well ``T_cur_ref`` explains the current frame's depth: ``(share, compared)``.

    Every reference pixel with valid depth (on a coarse pyramid level, see ``_check_level``) is
    back-projected, moved into the current camera by ``T_cur_ref`` and projected (nearest
    pixel). ``compared`` counts the points that land in front of the camera, inside the image,
    on a pixel with valid depth; ``share`` is the fraction of them whose predicted depth ``z``
    is within ``tolerance_abs + tolerance * z`` of the measured one (NaN when none is
    compared). The tolerance covers Kinect noise (about 1.5 % at 4 m), the averaging of depth
    on coarse levels and a little occlusion; a wrong motion sends most points to the wrong
    surface. Both frames must have the same size.
    """
    if reference.width != current.width or reference.height != current.height:
        raise InputError("depth_agreement: the frames differ in size")
    T = np.asarray(T_cur_ref, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError("depth_agreement: T_cur_ref must be a finite 4x4 matrix")
    level = _check_level(reference)
    cam = reference.camera.at_level(level)
    z_ref = reference.depth(level)
    z_cur = current.depth(level)
    h, w = z_ref.shape
    v, u = np.nonzero(np.isfinite(z_ref))
    z = z_ref[v, u].astype(np.float64)
    p = np.stack(((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z))
    q = T[:3, :3] @ p + T[:3, 3:4]
    front = q[2] > 1e-6
    q = q[:, front]
    with np.errstate(invalid="ignore", over="ignore"):
        uq = np.rint(cam.fx * q[0] / q[2] + cam.cx)
        vq = np.rint(cam.fy * q[1] / q[2] + cam.cy)
    inside = (uq >= 0) & (uq <= w - 1) & (vq >= 0) & (vq <= h - 1)
    measured = z_cur[vq[inside].astype(np.intp), uq[inside].astype(np.intp)]
    predicted = q[2][inside]
    valid = np.isfinite(measured)
    measured, predicted = measured[valid], predicted[valid]
    compared = int(measured.size)
    if compared == 0:
        return float("nan"), 0
    agree = np.abs(predicted - measured) <= tolerance_abs + tolerance * predicted
    return float(np.count_nonzero(agree)) / compared, compared


def _inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid motion, ``[R^T, -R^T t]`` (exact transpose, no general inversion)."""
    out = np.eye(4)
    Rt = T[:3, :3].T
    out[:3, :3] = Rt
    out[:3, 3] = -Rt @ T[:3, 3]
    return out


def _rotation_angle_deg(R: np.ndarray) -> float:
    # atan2 of sine and cosine parts: accurate for small angles, unlike arccos of the trace.
    s = 0.5 * math.sqrt(
        (R[2, 1] - R[1, 2]) ** 2 + (R[0, 2] - R[2, 0]) ** 2 + (R[1, 0] - R[0, 1]) ** 2
    )
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    return math.degrees(math.atan2(s, c))


def _as_pinhole(camera: Union[PinholeCamera, CameraSpec]) -> PinholeCamera:
    if isinstance(camera, PinholeCamera):
        return camera
    if isinstance(camera, CameraSpec):
        return PinholeCamera(
            camera.fx, camera.fy, camera.cx, camera.cy, camera.width, camera.height,
            None if camera.distortion is None else list(camera.distortion),
        )
    raise InputError(
        f"camera must be a densevo.PinholeCamera or densevo.io.CameraSpec, "
        f"got {type(camera).__name__}"
    )


def _check_pose(T: Any, name: str) -> np.ndarray:
    M = np.asarray(T, dtype=np.float64)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise InputError(f"{name} must be a finite 4x4 matrix")
    R = M[:3, :3]
    if np.max(np.abs(R.T @ R - np.eye(3))) > 1e-6 or np.linalg.det(R) <= 0:
        raise InputError(f"{name}: upper-left 3x3 block is not a rotation")
    return M.copy()


# ------------------------------------------------------------------------------------------------
# odometry


class Odometry:
    """Frame-to-frame or keyframe-based dense RGB-D odometry.

    ``Odometry(camera, options=None, initial_pose=None)``: ``camera`` is a
    :class:`densevo.PinholeCamera` or :class:`densevo.io.CameraSpec`; the first tracked frame
    gets ``initial_pose`` (default identity). Feed frames in time order with :meth:`track` or
    :meth:`track_frame`. Not thread-safe (one stream per object).
    """

    def __init__(
        self,
        camera: Union[PinholeCamera, CameraSpec],
        options: Optional[OdometryOptions] = None,
        initial_pose: Optional[np.ndarray] = None,
    ) -> None:
        self._camera = _as_pinhole(camera)
        opts = OdometryOptions() if options is None else options
        if not isinstance(opts, OdometryOptions):
            raise InputError(f"options must be OdometryOptions, got {type(opts).__name__}")
        opts.validate()
        self._options = opts.copy()
        self._align = self._options.effective_align()
        self._initial = np.eye(4) if initial_pose is None else _check_pose(
            initial_pose, "initial_pose"
        )
        self.reset()

    # -- state -----------------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget all frames; the next frame is tracked as the first one."""
        self._ref: Optional[RgbdFrame] = None
        self._ref_index = -1
        self._T_world_ref: Optional[np.ndarray] = None
        self._T_world_last: Optional[np.ndarray] = None
        self._T_world_prev: Optional[np.ndarray] = None
        self._first_entropy: Optional[float] = None
        #: Frames tracked so far (including the first and failed ones).
        self.frames = 0
        #: Frames whose alignment failed.
        self.failures = 0
        #: Frames that became a reference (see :attr:`FrameResult.keyframe`).
        self.keyframes = 0

    @property
    def camera(self) -> PinholeCamera:
        return self._camera

    @property
    def options(self) -> OdometryOptions:
        """A copy of the options in use."""
        return self._options.copy()

    @property
    def reference_index(self) -> int:
        """Index of the current reference frame (-1 before the first frame)."""
        return self._ref_index

    def make_frame(self, image: np.ndarray, depth: np.ndarray) -> RgbdFrame:
        """An :class:`RgbdFrame` with this odometry's camera and depth settings, prepared on as
        many threads as the alignment uses (thread-safe)."""
        o = self._options
        return RgbdFrame(
            image, depth, self._camera, depth_scale=float(o.depth_scale),
            min_depth=float(o.min_depth), max_depth=float(o.max_depth),
            threads=int(self._align.threads),
            finest_level=int(self._align.finest_level),
        )

    def _velocity(self) -> np.ndarray:
        """``T_last_prev``: the last relative motion, assumed to repeat (constant velocity)."""
        if self._T_world_prev is None:
            return np.eye(4)
        return _inverse(self._T_world_last) @ self._T_world_prev

    def predict(self) -> Optional[np.ndarray]:
        """Predicted ``T_world_cam`` of the next frame (None before the first frame)."""
        if self._T_world_last is None:
            return None
        return self._T_world_last @ _inverse(self._velocity())

    # -- tracking --------------------------------------------------------------------------------

    def track(
        self, image: np.ndarray, depth: np.ndarray, timestamp: float, index: Optional[int] = None
    ) -> FrameResult:
        """Track the next frame given as arrays (see :class:`densevo.RgbdFrame` for formats)."""
        return self.track_frame(self.make_frame(image, depth), timestamp, index)

    def track_frame(
        self, frame: RgbdFrame, timestamp: float, index: Optional[int] = None
    ) -> FrameResult:
        """Track the next frame. ``index`` defaults to the number of frames tracked before."""
        if not isinstance(frame, RgbdFrame):
            raise InputError(f"frame must be a densevo.RgbdFrame, got {type(frame).__name__}")
        idx = self.frames if index is None else int(index)
        stamp = float(timestamp)
        if self._ref is None:
            self._set_reference(frame, idx, self._initial.copy())
            self._T_world_last = self._initial.copy()
            self.frames = 1
            return FrameResult(
                index=idx, timestamp=stamp, T_world_cam=self._initial.copy(), T_cur_ref=np.eye(4),
                covariance=np.zeros((6, 6)), status="first", ok=True, iterations=0,
                keyframe=True, ms=0.0,
            )

        keyframe_mode = self._options.mode == "keyframe"
        velocity = self._velocity()
        T_world_pred = self._T_world_last @ _inverse(velocity)
        if keyframe_mode:
            # T_cur_kf predicted = T_cur_last * T_last_kf.
            initial = velocity @ (_inverse(self._T_world_last) @ self._T_world_ref)
        else:
            initial = velocity
        o = self._options
        t0 = time.perf_counter()
        result = None
        inliers = agreement = float("nan")
        if frame.valid_depth_ratio < o.min_valid_depth:
            # Not aligned: photometric alignment would not even look at this frame's depth, but
            # the frame is the next reference, and a reference without depth has no points.
            ok, status, iterations = False, "no_depth", 0
        else:
            result = align(
                self._ref, frame, self._align, initial=initial,
                prior_mean=initial if o.use_prior else None,
            )
            ok, status, iterations = bool(result.ok), str(result.status), int(result.iterations)
            inliers = float(result.inlier_ratio)
            if ok and o.min_depth_agreement > 0.0:
                agreement, compared = depth_agreement(self._ref, frame, result.T_cur_ref)
                if compared >= DEPTH_CHECK_MIN_POINTS and agreement < o.min_depth_agreement:
                    ok, status = False, "depth_mismatch"
        ms = 1000.0 * (time.perf_counter() - t0)

        ratio = float("nan")
        if ok:
            assert result is not None
            T_cur_ref = np.array(result.T_cur_ref, dtype=np.float64)
            T_world_cur = self._T_world_ref @ _inverse(T_cur_ref)
            covariance = np.array(result.covariance, dtype=np.float64)
        else:
            T_cur_ref = initial
            T_world_cur = T_world_pred
            covariance = UNKNOWN_COVARIANCE.copy()
            self.failures += 1

        if not keyframe_mode or not ok:
            new_reference = True
        else:
            ratio = self._entropy_ratio(covariance)
            new_reference = (
                float(np.linalg.norm(T_cur_ref[:3, 3])) > o.keyframe_max_translation
                or _rotation_angle_deg(T_cur_ref[:3, :3]) > o.keyframe_max_rotation_deg
                or (math.isfinite(ratio) and ratio < o.keyframe_min_entropy_ratio)
            )

        out = FrameResult(
            index=idx, timestamp=stamp, T_world_cam=T_world_cur.copy(), T_cur_ref=T_cur_ref.copy(),
            covariance=covariance, status=status, ok=ok, iterations=iterations,
            keyframe=new_reference, ms=ms, reference_index=self._ref_index, entropy_ratio=ratio,
            inlier_ratio=inliers, depth_agreement=agreement,
        )
        self._T_world_prev = self._T_world_last
        self._T_world_last = T_world_cur
        if new_reference:
            self._set_reference(frame, idx, T_world_cur)
        self.frames += 1
        return out

    def _set_reference(self, frame: RgbdFrame, index: int, T_world_ref: np.ndarray) -> None:
        self._ref = frame
        self._ref_index = index
        self._T_world_ref = T_world_ref
        self._first_entropy = None
        self.keyframes += 1

    def _entropy_ratio(self, covariance: np.ndarray) -> float:
        """IROS 2013 Eq. 16: ``H(xi_{k:k+j}) / H(xi_{k:k+1})``; the first frame after a keyframe
        sets the denominator. Differential entropies of these small covariances are negative and
        grow towards zero as the estimate gets less certain, so the ratio falls below 1. It is
        only meaningful while the first entropy is negative: NaN (test off) otherwise."""
        h = differential_entropy(covariance)
        if self._first_entropy is None:
            self._first_entropy = h
            return 1.0 if math.isfinite(h) else float("nan")
        h0 = self._first_entropy
        if not (math.isfinite(h) and math.isfinite(h0)) or h0 >= 0.0:
            return float("nan")
        return h / h0

    # -- restoring -------------------------------------------------------------------------------

    def reference_position(self, history: Sequence[FrameResult]) -> int:
        """Position in ``history`` of the frame that is the reference after it (whose images
        :meth:`restore` needs): the last frame in frame mode, the last keyframe otherwise."""
        if not history:
            raise InputError("cannot restore odometry from an empty history")
        if self._options.mode == "frame":
            return len(history) - 1
        for k in range(len(history) - 1, -1, -1):
            if history[k].keyframe:
                return k
        raise InputError("history has no keyframe (the first frame is always one)")

    def restore(self, history: Sequence[FrameResult], reference: RgbdFrame) -> None:
        """Continue after ``history``, the results of an earlier run with the same options.

        ``reference`` is the frame at :meth:`reference_position` of ``history``, rebuilt from its
        images. The state (reference, its pose, the last two poses, the keyframe's first entropy
        and the counters) is recomputed from ``history`` exactly as tracking had left it, so
        continuing gives the same poses as a run that was never interrupted, provided the poses
        and covariances in ``history`` are the exact values (not rounded).
        """
        if not isinstance(reference, RgbdFrame):
            raise InputError(
                f"reference must be a densevo.RgbdFrame, got {type(reference).__name__}"
            )
        pos = self.reference_position(history)
        self.reset()
        ref = history[pos]
        self._ref = reference
        self._ref_index = int(ref.index)
        self._T_world_ref = _check_pose(ref.T_world_cam, "history T_world_cam")
        self._T_world_last = _check_pose(history[-1].T_world_cam, "history T_world_cam")
        if len(history) >= 2:
            self._T_world_prev = _check_pose(history[-2].T_world_cam, "history T_world_cam")
        if self._options.mode == "keyframe" and pos + 1 < len(history) and history[pos + 1].ok:
            self._first_entropy = differential_entropy(history[pos + 1].covariance)
        self.frames = len(history)
        self.failures = sum(1 for r in history if not r.ok)
        self.keyframes = sum(1 for r in history if r.keyframe)


# ------------------------------------------------------------------------------------------------
# sequences


@dataclass
class SequenceRun:
    """Outcome of :func:`run_sequence`.

    Attributes:
        results: :class:`FrameResult` of every tracked frame, including a restored ``resume``
            history, in order.
        tracked: frames tracked in this call (without the restored ones).
        skipped: ``(index, message)`` of frames skipped in this call because they could not be
            read.
        total: number of frames in the range considered (``min(len(sequence), max_frames)``).
        next_index: the first frame index not processed (``total`` after a complete run).
        interrupted: stopped early by ``should_stop``.
        seconds: wall time of this call's frame loop.
        odometry: the :class:`Odometry` used (continue with it or inspect its counters).
    """

    results: List[FrameResult]
    tracked: int
    skipped: List[Tuple[int, str]]
    total: int
    next_index: int
    interrupted: bool
    seconds: float
    odometry: Odometry

    @property
    def failures(self) -> int:
        """Failed frames among :attr:`results`."""
        return sum(1 for r in self.results if not r.ok)

    @property
    def fps(self) -> float:
        """End-to-end frames per second of this call (reading, decoding and tracking)."""
        return self.tracked / self.seconds if self.seconds > 0 else float("nan")

    @property
    def median_ms(self) -> float:
        """Median alignment time (ms) over the aligned frames (not the first one, nor frames
        skipped for lack of depth)."""
        ms = [r.ms for r in self.results if r.status not in ("first", "no_depth")]
        return float(np.median(ms)) if ms else float("nan")

    @property
    def trajectory(self) -> Trajectory:
        """The estimated poses of :attr:`results` as a :class:`densevo.io.Trajectory`."""
        if not self.results:
            return Trajectory(np.zeros(0), np.zeros((0, 4, 4)))
        return Trajectory(
            np.array([r.timestamp for r in self.results]),
            np.stack([r.T_world_cam for r in self.results]),
        )


def _load(sequence: TumSequence, odometry: Odometry, index: int) -> RgbdFrame:
    """Read and build frame ``index``; any problem becomes an :class:`InputError` naming it."""
    rgb, depth = sequence.read_frame(index)
    try:
        return odometry.make_frame(rgb, depth)
    except ValueError as exc:
        raise InputError(f"frame {index} ({sequence.rgb_paths[index]}): {exc}") from None


def run_sequence(
    sequence: TumSequence,
    options: Optional[OdometryOptions] = None,
    max_frames: Optional[int] = None,
    on_frame: Optional[Callable[[FrameResult], Any]] = None,
    prefetch: int = 2,
    *,
    camera: Union[PinholeCamera, CameraSpec, None] = None,
    resume: Optional[Sequence[FrameResult]] = None,
    on_skip: Optional[Callable[[int, str], Any]] = None,
    should_stop: Optional[Callable[[], bool]] = None,
    initial_pose: Optional[np.ndarray] = None,
) -> SequenceRun:
    """Track the frames ``0 .. min(len(sequence), max_frames) - 1`` of a TUM sequence.

    Args:
        sequence: from :func:`densevo.io.load_sequence`.
        options: :class:`OdometryOptions` (default options when None).
        max_frames: only the first ``max_frames`` frames of the sequence.
        on_frame: called with each new :class:`FrameResult`, in order, from the calling thread.
        prefetch: frames read and built ahead in a background thread (0: read in the calling
            thread). Decoding PNGs overlaps with the alignment, which releases the GIL.
        camera: intrinsics (default: ``sequence.camera``, the preset of the folder name).
        resume: results of an earlier run (same sequence, options and camera) to continue from:
            the odometry is restored (:meth:`Odometry.restore`) and tracking goes on after the
            last of them.
        on_skip: called with ``(index, message)`` for a frame that cannot be read; without it a
            :class:`FrameSkippedWarning` naming the frame is issued. Such frames are skipped and
            counted, except the first frame of a run (or the reference of a resumed one), which
            raises :class:`InputError`: an unreadable start usually means unusable data.
        should_stop: polled before each frame; when it returns true the run ends early
            (``interrupted``), e.g. on a signal.
        initial_pose: ``T_world_cam`` of the first frame (default identity).
    """
    if prefetch < 0 or int(prefetch) != prefetch:
        raise InputError(f"prefetch must be an integer >= 0, got {prefetch!r}")
    if max_frames is not None and (int(max_frames) != max_frames or max_frames < 1):
        raise InputError(f"max_frames must be a positive integer, got {max_frames!r}")
    total = len(sequence) if max_frames is None else min(len(sequence), int(max_frames))
    odometry = Odometry(
        sequence.camera if camera is None else camera, options, initial_pose=initial_pose
    )
    results: List[FrameResult] = []
    start = 0
    if resume:
        results = list(resume)
        pos = odometry.reference_position(results)
        ref_index = int(results[pos].index)
        if not 0 <= ref_index < len(sequence):
            raise InputError(
                f"cannot resume: frame index {ref_index} is outside the sequence "
                f"({len(sequence)} frames)"
            )
        odometry.restore(results, _load(sequence, odometry, ref_index))
        start = int(results[-1].index) + 1

    indices = range(start, total)
    skipped: List[Tuple[int, str]] = []
    tracked = 0
    interrupted = False
    next_index = start

    def report_skip(index: int, message: str) -> None:
        skipped.append((index, message))
        if on_skip is not None:
            on_skip(index, message)
        else:
            warnings.warn(f"skipping frame {index}: {message}", FrameSkippedWarning, stacklevel=3)

    t0 = time.perf_counter()
    frames = _prefetched(sequence, odometry, indices, int(prefetch))
    try:
        for index, frame, error in frames:
            if should_stop is not None and should_stop():
                interrupted = True
                break
            if error is not None:
                if odometry.frames == 0:
                    raise error
                report_skip(index, str(error))
                next_index = index + 1
                continue
            result = odometry.track_frame(frame, float(sequence.timestamps[index]), index)
            results.append(result)
            tracked += 1
            next_index = index + 1
            if on_frame is not None:
                on_frame(result)
    finally:
        frames.close()
    seconds = time.perf_counter() - t0
    return SequenceRun(
        results=results, tracked=tracked, skipped=skipped, total=total, next_index=next_index,
        interrupted=interrupted, seconds=seconds, odometry=odometry,
    )


def _prefetched(sequence: TumSequence, odometry: Odometry, indices: range, prefetch: int):
    """Yield ``(index, frame or None, InputError or None)`` in order, with up to ``prefetch``
    frames being read ahead by one worker thread. Closing the generator cancels the frames not
    yet started and waits for the one being read."""
    if prefetch == 0:
        for index in indices:
            try:
                yield index, _load(sequence, odometry, index), None
            except InputError as exc:
                yield index, None, exc
        return
    pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="densevo-prefetch")
    pending: Deque[Tuple[int, "Future[RgbdFrame]"]] = deque()
    source = iter(indices)

    def submit_next() -> None:
        index = next(source, None)
        if index is not None:
            pending.append((index, pool.submit(_load, sequence, odometry, index)))

    try:
        for _ in range(prefetch):
            submit_next()
        while pending:
            index, future = pending.popleft()
            submit_next()
            try:
                frame = future.result()
            except InputError as exc:
                yield index, None, exc
            else:
                yield index, frame, None
    finally:
        for _, future in pending:
            future.cancel()
        pool.shutdown(wait=True)

