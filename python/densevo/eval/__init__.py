"""Trajectory evaluation: ATE and RPE as in the TUM RGB-D benchmark (numpy only)."""

from .evaluation import Evaluation, evaluate, json_number, metrics_dict
from .metrics import (
    AteResult,
    ErrorStats,
    RpeResult,
    associate_trajectories,
    ate,
    rotation_angle,
    rpe,
    umeyama_alignment,
)

__all__ = [
    "AteResult",
    "ErrorStats",
    "Evaluation",
    "RpeResult",
    "associate_trajectories",
    "ate",
    "evaluate",
    "json_number",
    "metrics_dict",
    "rotation_angle",
    "rpe",
    "umeyama_alignment",
]
