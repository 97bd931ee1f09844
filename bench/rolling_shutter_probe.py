"""What a rolling shutter costs the odometry: a copy of a TUM sequence whose images are
resampled as if every row had been exposed at the middle of its frame.

    python bench/rolling_shutter_probe.py SEQ OUT --readout 0.02 [--rates TRAJ.txt] [--depth]
    densevo run OUT --camera fr1

Row v of a rolling-shutter image is exposed at ``t + (v - H/2) / H * readout``. With the
camera's angular velocity w at t (in the camera frame), a direction r of the camera at
mid-frame time is seen by row v turned by ``exp(-[w] dt)``; the copy takes its pixel (u, v)
from where that turned direction projects (small-angle form, the source row refined once).
Only the rotation is undone (the translation during one readout is a few millimetres), and
the correction is applied to the distorted pixels (an approximation for shifts of a few
pixels). w comes from the ground truth (central difference over +-``--half`` seconds) or from a
TUM trajectory file such as densevo's own estimate of the sequence (``--rates``), interpolated
with slerp. The copy keeps the frame list and the ground truth; a frame without a colour image
within 20 ms of a depth image, or outside the time range of the rates, is left out.

A diagnostic, not part of the pipeline; it needs OpenCV (remap, PNG files) and SciPy (slerp),
which densevo does not depend on. docs/accuracy.md has what it measured on fr1/rpy.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import numpy as np


def _records(path: Path):
    return [(float(f[0]), f[1]) for f in (line.split() for line in path.read_text().splitlines())
            if f and not f[0].startswith("#")]


def main() -> int:
    import cv2
    from scipy.spatial.transform import Rotation, Slerp

    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("sequence", type=Path, help="TUM folder (rgb.txt, depth.txt, groundtruth.txt)")
    p.add_argument("out", type=Path)
    p.add_argument("--readout", type=float, required=True,
                   help="seconds from the first row to the last (negative: bottom row first)")
    p.add_argument("--rates", type=Path, default=None,
                   help="TUM trajectory to take the angular velocity from (default: ground truth)")
    p.add_argument("--half", type=float, default=None,
                   help="half the interval of the central difference (default 0.015 s with the "
                        "ground truth, 0.02 s with --rates)")
    p.add_argument("--depth", action="store_true", help="resample the depth images too")
    p.add_argument("--camera", default="517.3,516.5,318.6,255.3", help="fx,fy,cx,cy (fr1)")
    args = p.parse_args()

    fx, fy, cx, cy = (float(v) for v in args.camera.split(","))
    seq = args.sequence
    poses = np.array([[float(x) for x in line.split()]
                      for line in (args.rates or seq / "groundtruth.txt").read_text().splitlines()
                      if line.strip() and not line.startswith("#")])
    slerp = Slerp(poses[:, 0], Rotation.from_quat(poses[:, 4:8]))
    half = args.half if args.half is not None else (0.02 if args.rates else 0.015)
    t_min, t_max = poses[0, 0] + half, poses[-1, 0] - half

    colour, depth = _records(seq / "rgb.txt"), _records(seq / "depth.txt")
    depth_stamps = np.array([t for t, _ in depth])
    for sub in ("rgb", "depth"):
        (args.out / sub).mkdir(parents=True, exist_ok=True)
    first = cv2.imread(str(seq / colour[0][1]), cv2.IMREAD_UNCHANGED)
    h, w = first.shape[:2]
    v, u = np.mgrid[0:h, 0:w].astype(np.float64)
    rays = np.stack([(u - cx) / fx, (v - cy) / fy, np.ones_like(u)], axis=-1)

    def source(rate: np.ndarray, rows: np.ndarray):
        dt = (rows - h / 2) / h * args.readout
        s = rays - dt[..., None] * np.cross(np.broadcast_to(rate, rays.shape), rays)
        return ((fx * s[..., 0] / s[..., 2] + cx).astype(np.float32),
                (fy * s[..., 1] / s[..., 2] + cy).astype(np.float32))

    rgb_lines, depth_lines = [], []
    for t, name in colour:
        j = int(np.abs(depth_stamps - t).argmin())
        if abs(depth_stamps[j] - t) > 0.02 or not t_min <= t <= t_max:
            continue
        rate = (slerp([t - half])[0].inv() * slerp([t + half])[0]).as_rotvec() / (2 * half)
        mx, my = source(rate, v)
        mx, my = source(rate, my.astype(np.float64))  # the source row, refined once
        img = cv2.imread(str(seq / name), cv2.IMREAD_UNCHANGED)
        cv2.imwrite(str(args.out / name), cv2.remap(img, mx, my, cv2.INTER_LINEAR,
                                                    borderMode=cv2.BORDER_REPLICATE))
        t_depth, depth_name = depth[j]
        z = cv2.imread(str(seq / depth_name), cv2.IMREAD_UNCHANGED)
        if args.depth:
            z = cv2.remap(z, mx, my, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT,
                          borderValue=0)
        cv2.imwrite(str(args.out / depth_name), z)
        rgb_lines.append(f"{t:.6f} {name}")
        depth_lines.append(f"{t_depth:.6f} {depth_name}")
    (args.out / "rgb.txt").write_text("\n".join(rgb_lines) + "\n")
    (args.out / "depth.txt").write_text("\n".join(depth_lines) + "\n")
    shutil.copy(seq / "groundtruth.txt", args.out / "groundtruth.txt")
    print(f"wrote {len(rgb_lines)} frames to {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
