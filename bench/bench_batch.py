"""Wall time of ``densevo batch`` against the serial loop of ``densevo run`` it replaces.

Four jobs (two sequences x two configurations, ``weight=huber`` and ``weight=student_t``, one
thread each) are run, in the same invocation of this script:

- serially: ``densevo run SEQ --config CFG`` four times, one process after the other (the shell
  loop a user would write);
- as a batch: one ``densevo batch PLAN.toml`` process on a local Ray started by the command
  (Ray's start-up and shut-down included), into a new output folder, so that no job is skipped.

The two alternate for ``--repeats`` rounds; medians are printed, with the ratio batch / serial
(target: <= 0.65 on a 2-core machine), the load average before and after, and whether every batch
trajectory equals its serial one byte for byte.

By default the sequences are synthetic: ``--rendered`` frames are rendered once per sequence with
``densevo.synth`` (cached in ``--work``), and each played sequence runs through them forward and
back (a ping-pong of the same images with new timestamps and the matching ground truth) up to
``--frames`` frames, so that a job lasts long enough without rendering many frames.
``--sequences DIR DIR`` takes TUM-layout folders instead (``--max-frames`` limits them).
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import List, Optional, Tuple

REPO = Path(__file__).resolve().parents[1]
CONFIGS = {"weight=huber": 'weight = "huber"\n', "weight=student_t": 'weight = "student_t"\n'}


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(REPO / "python") + os.pathsep + env.get("PYTHONPATH", "")
    return env


def _render(work: Path, seed: int, rendered: int, size) -> Path:
    sys.path.insert(0, str(REPO / "python"))
    from densevo import synth

    out = work / f"rendered_seed{seed}_{rendered}_{size[0]}x{size[1]}"
    if not (out / "associations.txt").is_file():
        shutil.rmtree(out, ignore_errors=True)
        synth.write_sequence(out, frames=rendered, motion="slow", seed=seed, width=size[0],
                             height=size[1], supersample=1)
    return out


def _ping_pong(src: Path, dst: Path, frames: int) -> Path:
    """A TUM folder of ``frames`` frames that plays ``src``'s frames forward and back."""
    pairs = [line.split() for line in (src / "associations.txt").read_text().splitlines()
             if line.strip() and not line.startswith("#")]
    gt = [line.split() for line in (src / "groundtruth.txt").read_text().splitlines()
          if line.strip() and not line.startswith("#")]
    n = len(pairs)
    order = list(range(n)) + list(range(n - 2, 0, -1))
    shutil.rmtree(dst, ignore_errors=True)
    dst.mkdir(parents=True)
    for name in ("rgb", "depth"):
        (dst / name).symlink_to((src / name).resolve(), target_is_directory=True)
    shutil.copy(src / "camera.txt", dst / "camera.txt")
    assoc, truth = [], []
    for k in range(frames):
        i = order[k % len(order)]
        t = f"{1000.0 + k / 30.0:.6f}"
        assoc.append(f"{t} {pairs[i][1]} {t} {pairs[i][3]}")
        truth.append(" ".join([t] + gt[i][1:]))
    (dst / "associations.txt").write_text("\n".join(assoc) + "\n")
    (dst / "groundtruth.txt").write_text("# timestamp tx ty tz qx qy qz qw\n"
                                         + "\n".join(truth) + "\n")
    return dst


