"""Known-motion image pairs and TUM RGB-D style sequences rendered from the synthetic scene."""

from __future__ import annotations

import functools
import time as _time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Callable

import numpy as np
from PIL import Image

from densevo.errors import InputError
from densevo.io.camera_file import CAMERA_FILE, write_camera_file
from densevo.io.camera_presets import CameraSpec

from .camera import Camera
from .motion import (
    FRAME_RATE,
    LoopTrajectory,
    Trajectory,
    frame_times,
    inverse,
    look_pose,
    min_clearance,
    rotation_to_quaternion,
    se3_exp,
)
from .noise import INTENSITY_SIGMA, add_depth_noise, add_intensity_noise, depth_to_png16
from .render import quantise, render_layers, to_gray
from .scene import Scene, _check_pose

#: First timestamp of written sequences (seconds).
FIRST_STAMP = 1000.0

#: Reference view of :func:`render_pair`: the desk, a ball, framed charts on the
#: blue wall, the wooden floor and a low table, 1.3-4.1 m away.
PAIR_T_WORLD_REF = look_pose((-0.95, -0.35, 1.45), yaw=0.12, pitch=-0.28)

# Moving box of render_pair, in the reference camera frame at time 0, and its
# own motion per unit time (object-frame twist [v; w]): ~7 cm and ~4 degrees.
# It stands 2.8 m away, among the background, like a person walking through the
# room: a moving object that is also the only near content would leave the
# translation/rotation ambiguity of a distant background to the moving object,
# which no robust weighting can resolve.
_PAIR_OBJ_DISTANCE = 2.8
_PAIR_OBJ_HALF = (0.504, 0.504, 0.504)
_PAIR_OBJ_TWIST = np.array([0.05, -0.03, 0.04, 0.03, 0.05, -0.04])


def _pair_T_ref_obj() -> np.ndarray:
    # Right of and slightly below the image centre (the desk stays visible), turned
    # so that three faces show.
    T = np.eye(4)
    T[:3, :3] = se3_exp([0, 0, 0, 0.35, 0.6, 0.1])[:3, :3]
    T[:3, 3] = np.array((0.36, 0.12, 1.25)) * (_PAIR_OBJ_DISTANCE / 1.25)
    return T


_PAIR_T_REF_OBJ = _pair_T_ref_obj()


@functools.lru_cache(maxsize=2)
def _pair_scene(seed: int, T_world_ref_key: tuple, texture: str = "office", contrast: float = 1.0) -> Scene:
    T_world_obj0 = np.array(T_world_ref_key).reshape(4, 4) @ _PAIR_T_REF_OBJ
    return Scene.default(seed, texture, contrast).with_moving_object(
        lambda t: T_world_obj0 @ se3_exp(t * _PAIR_OBJ_TWIST), _PAIR_OBJ_HALF, seed=seed)


def _as_T_cur_ref(motion) -> np.ndarray:
    m = np.asarray(motion, dtype=np.float64)
    if m.shape == (6,):
        return se3_exp(m)
    if m.shape == (4, 4):
        R = m[:3, :3]
        if (not np.all(np.isfinite(m)) or np.abs(R.T @ R - np.eye(3)).max() > 1e-6
                or np.linalg.det(R) < 0 or np.abs(m[3] - [0, 0, 0, 1]).max() > 1e-12):
            raise InputError("T_cur_ref must be a rigid 4x4 transform")
        return m.copy()
    raise InputError(f"motion must be a twist [v; w] (6,) or T_cur_ref (4, 4), got shape {m.shape}")


