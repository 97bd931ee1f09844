"""``densevo eval``: ATE and RPE of a TUM trajectory file against a ground truth file."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Any, Dict, List

from ..errors import InputError
from ..eval import evaluate, json_number, metrics_dict
from ..io import read_trajectory
from . import report

_UNITS = {"s": "seconds", "seconds": "seconds", "f": "frames", "frames": "frames"}


def add_parser(sub: Any, parents: List[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "eval",
        parents=parents,
        help="evaluate an estimated trajectory against ground truth (ATE, RPE)",
        description=(
            "Absolute trajectory error (after rigid alignment) and relative pose error of a TUM "
            "trajectory file, as in the TUM RGB-D benchmark tools."
        ),
    )
    p.add_argument("groundtruth", type=Path, help="reference trajectory (TUM format)")
    p.add_argument("estimate", type=Path, help="estimated trajectory (TUM format)")
    p.add_argument("--delta", type=float, default=1.0,
                   help="RPE pair distance (default 1)")
    p.add_argument("--delta-unit", choices=sorted(_UNITS), default="s",
                   help="unit of --delta: s (seconds, default) or f (frames)")
    p.add_argument("--plot", type=Path, default=None,
                   help="write a trajectory plot (and NAME_errors.png beside it)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=eval_command)


def eval_command(args: argparse.Namespace) -> int:
    if not (math.isfinite(args.delta) and args.delta > 0):
        raise InputError(f"--delta must be a positive number, got {args.delta!r}")
    unit = _UNITS[args.delta_unit]
    if unit == "frames" and args.delta != int(args.delta):
        raise InputError(f"--delta in frames must be a whole number, got {args.delta:g}")
    gt = read_trajectory(args.groundtruth)
    est = read_trajectory(args.estimate)
    ev = evaluate(gt, est, delta=args.delta, delta_unit=unit, per_frame=True)
    if ev.ate is None:
        # Nothing to report at all: the files do not overlap in time (or are degenerate).
        raise InputError(ev.notes[0] if ev.notes else "ATE could not be computed")
    plots: List[str] = []
    if args.plot is not None:
        plots = [str(p) for p in report.write_plots(args.plot, gt, est, ev,
                                                    title=args.estimate.name)]
    if args.json:
        obj: Dict[str, Any] = {
            "groundtruth": str(args.groundtruth),
            "estimate": str(args.estimate),
            "poses": len(est),
            "delta": args.delta,
            "delta_unit": unit,
        }
        obj.update(metrics_dict(ev))
        main_rpe = ev.rpe_seconds if unit == "seconds" else ev.rpe_frames
        if main_rpe is not None:
            obj["rpe_trans_rmse_m"] = json_number(main_rpe.translation.rmse)
            obj["rpe_rot_rmse_deg"] = json_number(main_rpe.rotation.rmse)
            obj["rpe_pairs"] = len(main_rpe.pairs)
        obj["notes"] = ev.notes
        obj["plots"] = plots
        report.print_json(obj)
    else:
        out = sys.stdout
        out.write(f"{args.estimate} vs {args.groundtruth}: {len(est)} poses\n")
        for line in report.metric_lines(ev):
            out.write(line + "\n")
        for p in plots:
            out.write(f"plot: {p}\n")
    return 0
