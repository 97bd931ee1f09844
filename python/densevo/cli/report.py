"""Printing of evaluations shared by the commands: text lines, plots and one-line JSON.

The evaluation itself is :func:`densevo.eval.evaluate` (its names stay importable from here).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional, TextIO

from ..eval.evaluation import Evaluation, evaluate, json_number, metrics_dict  # noqa: F401
from ..io import Trajectory

__all__ = [
    "Evaluation",
    "errors_plot_path",
    "evaluate",
    "json_number",
    "metric_lines",
    "metrics_dict",
    "print_json",
    "write_plots",
]


def metric_lines(ev: Evaluation) -> List[str]:
    """Human-readable lines (RMSE values as in the TUM benchmark tools)."""
    lines: List[str] = []
    if ev.ate is not None:
        a = ev.ate
        lines.append(
            f"ATE RMSE: {1000 * a.rmse:.2f} mm (mean {1000 * a.mean:.2f}, median "
            f"{1000 * a.median:.2f}, max {1000 * a.max:.2f} mm; {len(a.errors)} poses)"
        )
    r = ev.rpe_seconds
    if r is not None:
        lines.append(
            f"RPE over {r.delta:g} s: {1000 * r.translation_drift.rmse:.2f} mm/s, "
            f"{r.rotation_drift.rmse:.3f} deg/s (RMSE, {len(r.pairs)} pairs)"
        )
    r = ev.rpe_frames
    if r is not None:
        unit = "frame" if r.delta == 1 else f"{r.delta:g} frames"
        lines.append(
            f"RPE per {unit}: {1000 * r.translation.rmse:.3f} mm, {r.rotation.rmse:.4f} deg "
            f"(RMSE, {len(r.pairs)} pairs)"
        )
    lines.extend(ev.notes)
    return lines


def write_metrics_and_plots(out: TextIO, ev: Optional[Evaluation], plots: List[Path]) -> None:
    """The metric lines (or that there is no ground truth) and one line per plot written."""
    if ev is not None:
        for line in metric_lines(ev):
            out.write(line + "\n")
    else:
        out.write("no groundtruth.txt: not evaluated\n")
    for p in plots:
        out.write(f"plot: {p}\n")
    out.flush()


def errors_plot_path(path: Path) -> Path:
    """``name_errors.png`` next to ``name.png``."""
    return path.with_name(path.stem + "_errors" + (path.suffix or ".png"))


def write_plots(
    path: Path,
    groundtruth: Optional[Trajectory],
    estimate: Trajectory,
    ev: Optional[Evaluation],
    title: Optional[str] = None,
) -> List[Path]:
    """The trajectory figure at ``path`` and, when there are errors to show, the error figure
    beside it. Returns the files written."""
    from .. import plot

    written = [plot.plot_trajectories(groundtruth, estimate, path, title=title)]
    if ev is not None and (ev.ate is not None or ev.rpe_for_plot is not None):
        written.append(
            plot.plot_errors(errors_plot_path(path), ev.ate, ev.rpe_for_plot, title=title)
        )
    return written


def print_json(obj: Dict[str, Any], stream: Optional[TextIO] = None) -> None:
    """One JSON object on one line (stdout by default)."""
    out = sys.stdout if stream is None else stream
    out.write(json.dumps(obj, sort_keys=False, allow_nan=False) + "\n")
    out.flush()
