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
:data:`UNKNOWN_COVARIANCE` and is counted in :attr:`Odometry.failures`. It is never chained
as if it were good: the reference stays the last good one (frame or keyframe), and the next
frame is aligned against it with the prediction (constant velocity through the failed frame's
predicted pose) as the initial guess. When that fails too, the frame is aligned against the
newest failed frame (if it has depth); if that succeeds, the failed frame becomes the reference
with its predicted pose, so that tracking restarts after a jump to another place instead of
failing against a frame the camera has left for good (after a jump the frames that follow are
tracked against the first frame of the new place).

The depth check is :func:`densevo.depth_check.depth_agreement` (why it exists is explained
there). Options are :class:`densevo.options.OdometryOptions`; :func:`densevo.runner.run_sequence`
runs the odometry over a sequence. Their names stay importable from this module.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Optional, Sequence, Tuple, Union

import numpy as np

from ._core import AlignOptions, PinholeCamera, RgbdFrame, align, se3_exp
from .depth_check import DEPTH_CHECK_MIN_POINTS, depth_agreement
from .errors import InputError
from .io.camera_presets import CameraSpec
from .options import (  # noqa: F401 - re-exported: these names were defined here before
    ALIGN_FIELDS,
    DEFAULT_PRIOR_INFORMATION,
    MODES,
    OdometryOptions,
    _copy_align,
    align_options_from_dict,
    align_options_to_dict,
)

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

#: Covariance of a failed frame, whose pose is only the prediction: "nothing known" (1e6 m^2 and
#: rad^2 per axis), the value :func:`densevo.align` uses when it cannot compute one. Never the
#: covariance of the rejected estimate, which would claim a confidence the pose does not have.
UNKNOWN_COVARIANCE = np.eye(6) * 1.0e6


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
        gain, offset: the affine brightness of this frame against its reference as estimated
            with the motion (``AlignResult.gain``/``offset``: ``I_cur ~ gain I_ref + offset``);
            1 and 0 unless ``brightness`` is ``'estimated'``.
        brightness: ``AlignResult.brightness`` (``'off'``, ``'estimated'``,
            ``'ill_conditioned'``, ``'out_of_range'``, ``'unchanged'``); ``'off'`` when not aligned.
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
    gain: float = 1.0
    offset: float = 0.0
    brightness: str = "off"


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


