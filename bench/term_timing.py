"""CPU time of one alignment per residual-term configuration, on consecutive frame pairs.

    python bench/term_timing.py SEQUENCE_FOLDER [FINEST_LEVEL] [FIRST_FRAME] [PAIRS]

Each pair is aligned by every configuration twice, in alternating order from pair to pair; the
second repetition is timed with ``time.process_time`` (one thread), so that a loaded machine
changes the ratios less than wall time would. Prints the median per configuration and its
ratio to the photometric term (the numbers of docs/accuracy.md). Uses the fr1 camera without
distortion (timing only).
"""

from __future__ import annotations

import sys
import time

import numpy as np

import densevo
from densevo.io import load_sequence

CONFIGS = {
    "photometric": {},
    "joint, k = 0.1": {"joint_depth": True, "joint_depth_information": 0.1},
    "separate gw = 0.1": {"geometric_weight": 0.1},
    "joint, k = 0.1, slope 2": {"joint_depth": True, "joint_depth_information": 0.1, "joint_max_depth_slope": 2.0},
    "joint, k = 0.4, 1/4": {"joint_depth": True, "joint_depth_information": 0.4, "joint_depth_stride": 4,
                             "joint_max_depth_slope": 2.0},
    "joint, k = 1, 1/10": {"joint_depth": True, "joint_depth_stride": 10, "joint_max_depth_slope": 2.0},
}


def main(argv) -> None:
    seq = load_sequence(argv[1])
    level = int(argv[2]) if len(argv) > 2 else 0
    start = int(argv[3]) if len(argv) > 3 else 200
    pairs = int(argv[4]) if len(argv) > 4 else 40
    odo = densevo.Odometry(densevo.PinholeCamera(517.3, 516.5, 318.6, 255.3, 640, 480))
    times = {k: [] for k in CONFIGS}
    items = list(CONFIGS.items())
    for i in range(start, start + pairs):
        ref = odo.make_frame(*seq.read_frame(i))
        cur = odo.make_frame(*seq.read_frame(i + 1))
        for rep in range(2):
            for name, values in (items if (i + rep) % 2 == 0 else items[::-1]):
                options = densevo.AlignOptions()
                options.finest_level = level
                options.threads = 1
                for key, value in values.items():
                    setattr(options, key, value)
                t0 = time.process_time()
                densevo.align(ref, cur, options)
                if rep == 1:
                    times[name].append(1000.0 * (time.process_time() - t0))
    base = float(np.median(times["photometric"]))
    for name, values in times.items():
        med = float(np.median(values))
        print(f"{name:24s} median {med:7.2f} ms  (n={len(values)})  ratio {med / base:.2f}")


if __name__ == "__main__":
    main(sys.argv)