def render_pair(motion, noise: bool = False, moving_object: bool = False, seed: int = 0,
                camera: Camera | None = None, supersample: int = 2,
                T_world_ref: np.ndarray | None = None, texture: str = "office",
                contrast: float = 1.0) -> dict:
    """Render a reference and a current view related by a known motion.

    ``motion`` is either a twist ``xi = [v; w]`` with ``T_cur_ref = exp(xi)`` or a
    4x4 ``T_cur_ref`` (maps points of the reference camera into the current
    camera). The reference is rendered at ``T_world_ref`` (default: a fixed view
    of the desk corner, :data:`PAIR_T_WORLD_REF`) and the current view at
    ``T_world_cur = T_world_ref @ inv(T_cur_ref)``.

    With ``moving_object`` a textured box 2.8 m in front of the reference camera,
    right of the image centre, covers ~20 % of the image (at the default
    reference view) and moves on its own between the renders (reference at time
    0, current at time 1, by ~7 cm and ~4 degrees). With ``noise`` the images get
    Gaussian intensity noise (sigma 2/255) and the depth Kinect-like noise,
    quantisation and holes, from a generator seeded by ``seed``. ``texture`` and
    ``contrast`` choose the scene's textures (:meth:`Scene.default`).

    Returns a dict with ``ref_rgb``/``cur_rgb`` (uint8 (H, W, 3)), ``ref_gray``/
    ``cur_gray`` (float32 (H, W) in [0, 1], not quantised: noise-free unless
    ``noise``), ``ref_depth``/``cur_depth`` (float32 metres, 0 invalid),
    ``T_cur_ref``, ``T_world_ref``, ``T_world_cur``, ``camera``,
    ``ref_moving_mask``/``cur_moving_mask`` (bool, pixels of the moving box) and
    ``moving_coverage`` (fraction of the image covered, reference and current).
    """
    if int(seed) != seed or seed < 0:
        raise InputError(f"seed must be a non-negative integer, got {seed!r}")
    camera = Camera.default() if camera is None else camera
    T_cur_ref = _as_T_cur_ref(motion)
    if T_world_ref is None:
        T_world_ref = PAIR_T_WORLD_REF
    T_world_ref = _check_pose(T_world_ref, "T_world_ref")
    T_world_cur = T_world_ref @ inverse(T_cur_ref)
    if moving_object:
        scene = _pair_scene(int(seed), tuple(T_world_ref.ravel().tolist()), texture, contrast)
    else:
        scene = Scene.default(int(seed), texture, contrast)
    rng = np.random.default_rng([int(seed), 4242])
    out: dict = {"T_cur_ref": T_cur_ref, "T_world_ref": T_world_ref.copy(),
                 "T_world_cur": T_world_cur, "camera": camera}
    coverage = []
    for name, T, t in (("ref", T_world_ref, 0.0), ("cur", T_world_cur, 1.0)):
        r = render_layers(scene, camera, T, time=t, supersample=supersample)
        if noise:
            rgb_f = add_intensity_noise(r.rgb, rng, INTENSITY_SIGMA, quantise=False)
            depth = add_depth_noise(r.depth, rng, cos_incidence=r.cos_incidence)
        else:
            rgb_f, depth = r.rgb, r.depth
        mask = (r.label == scene.moving_label) if scene.moving_label is not None else np.zeros(r.depth.shape, bool)
        out[f"{name}_rgb"] = quantise(rgb_f)
        out[f"{name}_gray"] = to_gray(rgb_f)
        out[f"{name}_depth"] = depth
        out[f"{name}_moving_mask"] = mask
        coverage.append(float(mask.mean()))
    out["moving_coverage"] = tuple(coverage)
    return out


# ---------------------------------------------------------------------------
# Sequences
# ---------------------------------------------------------------------------

#: Moving box of dynamic sequences: half extents, and its mean distance in front of the camera.
#: It keeps to the background's depth (like a person walking through the room), so that the
#: static scene, not the moving box, holds the nearest content (see render_pair).
SEQ_OBJ_DISTANCE = 2.5
SEQ_OBJ_HALF = tuple(0.20 * SEQ_OBJ_DISTANCE / 1.10 for _ in range(3))


def follow_object_pose(trajectory: Trajectory, seed: int = 0) -> Callable[[float], np.ndarray]:
    """Pose function of an object that moves on its own while staying ~2.5 m in front of the camera.

    ``T_world_obj(t) = T_world_cam(t) @ T_cam_obj(t)`` where ``T_cam_obj``
    sways by +-0.45 m sideways, +-0.18 m vertically, +-0.27 m in depth and
    rotates by up to ~25 degrees, at 0.15-0.35 Hz: relative to the camera it
    moves at ~0.45-0.7 m/s, so it never matches the static background's motion.
    """
    rng = np.random.default_rng([int(seed), 31337])
    ph = rng.uniform(0.0, 2.0 * np.pi, 6)
    R_base = se3_exp([0, 0, 0, 0.3, 0.55, 0.15])[:3, :3]

    def pose(t: float) -> np.ndarray:
        w = 2.0 * np.pi * np.array([0.23, 0.31, 0.17, 0.19, 0.27, 0.13])
        s = np.sin(w * t + ph)
        T_cam_obj = np.eye(4)
        T_cam_obj[:3, :3] = R_base @ se3_exp([0, 0, 0, 0.35 * s[3], 0.40 * s[4], 0.25 * s[5]])[:3, :3]
        k = SEQ_OBJ_DISTANCE / 1.10  # the sway scales with the distance: same image motion
        T_cam_obj[:3, 3] = (k * (0.05 + 0.20 * s[0]), k * (-0.08 + 0.08 * s[1]), k * (1.10 + 0.12 * s[2]))
        return trajectory.pose(t) @ T_cam_obj

    return pose