def _nearest_rigid(T: np.ndarray) -> np.ndarray:
    """``T`` with its rotation block replaced by the nearest rotation (SVD projection).

    A prediction is a product of poses, ``T_last T_last_prev^-1``, and its rounding error is
    about three times that of its factors; predictions of predictions (frames that fail in a
    row) would grow it geometrically until the pose is no longer a rotation at all (the
    trajectory writer rejects it). Projected, every predicted pose is a rotation to rounding.
    """
    out = np.array(T, dtype=np.float64, copy=True)
    U, _, Vt = np.linalg.svd(out[:3, :3])
    D = np.diag([1.0, 1.0, float(np.sign(np.linalg.det(U @ Vt)))])
    out[:3, :3] = U @ D @ Vt
    out[3] = (0.0, 0.0, 0.0, 1.0)
    return out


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
        self._search_align: Optional[AlignOptions] = None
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
        #: Index of the last frame tracked.
        self._last_index = -1
        #: (frame, index) of the newest failed frame while tracking is lost, else None.
        self._lost_frame: Optional[Tuple[RgbdFrame, int]] = None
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
    def reference_frame(self) -> Optional[RgbdFrame]:
        """The frame the next one is aligned against (None before the first)."""
        return self._ref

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
        return _nearest_rigid(self._T_world_last @ _inverse(self._velocity()))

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
            self._last_index = idx
            self.frames = 1
            return FrameResult(
                index=idx, timestamp=stamp, T_world_cam=self._initial.copy(), T_cur_ref=np.eye(4),
                covariance=np.zeros((6, 6)), status="first", ok=True, iterations=0,
                keyframe=True, ms=0.0,
            )

        keyframe_mode = self._options.mode == "keyframe"
        velocity = self._velocity()
        if keyframe_mode or self._ref_index != self._last_index:
            # The reference is not the last frame (a keyframe, or the last good frame before
            # failed ones). T_cur_kf predicted = T_cur_last * T_last_kf.
            initial = velocity @ (_inverse(self._T_world_last) @ self._T_world_ref)
        else:
            initial = velocity
        t0 = time.perf_counter()
        result, ok, status, iterations, inliers, agreement = self._align_to(self._ref, frame, initial)
        if not ok and self._lost_frame is not None and status != "no_depth":
            # Lost since the last good frame: try the newest failed frame (its pose is only
            # predicted, but after a jump it is the first view of the new place).
            retry = self._align_to(self._lost_frame[0], frame, velocity)
            if retry[1]:
                lost, lost_index = self._lost_frame
                self._set_reference(lost, lost_index, self._T_world_last)
                result, ok, status, iterations, inliers, agreement = retry
        ms = 1000.0 * (time.perf_counter() - t0)

        o = self._options
        ratio = float("nan")
        if ok:
            assert result is not None
            T_cur_ref = np.array(result.T_cur_ref, dtype=np.float64)
            T_world_cur = self._T_world_ref @ _inverse(T_cur_ref)
            covariance = np.array(result.covariance, dtype=np.float64)
        else:
            T_cur_ref = initial
            T_world_cur = _nearest_rigid(self._T_world_last @ _inverse(velocity))  # predicted
            covariance = UNKNOWN_COVARIANCE.copy()
            self.failures += 1

        if not ok:
            # A failed frame is never chained as if it were good: the reference stays.
            new_reference = False
        elif not keyframe_mode:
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
        if result is not None:
            out.gain, out.offset = float(result.gain), float(result.offset)
            out.brightness = str(result.brightness)
        self._T_world_prev = self._T_world_last
        self._T_world_last = T_world_cur
        if new_reference:
            self._set_reference(frame, idx, T_world_cur)
        # The newest failed frame with depth, kept while tracking is lost (see the module
        # comment); a good frame ends that.
        if ok:
            self._lost_frame = None
        elif status != "no_depth":
            self._lost_frame = (frame, idx)
        self._last_index = idx
        self.frames += 1
        return out

    def _align_to(self, ref: RgbdFrame, frame: RgbdFrame, initial: np.ndarray):
        """Alignment of ``frame`` against ``ref`` and the depth check: ``(result, ok, status,
        iterations, inlier_ratio, depth_agreement)``; with ``rotation_search_agreement``, a
        failed or doubtful alignment is retried from turned guesses (:meth:`_rotation_search`)."""
        o = self._options
        if frame.valid_depth_ratio < o.min_valid_depth:
            # Not aligned: photometric alignment would not even look at this frame's depth, and
            # a frame without depth could never be a reference (it has no points).
            return None, False, "no_depth", 0, float("nan"), float("nan")
        attempt = self._attempt(ref, frame, initial)
        ok, agreement = attempt[1], attempt[5]
        if o.rotation_search_agreement > 0.0 and (not ok or not agreement >= o.rotation_search_agreement):
            retry = self._rotation_search(ref, frame, initial)
            if retry is not None and retry[1] and (not ok or retry[5] > agreement):
                return retry
        return attempt

    def _attempt(self, ref: RgbdFrame, frame: RgbdFrame, initial: np.ndarray):
        o = self._options
        result = align(
            ref, frame, self._align, initial=initial,
            prior_mean=initial if o.use_prior else None,
        )
        ok, status, iterations = bool(result.ok), str(result.status), int(result.iterations)
        inliers, agreement = float(result.inlier_ratio), float("nan")
        if ok and (o.min_depth_agreement > 0.0 or o.rotation_search_agreement > 0.0):
            agreement, compared = depth_agreement(ref, frame, result.T_cur_ref)
            if compared >= DEPTH_CHECK_MIN_POINTS and agreement < o.min_depth_agreement:
                ok, status = False, "depth_mismatch"
        return result, ok, status, iterations, inliers, agreement

    def _rotation_search(self, ref: RgbdFrame, frame: RgbdFrame, initial: np.ndarray):
        """The best alignment from ``initial`` turned by +-``rotation_search_deg`` about the
        camera's x and y axes (and both): each guess is aligned on the coarsest level alone and
        ranked by its depth agreement; the best one is aligned in full from there. None when no
        guess converges."""
        o = self._options
        if self._search_align is None:  # the alignment options of the guesses, made on first use
            self._search_align = _copy_align(self._align)
            self._search_align.finest_level = self._search_align.levels - 1
        step = math.radians(o.rotation_search_deg)
        best, best_agreement = None, -1.0
        for ax, ay in ((1, 0), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)):
            turn = se3_exp(np.array([0.0, 0.0, 0.0, ax * step, ay * step, 0.0]))
            r = align(ref, frame, self._search_align, initial=turn @ initial)
            if not r.ok:
                continue
            agreement, compared = depth_agreement(ref, frame, r.T_cur_ref)
            if compared >= DEPTH_CHECK_MIN_POINTS and agreement > best_agreement:
                best, best_agreement = r.T_cur_ref, agreement
        return None if best is None else self._attempt(ref, frame, best)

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
        :meth:`restore` needs): the last frame that became a reference (in frame mode the last
        good frame)."""
        if not history:
            raise InputError("cannot restore odometry from an empty history")
        for k in range(len(history) - 1, -1, -1):
            if history[k].keyframe:
                return k
        raise InputError("history has no keyframe (the first frame is always one)")

    def lost_position(self, history: Sequence[FrameResult]) -> Optional[int]:
        """Position in ``history`` of the newest failed frame that the next frame is retried
        against (tracking lost since the last good frame), or None."""
        for k in range(len(history) - 1, 0, -1):
            if history[k].ok:
                return None
            if history[k].status != "no_depth":
                return k
        return None

    def restore(
        self, history: Sequence[FrameResult], reference: RgbdFrame,
        lost_frame: Optional[RgbdFrame] = None,
    ) -> None:
        """Continue after ``history``, the results of an earlier run with the same options.

        ``reference`` is the frame at :meth:`reference_position` of ``history``, rebuilt from its
        images; ``lost_frame`` the frame at :meth:`lost_position` (when not None), without which
        the first frame after the resume point is not retried against it. The state (reference, its pose, the last two poses, the keyframe's first entropy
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
        self._last_index = int(history[-1].index)
        # The newest failed frame (at lost_position), rebuilt from its images by the caller.
        lost = self.lost_position(history)
        self._lost_frame = None
        if lost is not None and lost_frame is not None:
            if not isinstance(lost_frame, RgbdFrame):
                raise InputError(
                    f"lost_frame must be a densevo.RgbdFrame, got {type(lost_frame).__name__}"
                )
            self._lost_frame = (lost_frame, int(history[lost].index))
        self.failures = sum(1 for r in history if not r.ok)
        self.keyframes = sum(1 for r in history if r.keyframe)



# The sequence runner imports this module; its names are resolved on first use (PEP 562) so that
# ``from densevo.odometry import run_sequence`` keeps working without an import cycle.
_RUNNER_NAMES = ("FrameSkippedWarning", "SequenceRun", "run_sequence")


def __getattr__(name: str) -> Any:
    if name in _RUNNER_NAMES:
        from . import runner

        return getattr(runner, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
