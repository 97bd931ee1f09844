"""The viewer options of ``densevo run``: ``--rerun [FILE.rrd]`` and ``--rerun-residuals``.

``--rerun out.rrd`` writes a rerun recording; ``--rerun`` alone spawns a rerun viewer, or
connects to the one already listening. Needs the optional extra ``[viz]``; without it the
flag fails before tracking, in one line that names the extra. Without the flag nothing of
rerun is imported.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any, List, Optional

from ..errors import InputError
from ..extras import require

__all__ = ["add_viewer_arguments", "check_viewer_args", "open_viewer"]


def add_viewer_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("viewer (needs the extra [viz]: rerun-sdk)")
    g.add_argument("--rerun", nargs="?", const="", default=None, metavar="FILE.rrd",
                   help="log images, depth, poses and the trajectory to rerun: into FILE.rrd, "
                        "or (without FILE) to a spawned or running viewer")
    g.add_argument("--rerun-residuals", action="store_true",
                   help="also log the residual and robust-weight images of the finest level "
                        "(recomputed in Python from the frames and the estimate)")


def check_viewer_args(args: argparse.Namespace) -> None:
    """Before tracking: the extra is installed and the recording's folder exists."""
    if getattr(args, "rerun", None) is None:
        if getattr(args, "rerun_residuals", False):
            raise InputError("--rerun-residuals needs --rerun")
        return
    require("viz", "--rerun")
    if args.rerun:
        path = Path(args.rerun)
        if not path.parent.is_dir():
            raise InputError(f"cannot write recording {path}: folder {path.parent} does not exist")


def open_viewer(args: argparse.Namespace, sequence: Any, camera: Any, options: Any) -> Optional[Any]:
    """The run's :class:`~densevo.viz.rerun_log.RerunLogger`, or None without ``--rerun``."""
    if getattr(args, "rerun", None) is None:
        return None
    from ..viz.rerun_log import RerunLogger

    return RerunLogger(
        camera, sequence.read_frame,
        save=Path(args.rerun) if args.rerun else None, spawn=not args.rerun,
        depth_scale=options.depth_scale, min_depth=options.min_depth,
        max_depth=options.max_depth, keyframes=options.mode == "keyframe",
        residuals=args.rerun_residuals, min_gradient=float(options.align.min_gradient),
        name=str(getattr(sequence, "root", "densevo")),
    )