def _serial(sequences: List[Path], work: Path, max_frames: Optional[int]) -> Tuple[float, float]:
    """Wall time of the loop and the CPU time (user + system) of its processes."""
    out = work / "serial"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    cpu0 = _children_cpu()
    t0 = time.perf_counter()
    for seq in sequences:
        for name in CONFIGS:
            cmd = [sys.executable, "-m", "densevo", "run", str(seq), "--config",
                   str(work / f"{name}.toml"), "--threads", "1", "-o",
                   str(out / f"{seq.name}__{name}.txt")]
            if max_frames:
                cmd += ["--max-frames", str(max_frames)]
            subprocess.run(cmd, check=True, env=_env(), stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
    seconds = time.perf_counter() - t0
    return seconds, _children_cpu() - cpu0


def _batch(sequences: List[Path], work: Path, max_frames: Optional[int]) -> Tuple[float, float]:
    """Wall time of the batch command and the Ray start-up time it reports."""
    out = work / "batch"
    shutil.rmtree(out, ignore_errors=True)
    plan = work / "plan.toml"
    lines = [f"sequences = [{', '.join(repr(str(s)) for s in sequences)}]",
             f"output = {str(out)!r}", 'address = ""', "threads = 1", "num_cpus = 2"]
    if max_frames:
        lines.append(f"max_frames = {max_frames}")
    lines += ["[grid]", f"weight = {[n.split('=')[1] for n in CONFIGS]!r}"]
    plan.write_text("\n".join(lines).replace("'", '"') + "\n")
    t0 = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "densevo", "batch", str(plan), "--no-plot"],
                          env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                          text=True)
    seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"densevo batch failed:\n{proc.stderr}")
    last = [line for line in proc.stderr.splitlines() if " jobs in " in line]
    ray_start = 0.0
    if last:
        print(f"    {last[-1]}")
        match = re.search(r"Ray start ([0-9.]+) s", last[-1])
        ray_start = float(match.group(1)) if match else 0.0
    return seconds, ray_start


def _identical(sequences: List[Path], work: Path) -> bool:
    same = True
    for seq in sequences:
        for name in CONFIGS:
            a = (work / "serial" / f"{seq.name}__{name}.txt").read_bytes()
            b = (work / "batch" / seq.name / name / "trajectory.txt").read_bytes()
            same &= a == b
    return same


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--work", type=Path, default=Path("/tmp/densevo-bench-batch"))
    p.add_argument("--sequences", type=Path, nargs=2, default=None,
                   help="two TUM-layout folders instead of the synthetic ones")
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("--frames", type=int, default=900, help="frames of each synthetic sequence")
    p.add_argument("--rendered", type=int, default=40, help="rendered frames it plays")
    p.add_argument("--size", default="320x240")
    p.add_argument("--repeats", type=int, default=1)
    args = p.parse_args()
    t_start = time.perf_counter()
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    for name, text in CONFIGS.items():
        (work / f"{name}.toml").write_text(text)
    if args.sequences:
        sequences = [s.resolve() for s in args.sequences]
    else:
        size = tuple(int(v) for v in args.size.split("x"))
        sequences = [
            _ping_pong(_render(work, seed, args.rendered, size), work / f"synth{seed}",
                       args.frames)
            for seed in (1, 2)
        ]
    print(f"4 jobs: {', '.join(s.name for s in sequences)} x {', '.join(CONFIGS)}; "
          f"{os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.2f}")
    serial, batch = [], []
    for r in range(args.repeats):
        steps = [("serial", _serial, serial), ("batch", _batch, batch)]
        for label, fn, times in (steps if r % 2 == 0 else steps[::-1]):
            t, extra = fn(sequences, work, args.max_frames)
            times.append((t, extra))
            note = f"CPU {extra:.1f} s" if label == "serial" else f"Ray start {extra:.1f} s"
            print(f"  round {r + 1} {label}: {t:.1f} s ({note})")
    s = statistics.median(t for t, _ in serial)
    b = statistics.median(t for t, _ in batch)
    ray_start = statistics.median(x for _, x in batch)
    cpu = statistics.median(x for _, x in serial)
    ratio = b / s
    print(f"median serial loop {s:.1f} s (CPU {cpu:.1f} s, {cpu / s:.2f} cores busy), median "
          f"batch {b:.1f} s (Ray start {ray_start:.1f} s), ratio {ratio:.3f} "
          f"(target <= 0.65: {'met' if ratio <= 0.65 else 'NOT met'}); without Ray's "
          f"start-up {(b - ray_start) / s:.3f}")
    print(f"trajectories of batch and serial runs byte-identical: {_identical(sequences, work)}")
    print(f"load average after: {os.getloadavg()[0]:.2f}; benchmark took "
          f"{time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
