"""``densevo dump-config [FILE]``: the default options of ``densevo run`` as TOML.

The file is what ``densevo run --config FILE`` reads: edit a value and pass it back.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, List

from ..errors import InputError
from ..options import OdometryOptions
from .results import config_dict, dump_toml

HEADER = ("densevo run options (defaults); use with: densevo run SEQUENCE --config FILE\n"
          "Top-level keys are odometry options; [align] holds the alignment options.")


def add_parser(sub: Any, parents: List[argparse.ArgumentParser]) -> None:
    p = sub.add_parser(
        "dump-config", parents=parents,
        help="write the default options as TOML (for densevo run --config)",
        description="Write the default odometry and alignment options as a TOML file that "
                    "densevo run --config reads back (stdout without FILE).",
    )
    p.add_argument("file", type=Path, nargs="?", default=None, help="output file (default: stdout)")
    p.set_defaults(func=dump_config_command)


def dump_config_command(args: argparse.Namespace) -> int:
    text = dump_toml(config_dict(OdometryOptions()), HEADER)
    if args.file is None:
        sys.stdout.write(text)
        return 0
    if not args.file.parent.is_dir():
        raise InputError(f"cannot write {args.file}: folder {args.file.parent} does not exist")
    args.file.write_text(text, encoding="utf-8")
    sys.stderr.write(f"densevo: wrote {args.file}\n")
    return 0
