"""Evaluation of an estimate against ground truth as a result object: :class:`Evaluation`
(ATE, RPE over a time or frame interval, RPE per frame), with a note for each metric that cannot
be computed, and its JSON-ready form (:func:`metrics_dict`)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Dict, List, Optional

import numpy as np

from ..errors import InputError
from ..io.trajectory import Trajectory
from .metrics import AteResult, RpeResult, ate, rpe

__all__ = ["Evaluation", "evaluate", "json_number", "metrics_dict"]


@dataclass
class Evaluation:
    """ATE and RPE of an estimate; a metric that cannot be computed is None, with a note why."""

    ate: Optional[AteResult] = None
    rpe_seconds: Optional[RpeResult] = None
    rpe_frames: Optional[RpeResult] = None
    notes: List[str] = field(default_factory=list)

    @property
    def rpe_for_plot(self) -> Optional[RpeResult]:
        return self.rpe_frames if self.rpe_frames is not None else self.rpe_seconds


def _try(what: str, notes: List[str], fn, *args, **kwargs):
    try:
        return fn(*args, **kwargs)
    except (InputError, np.linalg.LinAlgError) as exc:
        notes.append(f"{what} not computed: {exc}")
        return None


def evaluate(
    groundtruth: Trajectory,
    estimate: Trajectory,
    delta: float = 1.0,
    delta_unit: str = "seconds",
    per_frame: bool = True,
) -> Evaluation:
    """ATE, the RPE over ``delta`` (``delta_unit``) and, with ``per_frame``, the RPE between
    consecutive frames."""
    notes: List[str] = []
    result = Evaluation(notes=notes)
    result.ate = _try("ATE", notes, ate, groundtruth, estimate)
    rpe_main = _try(f"RPE over {delta:g} {delta_unit}", notes, rpe, groundtruth, estimate,
                    delta=delta, delta_unit=delta_unit)
    if delta_unit == "seconds":
        result.rpe_seconds = rpe_main
        if per_frame:
            result.rpe_frames = _try("RPE per frame", notes, rpe, groundtruth, estimate,
                                     delta=1, delta_unit="frames")
    else:
        result.rpe_frames = rpe_main
    return result


def json_number(x: Optional[float]) -> Optional[float]:
    """JSON has no NaN: undefined values become null."""
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def metrics_dict(ev: Evaluation) -> Dict[str, Optional[float]]:
    """The metric fields of the ``--json`` objects."""
    out: Dict[str, Optional[float]] = {
        "ate_rmse_m": None,
        "rpe_trans_m_per_s": None,
        "rpe_rot_deg_per_s": None,
        "rpe_trans_m_per_frame": None,
        "rpe_rot_deg_per_frame": None,
    }
    if ev.ate is not None:
        out["ate_rmse_m"] = json_number(ev.ate.rmse)
        out["ate_mean_m"] = json_number(ev.ate.mean)
        out["ate_median_m"] = json_number(ev.ate.median)
        out["ate_max_m"] = json_number(ev.ate.max)
        out["ate_pairs"] = len(ev.ate.errors)
    if ev.rpe_seconds is not None:
        out["rpe_trans_m_per_s"] = json_number(ev.rpe_seconds.translation_drift.rmse)
        out["rpe_rot_deg_per_s"] = json_number(ev.rpe_seconds.rotation_drift.rmse)
    if ev.rpe_frames is not None:
        out["rpe_trans_m_per_frame"] = json_number(ev.rpe_frames.translation.rmse)
        out["rpe_rot_deg_per_frame"] = json_number(ev.rpe_frames.rotation.rmse)
    return out
