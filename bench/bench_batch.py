"""Wall time of ``densevo batch`` against the serial loop of ``densevo run`` it replaces.

Four jobs (two sequences x two configurations, ``weight=huber`` and ``weight=student_t``, one
thread each) are run, in the same invocation of this script:

- serially: ``densevo run SEQ --config CFG --threads 1`` four times, one process after the other
  (the shell loop a user would write; default read-ahead, so each run keeps about 1.4 cores busy);
- as a batch: one ``densevo batch PLAN.toml`` process on a local Ray started by the command
  (Ray's start-up and shut-down included), into a new output folder, so that no job is skipped.
  Each job asks Ray for one CPU and uses one (it decodes in its own thread).

The two alternate for ``--repeats`` rounds. Each round prints its parts: the wall and CPU time of
every serial run and of every batch job, Ray's start-up, the CPU time of the batch command and
the processes it waited for, the CPU time the whole machine spent meanwhile (other users
included) and the load average before and after. At the end: medians, the ratio batch / serial
(target: <= 0.65 on a 2-core machine) and whether every batch trajectory equals its serial one
byte for byte.

By default the sequences are synthetic: ``--rendered`` frames are rendered once per sequence with
``densevo.synth`` at ``--size`` (cached in ``--work``), and each played sequence runs through
them forward and back (a ping-pong of the same images with new timestamps and the matching
ground truth) up to ``--frames`` frames, so that a job lasts long enough without rendering many
frames. ``--sequences DIR [DIR]`` takes TUM-layout folders instead (``--max-frames`` limits
them); with one folder the second sequence is the same frames under another folder name (a
folder of links), e.g. ``--sequences /data/rgbd_dataset_freiburg1_rpy``.
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path
from typing import List, Optional

REPO = Path(__file__).resolve().parents[1]
CONFIGS = {"weight=huber": 'weight = "huber"\n', "weight=student_t": 'weight = "student_t"\n'}


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _machine_cpu() -> float:
    """CPU seconds the whole machine has spent busy (all users), from /proc/stat; nan when it
    cannot be read (not Linux)."""
    try:
        fields = open("/proc/stat", encoding="ascii").readline().split()[1:]
    except OSError:
        return float("nan")
    ticks = [int(v) for v in fields]
    idle = ticks[3] + (ticks[4] if len(ticks) > 4 else 0)  # idle + iowait
    return (sum(ticks[:8]) - idle) / os.sysconf("SC_CLK_TCK")


class Phase:
    """Wall time, CPU time of the children, machine CPU and load average around a block."""

    def __enter__(self) -> "Phase":
        self.load0 = os.getloadavg()[0]
        self.machine0 = _machine_cpu()
        self.cpu0 = _children_cpu()
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc: object) -> None:
        self.seconds = time.perf_counter() - self.t0
        self.cpu = _children_cpu() - self.cpu0
        self.machine = _machine_cpu() - self.machine0
        self.load1 = os.getloadavg()[0]

    def line(self) -> str:
        return (f"machine busy {self.machine:.1f} CPU s ({self.machine / self.seconds:.2f} of "
                f"{os.cpu_count()} cores), load {self.load0:.2f} -> {self.load1:.2f}")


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


def _second_view(src: Path, work: Path) -> Path:
    """The frames of TUM folder ``src`` under another folder name (links to its files): a second
    sequence of the same length. The name keeps ``src``'s, so that it implies the same camera."""
    dst = work / f"{src.name}_copy"
    shutil.rmtree(dst, ignore_errors=True)
    dst.mkdir(parents=True)
    for entry in src.iterdir():
        (dst / entry.name).symlink_to(entry.resolve(), target_is_directory=entry.is_dir())
    return dst


