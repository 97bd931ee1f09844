"""Smoke test of an installed densevo: import it, print its build, align a rendered pair.

Used by .ci/run to run the installed package on an old CPU under emulation
(``qemu-x86_64 -cpu Westmere``), where the core must choose its generic kernels and must not
die of an illegal instruction::

    python scripts/smoke_align.py --write /tmp/pair.npz            # render (numpy, natively)
    qemu-x86_64 -cpu Westmere .venv/bin/python scripts/smoke_align.py --pair /tmp/pair.npz \\
        --expect-kernels generic

Rendering is done apart from the emulated run, which then only converts two frames and aligns
them. Exit status 0 when the alignment recovers the known motion (1 mm, 0.05 degrees), 1
otherwise.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

MOTION = [0.03, 0.02, -0.03, np.radians(-2.0), np.radians(2.5), np.radians(1.0)]


def write_pair(path: str) -> None:
    from densevo import synth

    pair = synth.render_pair(np.array(MOTION), noise=False, seed=1)
    c = pair["camera"]
    np.savez(path, ref_gray=pair["ref_gray"], cur_gray=pair["cur_gray"], ref_depth=pair["ref_depth"],
             cur_depth=pair["cur_depth"], T_cur_ref=pair["T_cur_ref"],
             camera=np.array([c.fx, c.fy, c.cx, c.cy, c.width, c.height], dtype=np.float64))


def align_pair(path: str, expect_kernels: str | None) -> int:
    import densevo

    info = densevo.build_info()
    print("build_info:", info)
    if expect_kernels and info["kernels"] != expect_kernels:
        print(f"smoke_align: expected the {expect_kernels} kernels, got {info['kernels']}", file=sys.stderr)
        return 1
    d = np.load(path)
    fx, fy, cx, cy, w, h = d["camera"]
    cam = densevo.PinholeCamera(fx, fy, cx, cy, int(w), int(h))
    ref = densevo.RgbdFrame(d["ref_gray"], d["ref_depth"], cam)
    cur = densevo.RgbdFrame(d["cur_gray"], d["cur_depth"], cam)
    r = densevo.align(ref, cur)
    E = np.linalg.inv(d["T_cur_ref"]) @ r.T_cur_ref
    t_mm = 1000.0 * float(np.linalg.norm(E[:3, 3]))
    r_deg = float(np.degrees(np.arccos(np.clip((np.trace(E[:3, :3]) - 1.0) / 2.0, -1.0, 1.0))))
    print(f"align: ok={r.ok}, error {t_mm:.3f} mm, {r_deg:.4f} deg")
    return 0 if (r.ok and t_mm < 1.0 and r_deg < 0.05) else 1


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--write", metavar="NPZ", help="render the pair into NPZ and exit")
    group.add_argument("--pair", metavar="NPZ", help="align the pair stored in NPZ")
    parser.add_argument("--expect-kernels", choices=["generic", "avx2+fma"],
                        help="fail unless densevo.build_info() reports these kernels")
    args = parser.parse_args()
    if args.write:
        write_pair(args.write)
        return 0
    return align_pair(args.pair, args.expect_kernels)


if __name__ == "__main__":
    sys.exit(main())
