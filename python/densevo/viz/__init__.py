"""Visualisation of runs with rerun (the optional extra ``[viz]``).

:mod:`densevo.viz.rerun_log` logs a run (images, depth, poses, trajectory, keyframes, graph
edges); :mod:`densevo.viz.residuals` computes residual and weight images (numpy only).
rerun is imported only when a :class:`~densevo.viz.rerun_log.RerunLogger` is made.
"""

from .residuals import photometric_residuals, student_t_scale, student_t_weights
from .rerun_log import RerunLogger, read_entities

__all__ = ["RerunLogger", "photometric_residuals", "read_entities", "student_t_scale",
           "student_t_weights"]
