"""``densevo demo``: render a short synthetic sequence, track it and check the accuracy."""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
import time
from pathlib import Path
from typing import Any, List

from .. import io as dio
from ..errors import DensevoError, InputError
from ..io import resolve_camera
from ..options import build_options
from . import report
from .argtypes import parse_size, positive_int
from .run import track_and_report
from .synth_cmd import render

#: The demo fails when the ATE RMSE exceeds this (metres).
ATE_LIMIT = 0.01


def add_parser(sub: Any, parents: List[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "demo",
        parents=parents,
        help="render a synthetic sequence, track it and report the accuracy",
        description=(
            "Renders a short synthetic sequence (slow motion, sensor noise) into a temporary "
            "folder, tracks it, prints ATE, RPE and frames per second and writes a plot. Exits "
            f"with status 1 if the ATE RMSE exceeds {1000 * ATE_LIMIT:g} mm."
        ),
    )
    p.add_argument("--frames", type=positive_int, default=60, help="frames to render (60)")
    p.add_argument("--size", type=parse_size, default=(640, 480), help="WxH (640x480)")
    p.add_argument("--seed", type=int, default=0, help="scene and noise seed")
    p.add_argument("--mode", choices=("frame", "keyframe"), default=None,
                   help="odometry mode (default: the library default)")
    p.add_argument("--out", type=Path, default=None,
                   help="keep the rendered sequence and the estimate in this folder")
    p.add_argument("--plot", type=Path, default=Path("densevo_demo.png"),
                   help="plot file (default ./densevo_demo.png)")
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    p.set_defaults(func=demo_command)


def demo_command(args: argparse.Namespace) -> int:
    if args.frames < 2:
        raise InputError("--frames must be at least 2 (a first frame and one to track)")
    if args.out is not None and args.out.exists() and (
        not args.out.is_dir() or any(args.out.iterdir())
    ):
        raise InputError(f"--out {args.out} exists and is not an empty folder")
    if not args.plot.parent.is_dir():
        raise InputError(f"cannot write plot {args.plot}: folder {args.plot.parent} does not exist")
    t_start = time.perf_counter()
    tmp = None
    if args.out is None:
        tmp = tempfile.mkdtemp(prefix="densevo_demo_")
        folder = Path(tmp) / "sequence"
    else:
        folder = args.out / "sequence"
    try:
        # Without supersampling the renderer is about four times faster; the demo stays well
        # inside a minute and the images are still band-limited enough for accurate tracking.
        render(folder, args.frames, "slow", False, False, args.seed, args.size, supersample=1)
        t_rendered = time.perf_counter()
        sequence = dio.load_sequence(folder)
        w, h = args.size
        camera, source, _ = resolve_camera(sequence, None, (w, h))
        options = build_options(None, overrides={"mode": args.mode})
        outcome = track_and_report(
            sequence, camera, source, options, folder.parent / "densevo_estimate.txt",
            plot=args.plot, quiet=args.json, title=f"densevo demo: {args.frames} frames, {w}x{h}",
        )
        if outcome.status != 0:
            return outcome.status
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
    t_end = time.perf_counter()
    summary = dict(outcome.summary)
    if tmp is not None:
        # The folder is gone: do not point at files that no longer exist.
        for key in ("sequence", "trajectory", "frames_file"):
            summary[key] = None
    summary["render_seconds"] = t_rendered - t_start
    summary["total_seconds"] = t_end - t_start
    ate = summary.get("ate_rmse_m")
    summary["ate_limit_m"] = ATE_LIMIT
    summary["passed"] = ate is not None and ate <= ATE_LIMIT
    if args.json:
        report.print_json(summary)
    else:
        sys.stdout.write(
            f"demo: rendered {args.frames} frames in {t_rendered - t_start:.1f} s, "
            f"total {t_end - t_start:.1f} s\n"
        )
    if not summary["passed"]:
        shown = "n/a" if ate is None else f"{1000 * ate:.2f} mm"
        raise DensevoError(f"demo ATE RMSE {shown} exceeds the limit of {1000 * ATE_LIMIT:g} mm")
    return 0
