"""``densevo synth``: render a synthetic RGB-D sequence with known motion (TUM layout)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Dict, List, Tuple

from ..errors import InputError
from .argtypes import nonnegative_int, parse_size, positive_int
from .progress import Progress


def _contrast(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text!r}") from None
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"expected a number in (0, 1], got {text!r}")
    return value


def render(out: Path, frames: int, motion: str, dynamic: bool, brightness: bool, seed: int,
           size: Tuple[int, int], noise: bool = True, overwrite: bool = False,
           supersample: int = 2, label: str = "rendering", texture: str = "office",
           contrast: float = 1.0) -> Dict[str, Any]:
    """Render with a progress bar on stderr; returns the summary of ``write_sequence``."""
    from .. import synth

    progress = Progress(frames, label)
    try:
        summary = synth.write_sequence(
            out, frames=frames, motion=motion, dynamic=dynamic, brightness_change=brightness,
            seed=seed, width=size[0], height=size[1], noise=noise, overwrite=overwrite,
            supersample=supersample, texture=texture, contrast=contrast,
            progress=lambda done, total: progress.update(done),
        )
    finally:
        progress.close()
    return summary


def add_parser(sub: Any, parents: List[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "synth",
        parents=parents,
        help="render a synthetic sequence with ground truth (TUM layout)",
        description=(
            "Ray-cast a textured room along a smooth camera path and write colour and depth "
            "PNGs, rgb.txt, depth.txt, associations.txt, groundtruth.txt and camera.txt."
        ),
    )
    p.add_argument("out", type=Path, help="output folder (created; must be empty)")
    p.add_argument("--frames", type=positive_int, default=300, help="frames at 30 Hz (300)")
    p.add_argument("--motion", choices=("slow", "fast", "loop"), default="slow",
                   help="slow: 0.25 m/s, 12.5 deg/s; fast: 1 m/s, 40 deg/s; loop: a closed "
                        "path back to the first pose at the last frame")
    p.add_argument("--dynamic", action="store_true", help="add an independently moving box")
    p.add_argument("--brightness", action="store_true",
                   help="ramp the global exposure over the sequence")
    p.add_argument("--texture", choices=("office", "smooth"), default="office",
                   help="office: posters, books, planks, tiles; smooth: slowly varying paint "
                        "on every surface (weak gradients, no edges)")
    p.add_argument("--contrast", type=_contrast, default=1.0,
                   help="albedo range of every surface times this factor, in (0, 1] (1)")
    p.add_argument("--seed", type=nonnegative_int, default=0, help="scene and noise seed")
    p.add_argument("--size", type=parse_size, default=(640, 480), help="WxH (640x480)")
    p.add_argument("--no-noise", action="store_true", help="no sensor noise")
    p.add_argument("--supersample", type=positive_int, default=2,
                   help="colour samples per pixel along each axis (2; 1 renders 4x faster)")
    p.add_argument("--overwrite", action="store_true", help="allow a non-empty output folder")
    p.add_argument("--json", action="store_true", help="print the summary as JSON on stdout")
    p.set_defaults(func=synth_command)


def synth_command(args: argparse.Namespace) -> int:
    out = args.out
    if out.is_dir() and any(out.iterdir()) and not args.overwrite:
        raise InputError(f"output folder {out} is not empty (use --overwrite to write into it)")
    summary = render(args.out, args.frames, args.motion, args.dynamic, args.brightness,
                     args.seed, args.size, noise=not args.no_noise, overwrite=args.overwrite,
                     supersample=args.supersample, texture=args.texture, contrast=args.contrast)
    if args.json:
        sys.stdout.write(json.dumps(summary, default=str) + "\n")
    else:
        w, h = args.size
        extras = (", dynamic" if args.dynamic else "") + (
            ", brightness change" if args.brightness else ""
        ) + (f", {args.texture} texture" if args.texture != "office" else "") + (
            f", contrast x{args.contrast:g}" if args.contrast != 1.0 else ""
        )
        sys.stdout.write(
            f"wrote {args.frames} frames ({w}x{h}, motion {args.motion}{extras}, seed "
            f"{args.seed}) to {args.out} in {summary.get('render_seconds', 0.0):.1f} s "
            "of rendering\n"
        )
    return 0
