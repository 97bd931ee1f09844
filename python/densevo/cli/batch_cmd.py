"""``densevo batch``: track many sequences with many configurations as Ray tasks."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, List

from ..errors import InputError
from ..io.loaders import LOADERS
from .argtypes import nonnegative_int, positive_int as _positive_int



def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def add_parser(sub: Any, parents: List[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "batch",
        parents=parents,
        help="track many sequences and configurations as Ray tasks",
        description=(
            "Run one job per (sequence, configuration) as a Ray task: on a local Ray started "
            "for the command, or on a cluster by address. Each job is a densevo run into its "
            "own folder (trajectory, per-frame CSV, metrics, options); finished jobs are "
            "skipped when the batch runs again. Writes summary.csv, summary.md and ate.png."
        ),
    )
    p.add_argument("inputs", nargs="+", type=Path, metavar="PLAN.toml | SEQUENCE",
                   help="a plan file, or sequence folders (globs are expanded by the shell)")
    p.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                   help="a grid axis (repeatable): option name and values, e.g. weight=huber,"
                        "student_t or align.levels=3,4")
    p.add_argument("-o", "--output", type=Path, default=None,
                   help="output folder (default: the plan's, else ./densevo_batch)")
    p.add_argument("--config", type=Path, default=None,
                   help="base configuration file (TOML or .json, as densevo run --config)")
    p.add_argument("--mode", choices=("frame", "keyframe"), default=None)
    p.add_argument("--threads", type=_positive_int, default=None,
                   help="threads of each job (the CPUs its task asks for; default 1)")
    p.add_argument("--max-frames", type=_positive_int, default=None,
                   help="track only the first N frames of each sequence")
    p.add_argument("--camera", default=None, help="as densevo run --camera")
    p.add_argument("--dataloader", choices=tuple(LOADERS), default=None,
                   help="as densevo run --dataloader (default: chosen from each input)")
    p.add_argument("--rgb-topic", default=None, help="as densevo run --rgb-topic")
    p.add_argument("--depth-topic", default=None, help="as densevo run --depth-topic")
    p.add_argument("--camera-info-topic", default=None,
                   help="as densevo run --camera-info-topic")
    p.add_argument("--prefetch", type=nonnegative_int, default=None, metavar="N",
                   help="frames each job decodes ahead in a second thread (default 0: in the "
                        "job's thread; N > 0 makes each task ask for one CPU more)")
    p.add_argument("--frame-cache-mb", type=nonnegative_int, default=None, metavar="MB",
                   help="memory of a task for the decoded frames that the jobs of one sequence "
                        "share (default 2048; 0: every job decodes its own frames)")
    p.add_argument("--address", default=None,
                   help="Ray cluster: 'auto' or ray://host:port (default: a local Ray)")
    p.add_argument("--num-cpus", type=_positive_int, default=None,
                   help="CPUs of the local Ray (default: all)")
    p.add_argument("--no-plot", action="store_true", help="do not write ate.png")
    p.set_defaults(func=batch_command)


def _plan(args: argparse.Namespace):
    from ..batch.plan import Plan, parse_grid_arg, read_plan
    from .config import read_config

    first = args.inputs[0]
    if len(args.inputs) == 1 and first.suffix.lower() in (".toml", ".json") and (
        first.is_file() or not first.exists()
    ):
        plan = read_plan(first)
        if args.config is not None:
            plan.base = read_config(args.config)
    else:
        plan = Plan(sequences=[str(p) for p in args.inputs], root=Path.cwd(),
                    base=read_config(args.config) if args.config is not None else {})
    grid = dict(plan.grid)
    for text in args.grid:
        key, values = parse_grid_arg(text)
        grid[key] = values
    plan.grid = list(grid.items())
    for name in ("mode", "threads", "max_frames", "camera", "address", "num_cpus", "dataloader",
                 "rgb_topic", "depth_topic", "camera_info_topic", "prefetch", "frame_cache_mb"):
        value = getattr(args, name)
        if value is not None:
            setattr(plan, name, value)
    if args.output is not None:
        plan.output = Path.cwd() / args.output
    return plan


def batch_command(args: argparse.Namespace) -> int:
    from ..batch import runner, summary
    from ..batch.job import finished

    plan = _plan(args)
    jobs = plan.jobs()
    err = sys.stderr
    for note in plan.warnings:
        err.write(f"densevo: warning: {note}\n")
    if not jobs:
        raise InputError("no sequences to run")
    runner.import_ray()  # before anything is written: without Ray the batch cannot start
    n_seq = len({j.sequence for j in jobs})
    n_cfg = len({j.config_name for j in jobs})
    n_done = sum(1 for j in jobs if finished(j) is not None)
    where = plan.address or "a local Ray"
    err.write(f"densevo: {_count(len(jobs), 'job')} ({_count(n_seq, 'sequence')} x "
              f"{_count(n_cfg, 'configuration')}), {n_done} finished before, "
              f"{len(jobs) - n_done} to run on {where}\n")
    err.flush()

    from tqdm import tqdm

    def on_result(r) -> None:
        if not r.ok:
            tqdm.write(f"densevo: job {r.sequence_name}/{r.config_name} {r.status}: {r.error}",
                       file=err)

    result = runner.run_jobs(jobs, address=plan.address, num_cpus=plan.num_cpus,
                             on_result=on_result, stream=err,
                             frame_cache_mb=plan.frame_cache_mb)
    output = plan.output_dir()
    files = summary.write_summary(result.results, output, plot=not args.no_plot)
    counts = {}
    for r in result.results:
        counts[r.status] = counts.get(r.status, 0) + 1
    parts = ", ".join(f"{n} {s}" for s, n in sorted(counts.items()))
    ray_note = f"Ray start {result.ray_seconds:.1f} s; " if result.ray_seconds else ""
    err.write(f"densevo: {_count(len(result.results), 'job')} in {result.seconds:.1f} s "
              f"({ray_note}{parts})\n")
    out = sys.stdout
    for f in files:
        out.write(f"{'plot' if f.suffix == '.png' else 'summary'}: {f}\n")
    out.flush()
    failed = result.failed
    if failed:
        raise InputError(f"{len(failed)} of {len(result.results)} jobs did not finish "
                         f"(see {output / 'summary.md'})")
    return 0