def _serial(sequences: List[Path], work: Path, max_frames: Optional[int]) -> dict:
    """The loop: its wall and CPU time (user + system of its processes), and every run's."""
    out = work / "serial"
    shutil.rmtree(out, ignore_errors=True)
    out.mkdir()
    runs = []
    with Phase() as phase:
        for seq in sequences:
            for name in CONFIGS:
                cmd = [sys.executable, "-m", "densevo", "run", str(seq), "--config",
                       str(work / f"{name}.toml"), "--threads", "1", "-o",
                       str(out / f"{seq.name}__{name}.txt")]
                if max_frames:
                    cmd += ["--max-frames", str(max_frames)]
                cpu0, t0 = _children_cpu(), time.perf_counter()
                subprocess.run(cmd, check=True, env=_env(), stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
                runs.append((f"{seq.name}/{name}", time.perf_counter() - t0,
                             _children_cpu() - cpu0))
    return {"seconds": phase.seconds, "cpu": phase.cpu, "phase": phase, "runs": runs}


def _batch(sequences: List[Path], work: Path, max_frames: Optional[int]) -> dict:
    """The batch command: its wall time, Ray's start-up (which it reports), the CPU time of
    the command and the processes it waited for, and every job's wall and CPU time (from
    summary.csv)."""
    out = work / "batch"
    shutil.rmtree(out, ignore_errors=True)
    plan = work / "plan.toml"
    lines = [f"sequences = [{', '.join(repr(str(s)) for s in sequences)}]",
             f"output = {str(out)!r}", 'address = ""', "threads = 1", "num_cpus = 2"]
    if max_frames:
        lines.append(f"max_frames = {max_frames}")
    lines += ["[grid]", f"weight = {[n.split('=')[1] for n in CONFIGS]!r}"]
    plan.write_text("\n".join(lines).replace("'", '"') + "\n")
    with Phase() as phase:
        proc = subprocess.run([sys.executable, "-m", "densevo", "batch", str(plan), "--no-plot"],
                              env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                              text=True)
    if proc.returncode != 0:
        raise SystemExit(f"densevo batch failed:\n{proc.stderr}")
    last = [line for line in proc.stderr.splitlines() if " jobs in " in line]
    ray_start = float("nan")
    if last:
        match = re.search(r"Ray start ([0-9.]+) s", last[-1])
        ray_start = float(match.group(1)) if match else ray_start
    with open(out / "summary.csv", newline="", encoding="utf-8") as f:
        jobs = [(f"{r['sequence']}/{r['config']}", float(r["job_seconds"]),
                 float(r["job_cpu_seconds"])) for r in csv.DictReader(f)]
    return {"seconds": phase.seconds, "cpu": phase.cpu, "phase": phase, "ray_start": ray_start,
            "jobs": jobs}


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
    p.add_argument("--sequences", type=Path, nargs="+", default=None,
                   help="one or two TUM-layout folders instead of the synthetic ones")
    p.add_argument("--max-frames", type=int, default=None)
    p.add_argument("--frames", type=int, default=900, help="frames of each synthetic sequence")
    p.add_argument("--rendered", type=int, default=40, help="rendered frames it plays")
    p.add_argument("--size", default="640x480", help="of the synthetic frames (TUM's size)")
    p.add_argument("--repeats", type=int, default=1)
    args = p.parse_args()
    t_start = time.perf_counter()
    work = args.work
    work.mkdir(parents=True, exist_ok=True)
    for name, text in CONFIGS.items():
        (work / f"{name}.toml").write_text(text)
    if args.sequences:
        if len(args.sequences) > 2:
            p.error("--sequences takes one or two folders")
        # Not resolved: a link's target may have another name, and the name implies the camera.
        sequences = [Path(os.path.abspath(s)) for s in args.sequences]
        if len(sequences) == 1:
            sequences.append(_second_view(sequences[0], work))
    else:
        size = tuple(int(v) for v in args.size.split("x"))
        sequences = [
            _ping_pong(_render(work, seed, args.rendered, size), work / f"synth{seed}",
                       args.frames)
            for seed in (1, 2)
        ]
    print(f"4 jobs: {', '.join(s.name for s in sequences)} x {', '.join(CONFIGS)}"
          f"{f', max {args.max_frames} frames' if args.max_frames else ''}; "
          f"{os.cpu_count()} CPUs; load average {os.getloadavg()[0]:.2f}")
    serial, batch = [], []
    for r in range(args.repeats):
        steps = [("serial", _serial, serial), ("batch", _batch, batch)]
        for label, fn, results in (steps if r % 2 == 0 else steps[::-1]):
            m = fn(sequences, work, args.max_frames)
            results.append(m)
            if label == "serial":
                print(f"  round {r + 1} serial: {m['seconds']:.1f} s, CPU {m['cpu']:.1f} s "
                      f"({m['cpu'] / m['seconds']:.2f} cores busy); {m['phase'].line()}")
                for name, t, cpu in m["runs"]:
                    print(f"    run {name}: {t:.1f} s, CPU {cpu:.1f} s")
            else:
                job_cpu = sum(cpu for _, _, cpu in m["jobs"])
                print(f"  round {r + 1} batch: {m['seconds']:.1f} s (Ray start {m['ray_start']:.1f}"
                      f" s), CPU of the jobs {job_cpu:.1f} s, of the command and the processes "
                      f"it waited for {m['cpu']:.1f} s; {m['phase'].line()}")
                for name, t, cpu in m["jobs"]:
                    print(f"    job {name}: {t:.1f} s, CPU {cpu:.1f} s")
    s_med = statistics.median(m["seconds"] for m in serial)
    b_med = statistics.median(m["seconds"] for m in batch)
    ray_start = statistics.median(m["ray_start"] for m in batch)
    cpu = statistics.median(m["cpu"] for m in serial)
    ratio = b_med / s_med
    print(f"median serial loop {s_med:.1f} s (CPU {cpu:.1f} s, {cpu / s_med:.2f} cores busy), "
          f"median batch {b_med:.1f} s (Ray start {ray_start:.1f} s), ratio {ratio:.3f} "
          f"(target <= 0.65: {'met' if ratio <= 0.65 else 'NOT met'}); without Ray's "
          f"start-up {(b_med - ray_start) / s_med:.3f}")
    print(f"trajectories of batch and serial runs byte-identical: {_identical(sequences, work)}")
    print(f"load average after: {os.getloadavg()[0]:.2f}; benchmark took "
          f"{time.perf_counter() - t_start:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
