"""The viewer options of ``densevo run``: ``--rerun [FILE.rrd]`` and ``--rerun-residuals``.

``--rerun out.rrd`` writes a rerun recording; ``--rerun`` alone connects to the rerun viewer
listening on rerun's default port (9876), or spawns one when there is a display. Without
either it fails before tracking (give a file instead). Needs the optional extra ``[viz]``;
without it the flag fails before tracking, in one line that names the extra. Without the flag
nothing of rerun is imported.
"""

from __future__ import annotations

import argparse
import os
import socket
import sys
from pathlib import Path
from typing import Any, Optional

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
    elif not viewer_listening() and not has_display():
        raise InputError(
            f"--rerun without a file: no rerun viewer listens on port {VIEWER_PORT} and there "
            "is no display to open one; give --rerun FILE.rrd (and open it with 'rerun FILE.rrd')"
        )


#: rerun's default gRPC port of the viewer.
VIEWER_PORT = 9876


def viewer_listening(port: int = VIEWER_PORT) -> bool:
    """Whether something accepts connections on ``port`` of this machine (a running viewer)."""
    try:
        with socket.create_connection(("127.0.0.1", port), timeout=0.5):
            return True
    except OSError:
        return False


def has_display() -> bool:
    """Whether a window can be opened (always assumed on macOS and Windows)."""
    if not sys.platform.startswith("linux"):
        return True
    return any(os.environ.get(v) for v in ("DISPLAY", "WAYLAND_DISPLAY", "WAYLAND_SOCKET"))


def open_viewer(args: argparse.Namespace, sequence: Any, camera: Any,
                options: Any) -> Optional[Any]:
    """The run's :class:`~densevo.viz.rerun_log.RerunLogger`, or None without ``--rerun``."""
    if getattr(args, "rerun", None) is None:
        return None
    from ..viz.rerun_log import RerunLogger

    return RerunLogger(
        camera, sequence.read_frame,
        save=Path(args.rerun) if args.rerun else None,
        connect=not args.rerun and viewer_listening(),
        spawn=not args.rerun and not viewer_listening(),
        depth_scale=options.depth_scale, min_depth=options.min_depth,
        max_depth=options.max_depth, keyframes=options.mode == "keyframe",
        residuals=args.rerun_residuals, min_gradient=float(options.align.min_gradient),
        name=str(getattr(sequence, "root", "densevo")),
    )