def _save_png(image: np.ndarray, path: Path) -> None:
    Image.fromarray(image).save(path, compress_level=1)


def _write_list(path: Path, title: str, source: str, columns: str, lines: list[str]) -> None:
    with open(path, "w", encoding="ascii") as f:
        f.write(f"# {title}\n# file: '{source}'\n# {columns}\n")
        f.writelines(line + "\n" for line in lines)


def _check_int(name: str, value, lo: int) -> int:
    if isinstance(value, bool) or int(value) != value or value < lo:
        raise InputError(f"{name} must be an integer >= {lo}, got {value!r}")
    return int(value)


def write_sequence(out_dir, frames: int = 300, motion: str = "slow", dynamic: bool = False,
                   brightness_change: bool | str = False, seed: int = 0, width: int = 640, height: int = 480,
                   noise: bool = True, supersample: int = 2, overwrite: bool = False,
                   progress: Callable[[int, int], None] | None = None, texture: str = "office",
                   contrast: float = 1.0) -> dict:
    """Render a synthetic sequence into a TUM RGB-D style folder.

    Layout: ``rgb/<stamp>.png`` (8-bit RGB), ``depth/<stamp>.png`` (16-bit,
    depth * 5000, 0 invalid), ``rgb.txt``, ``depth.txt``, ``associations.txt``
    (``t_rgb rgb/.. t_depth depth/..``), ``groundtruth.txt`` (``timestamp tx ty tz
    qx qy qz qw`` of ``T_world_cam``), ``camera.txt`` (``fx fy cx cy width
    height``), plus ``exposure.txt`` (``timestamp gain offset``) with
    ``brightness_change`` and ``moving_object.txt`` (poses of the box) with
    ``dynamic``. Stamps start at 1000.0 and advance at 30 Hz; depth stamps equal
    colour stamps.

    ``motion``: "slow" (0.25 m/s, 12.5 deg/s), "fast" (1 m/s, 40 deg/s), or "loop" (a closed
    path that returns to the first pose at the last frame, see :class:`LoopTrajectory`).
    ``dynamic``: a textured box moves independently ~2.5 m in front of the
    camera, covering about 20 % of the image. ``brightness_change``: a global
    gain ramping 1.0 -> 1.3 and offset 0 -> -0.03 over the sequence, applied
    before quantisation (``True`` or ``"ramp"``); ``"flicker"``: an exposure that changes
    from every frame to the next (auto-exposure steps, mains flicker), gain uniform in
    [0.9, 1.1] and offset uniform in [-0.02, 0.02], independently per frame. ``texture``
    (``"office"`` or ``"smooth"``) and ``contrast`` (in (0, 1]) choose the scene's textures
    (:meth:`Scene.default`). Intrinsics are the ROS defaults scaled to ``width x height``.
    Returns a summary dict.
    """
    frames = _check_int("frames", frames, 1)
    seed = _check_int("seed", seed, 0)
    width = _check_int("width", width, 8)
    height = _check_int("height", height, 8)
    if brightness_change not in (False, True, "ramp", "flicker"):
        raise InputError(f"brightness_change must be a bool, 'ramp' or 'flicker', got {brightness_change!r}")
    flicker = brightness_change == "flicker"
    exposure_rng = np.random.default_rng([seed, 2025])  # apart from the noise: same noise as without
    if motion not in ("slow", "fast", "loop"):
        raise InputError(f"motion must be 'slow', 'fast' or 'loop', got {motion!r}")
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"out_dir {str(out)!r} exists and is not a directory")
    if out.is_dir() and any(out.iterdir()) and not overwrite:
        raise InputError(f"out_dir {str(out)!r} is not empty (pass overwrite=True to replace its files)")
    (out / "rgb").mkdir(parents=True, exist_ok=True)
    (out / "depth").mkdir(parents=True, exist_ok=True)

    camera = Camera.default(width, height)
    if motion == "loop":
        # Closed path: the last frame is taken from the pose of the first.
        trajectory = LoopTrajectory(max(frames - 1, 1) / FRAME_RATE, seed)
    else:
        trajectory = Trajectory(motion, seed)
    times = frame_times(frames)
    scene = Scene.default(seed, texture, contrast)
    if dynamic:
        scene = scene.with_moving_object(follow_object_pose(trajectory, seed), SEQ_OBJ_HALF, seed=seed)
    clearance = min_clearance(scene, trajectory, times)
    assert clearance >= 0.5, f"trajectory comes within {clearance:.3f} m of a surface"
    rng = np.random.default_rng([seed, 2024])
    source = (f"densevo synth motion={motion} dynamic={dynamic} brightness_change={brightness_change} seed={seed}"
              + ("" if texture == "office" and contrast == 1.0 else f" texture={texture} contrast={contrast:g}"))

    stamps = FIRST_STAMP + times
    names = [f"{s:.6f}.png" for s in stamps]
    gt_lines, exp_lines, obj_lines, coverage = [], [], [], []
    t_render = 0.0
    pending: list = []
    # PNG encoding costs about as much as rendering; zlib releases the GIL, so one
    # writer thread overlaps it with the rendering of the next frame.
    with ThreadPoolExecutor(max_workers=1) as writer:
        for k, (t, stamp, name) in enumerate(zip(times, stamps, names)):
            T = trajectory.pose(t)
            t0 = _time.perf_counter()
            r = render_layers(scene, camera, T, time=t, supersample=supersample)
            t_render += _time.perf_counter() - t0
            frac = k / (frames - 1) if frames > 1 else 0.0
            if flicker:
                gain, offset = 1.0 + 0.1 * exposure_rng.uniform(-1, 1), 0.02 * exposure_rng.uniform(-1, 1)
            elif brightness_change:
                gain, offset = 1.0 + 0.3 * frac, -0.03 * frac
            else:
                gain, offset = 1.0, 0.0
            sigma = INTENSITY_SIGMA if noise else 0.0
            rgb = add_intensity_noise(r.rgb, rng, sigma, gain=gain, offset=offset)
            depth = add_depth_noise(r.depth, rng, cos_incidence=r.cos_incidence) if noise else r.depth
            pending.append(writer.submit(_save_png, rgb, out / "rgb" / name))
            pending.append(writer.submit(_save_png, depth_to_png16(depth), out / "depth" / name))
            while len(pending) > 8:  # bound the memory held by queued images
                pending.pop(0).result()
            q = rotation_to_quaternion(T[:3, :3])
            p = T[:3, 3]
            gt_lines.append(f"{stamp:.6f} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}")
            if brightness_change:
                exp_lines.append(f"{stamp:.6f} {gain:.6f} {offset:.6f}")
            if dynamic:
                To = scene.objects[scene.moving_label - 1].T_world_obj(t)
                qo = rotation_to_quaternion(To[:3, :3])
                obj_lines.append(f"{stamp:.6f} {To[0, 3]:.6f} {To[1, 3]:.6f} {To[2, 3]:.6f} "
                                 f"{qo[0]:.6f} {qo[1]:.6f} {qo[2]:.6f} {qo[3]:.6f}")
                coverage.append(float(np.mean(r.label == scene.moving_label)))
            if progress is not None:
                progress(k + 1, frames)

        for job in pending:
            job.result()  # re-raises write errors

    _write_list(out / "rgb.txt", "color images", source, "timestamp filename",
                [f"{s:.6f} rgb/{n}" for s, n in zip(stamps, names)])
    _write_list(out / "depth.txt", "depth maps", source, "timestamp filename",
                [f"{s:.6f} depth/{n}" for s, n in zip(stamps, names)])
    with open(out / "associations.txt", "w", encoding="ascii") as f:
        f.writelines(f"{s:.6f} rgb/{n} {s:.6f} depth/{n}\n" for s, n in zip(stamps, names))
    _write_list(out / "groundtruth.txt", "ground truth trajectory", source,
                "timestamp tx ty tz qx qy qz qw", gt_lines)
    write_camera_file(
        out / CAMERA_FILE, CameraSpec(*camera.as_tuple()),
        comments=["pinhole intrinsics of rgb/ and depth/ (registered), pixel centres at integers"],
    )
    if brightness_change:
        _write_list(out / "exposure.txt", "global exposure applied before quantisation", source,
                    "timestamp gain offset  (pixel = gain * radiance + offset)", exp_lines)
    if dynamic:
        _write_list(out / "moving_object.txt", "pose of the moving box (T_world_obj)", source,
                    "timestamp tx ty tz qx qy qz qw", obj_lines)

    summary = {
        "out_dir": str(out), "frames": frames, "rate_hz": FRAME_RATE, "first_stamp": FIRST_STAMP,
        "motion": motion, "dynamic": dynamic, "brightness_change": brightness_change, "seed": seed,
        "texture": texture, "contrast": contrast,
        "noise": noise, "camera": camera.as_tuple(), "min_clearance_m": clearance,
        "render_seconds": t_render, "scene": scene.describe(),
    }
    summary.update(trajectory.speed_stats(times))
    if dynamic:
        summary["moving_coverage_mean"] = float(np.mean(coverage))
        summary["moving_coverage_min"] = float(np.min(coverage))
        summary["moving_coverage_max"] = float(np.max(coverage))
    return summary
