"""Export the first frames of a TUM-layout sequence as raw arrays for bench_sequence.

    python bench/cpp/export_raw.py ../shared/data/tum_fr1_xyz_first37 /tmp/rawtum --frames 10
    build/bench_sequence /tmp/rawtum 10 1 0

Each frame i becomes NN.rgb (uint8 H x W x 3) and NN.depth (uint16 H x W, raw TUM units);
camera.txt holds the sequence's camera as one line ``fx fy cx cy width height [k1 k2 p1 p2 k3]``
(the distortion only when the images have one), which bench_sequence reads.
"""

import argparse
from pathlib import Path

from densevo import io


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sequence")
    ap.add_argument("out")
    ap.add_argument("--frames", type=int, default=10)
    args = ap.parse_args()
    seq = io.load_sequence(args.sequence)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for i in range(min(args.frames, len(seq))):
        rgb, depth = seq.read_frame(i)
        rgb.tofile(out / f"{i:02d}.rgb")
        depth.tofile(out / f"{i:02d}.depth")
    cam = seq.camera
    values = [cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height, *(cam.distortion or ())]
    (out / "camera.txt").write_text(" ".join(repr(float(v)) if i not in (4, 5) else str(int(v))
                                             for i, v in enumerate(values)) + "\n")
    print(f"wrote {min(args.frames, len(seq))} frames to {out}")


if __name__ == "__main__":
    main()
