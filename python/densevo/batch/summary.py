"""The batch summary: one row per (sequence, configuration) as CSV and markdown, and a plot of the
ATE of every configuration."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any, Dict, List, Optional, Sequence

from .job import JobResult

__all__ = ["COLUMNS", "plot_ate", "summary_rows", "write_summary"]

COLUMNS = [
    "sequence", "config", "status", "frames", "failed_frames", "skipped_frames", "ate_rmse_mm",
    "rpe_trans_mm_per_s", "rpe_rot_deg_per_s", "fps", "seconds", "job_seconds",
    "job_cpu_seconds", "error", "folder",
]


def _mm(value: Optional[float]) -> Optional[float]:
    return None if value is None else 1000.0 * float(value)


def summary_rows(results: Sequence[JobResult]) -> List[Dict[str, Any]]:
    """The summary's rows (values as numbers, None when unknown), in job order."""
    rows = []
    for r in results:
        m = r.metrics or {}
        rows.append({
            "sequence": r.sequence_name,
            "config": r.config_name,
            "status": r.status,
            "frames": m.get("frames"),
            "failed_frames": m.get("failures"),
            "skipped_frames": m.get("skipped"),
            "ate_rmse_mm": _mm(m.get("ate_rmse_m")),
            "rpe_trans_mm_per_s": _mm(m.get("rpe_trans_m_per_s")),
            "rpe_rot_deg_per_s": m.get("rpe_rot_deg_per_s"),
            "fps": m.get("fps"),
            "seconds": m.get("seconds"),
            # The whole job in this batch (opening the input, tracking, evaluating, writing)
            # and the CPU time of its process; unknown for a job finished by an earlier batch.
            "job_seconds": None if r.status == "cached" else r.seconds,
            "job_cpu_seconds": None if r.status == "cached" else r.cpu_seconds,
            "error": r.error,
            "folder": r.folder,
        })
    return rows


def _text(value: Any, digits: int) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.{digits}f}" if math.isfinite(value) else ""
    return str(value)


_DIGITS = {"ate_rmse_mm": 2, "rpe_trans_mm_per_s": 2, "rpe_rot_deg_per_s": 3, "fps": 1,
           "seconds": 1, "job_seconds": 1, "job_cpu_seconds": 1}


def _markdown_cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def write_summary(results: Sequence[JobResult], output: Path, plot: bool = True) -> List[Path]:
    """``summary.csv``, ``summary.md`` and (with ``plot`` and at least one ATE) ``ate.png`` in
    ``output``. Returns the files written."""
    output.mkdir(parents=True, exist_ok=True)
    rows = summary_rows(results)
    csv_path = output / "summary.csv"
    with open(csv_path, "w", encoding="utf-8", newline="") as f:
        writer = csv.writer(f, lineterminator="\n")
        writer.writerow(COLUMNS)
        for row in rows:
            # Full precision in the CSV (repr of the float), rounded in the markdown table.
            writer.writerow(["" if row[c] is None else row[c] for c in COLUMNS])
    md_columns = [c for c in COLUMNS if c != "folder"]
    lines = [
        "| " + " | ".join(md_columns) + " |",
        "|" + "|".join("---" if c in ("sequence", "config", "status", "error") else "---:"
                       for c in md_columns) + "|",
    ]
    for row in rows:
        lines.append("| " + " | ".join(
            _markdown_cell(_text(row[c], _DIGITS.get(c, 0))) for c in md_columns) + " |")
    md_path = output / "summary.md"
    md_path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    written = [csv_path, md_path]
    if plot and any(row["ate_rmse_mm"] is not None for row in rows):
        written.append(plot_ate(rows, output / "ate.png"))
    return written


def plot_ate(rows: Sequence[Dict[str, Any]], path: Path) -> Path:
    """ATE RMSE per configuration: one column of points per configuration (one point per
    sequence, same colour for the same sequence) with the median as a bar."""
    from ..plot import _matplotlib, _save

    Figure, canvas = _matplotlib()
    configs: List[str] = []
    sequences: List[str] = []
    for row in rows:
        if row["config"] not in configs:
            configs.append(row["config"])
        if row["sequence"] not in sequences:
            sequences.append(row["sequence"])
    fig = Figure(figsize=(max(4.0, 1.2 * len(configs) + 2.0), 3.6))
    ax = fig.add_subplot(1, 1, 1)
    colours = [f"C{i % 10}" for i in range(len(sequences))]
    for x, config in enumerate(configs):
        values = [row["ate_rmse_mm"] for row in rows
                  if row["config"] == config and row["ate_rmse_mm"] is not None]
        if values:
            values_sorted = sorted(values)
            n = len(values_sorted)
            median = 0.5 * (values_sorted[(n - 1) // 2] + values_sorted[n // 2])
            ax.bar(x, median, width=0.6, color="0.85", edgecolor="0.5", zorder=1)
    for s, sequence in enumerate(sequences):
        xs = [configs.index(row["config"]) for row in rows
              if row["sequence"] == sequence and row["ate_rmse_mm"] is not None]
        ys = [row["ate_rmse_mm"] for row in rows
              if row["sequence"] == sequence and row["ate_rmse_mm"] is not None]
        if xs:
            ax.plot(xs, ys, "o", color=colours[s], label=sequence, zorder=2)
    ax.set_xticks(range(len(configs)))
    ax.set_xticklabels(configs, rotation=20 if len(configs) > 3 else 0, ha="right"
                       if len(configs) > 3 else "center", fontsize=8)
    ax.set_ylabel("ATE RMSE (mm)")
    ax.set_title("ATE per configuration (bar: median over sequences)", fontsize=9)
    if len(sequences) <= 12:
        ax.legend(fontsize=7, loc="best")
    ax.grid(True, axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, canvas, path)
