"""The ``densevo`` command line: ``run``, ``batch``, ``eval``, ``synth``, ``demo``, ``dump-config``
and ``fuse``.

Parsing and printing only; the work is done by :mod:`densevo.options`, :mod:`densevo.runner`
(with :mod:`densevo.odometry`), :mod:`densevo.io`, :mod:`densevo.eval`, :mod:`densevo.synth` and
:mod:`densevo.plot`. Error policy: bad input (any
:class:`densevo.DensevoError`, ``ValueError`` or ``OSError``) is reported as one line
``densevo: error: ...`` on stderr with exit status 1; usage errors exit with 2 (argparse);
SIGINT / SIGTERM during ``run`` stop cleanly with 130 / 143; any other exception is a bug and is
reported in one line too, with the traceback shown only under ``--debug``.
"""

from __future__ import annotations

import argparse
import os
import sys
import traceback
from typing import List, Optional, Sequence

from ..errors import DensevoError

__all__ = ["build_parser", "main"]


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    return text or type(exc).__name__


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of all commands."""
    from . import batch_cmd, demo, dump_config, eval_cmd, fuse_cmd, run, synth_cmd

    common = argparse.ArgumentParser(add_help=False)
    # SUPPRESS: a subcommand's default must not override a --debug given before it.
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show the traceback of an error")
    parser = argparse.ArgumentParser(
        prog="densevo",
        description="Dense direct RGB-D visual odometry (Kerl, Sturm, Cremers, ICRA 2013).",
        parents=[common],
    )
    parser.add_argument("--version", action=_VersionAction)
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    parents: List[argparse.ArgumentParser] = [common]
    run.add_parser(sub, parents)
    batch_cmd.add_parser(sub, parents)
    eval_cmd.add_parser(sub, parents)
    synth_cmd.add_parser(sub, parents)
    demo.add_parser(sub, parents)
    dump_config.add_parser(sub, parents)
    fuse_cmd.add_parser(sub, parents)
    return parser


class _VersionAction(argparse.Action):
    """--version: the version and ``densevo.build_info()`` (argparse's own action rewraps lines)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show the version, the build and the kernels in use, and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from .. import __version__, build_info

        info = build_info()
        sys.stdout.write(
            f"densevo {__version__}\n"
            f"kernels: {info['kernels']} (built: {info['simd_built'] or 'generic only'}; "
            f"cpu: {info['cpu_features'] or 'baseline'})\n"
            f"compiler: {info['compiler']}, march: {info['march']}\n")
        parser.exit()


def main(argv: Optional[Sequence[str]] = None) -> int:
    """Run the command line with ``argv`` (default ``sys.argv[1:]``); returns the exit status."""
    try:
        # Inside the try: building the parser imports every command's module, which takes a
        # moment, and Ctrl-C in that moment must not end in a traceback either.
        parser = build_parser()
        args = parser.parse_args(None if argv is None else list(argv))
    except SystemExit as exc:  # usage errors (2), --help and --version (0)
        return int(exc.code) if isinstance(exc.code, int) else (0 if exc.code is None else 2)
    except KeyboardInterrupt:
        sys.stderr.write("densevo: interrupted\n")
        return 130
    debug = bool(getattr(args, "debug", False))
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        sys.stderr.write("densevo: interrupted\n")
        return 130
    except BrokenPipeError:
        # The reader of stdout went away (e.g. "| head"): nothing left to report to.
        try:
            sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - no second error at exit
        except OSError:
            pass
        return 1
    except (DensevoError, ValueError, OSError) as exc:
        if debug:
            traceback.print_exc()
        sys.stderr.write(f"densevo: error: {_one_line(exc)}\n")
        return 1
    except Exception as exc:  # noqa: BLE001 - last resort: one line instead of a traceback
        if debug:
            traceback.print_exc()
        sys.stderr.write(
            f"densevo: error: unexpected {type(exc).__name__}: {_one_line(exc)} "
            "(run with --debug for a traceback)\n"
        )
        return 1
