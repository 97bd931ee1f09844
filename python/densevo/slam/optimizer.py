"""Pose-graph optimisation of the keyframe graph with GTSAM.

GTSAM (F. Dellaert and the GTSAM contributors, "Factor Graphs and GTSAM") is maintained,
ships Python wheels, and has the pieces this needs ready-made and tested: ``Pose3``
``BetweenFactor`` with a full 6x6 Gaussian noise model, robust M-estimator kernels, and a
Levenberg-Marquardt solver on sparse factor graphs. It is the optional extra ``slam``
(``pip install 'densevo[slam]'``); :func:`require_gtsam` says so when it is missing.

Conventions. A densevo edge measures ``T_cur_ref`` with the covariance ``C`` of ``delta = [v; w]``
in ``T_true = T_cur_ref exp(delta)`` (a right perturbation, docs/conventions.md).
``BetweenFactorPose3(key_cur, key_ref, T_cur_ref)`` predicts ``inv(X_cur) X_ref`` and measures its
error as ``Local(T_cur_ref, inv(X_cur) X_ref)``, also a right perturbation of the measurement, in
GTSAM's tangent order ``[w; v]`` (rotation first). So the noise model is ``C`` with its two 3x3
halves swapped: ``P C P^T`` with the permutation ``P``; no adjoint is needed.

Loop edges get a robust kernel (:data:`KERNELS`), applied to the whitened error (in units of
the edge's standard deviation), so that a wrong loop closure that got through verification
weighs little once it disagrees with the rest of the graph (Sunderhauf and Protzel,
"Switchable constraints", IROS 2012; Agarwal et al., "Robust map optimization using dynamic
covariance scaling", ICRA 2013, which is the ``dcs`` kernel).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Iterable, Optional

import numpy as np

from ..errors import DensevoError
from .graph import Edge, Keyframe

__all__ = ["KERNELS", "OptimizeResult", "optimize_poses", "require_gtsam", "gtsam_available"]

#: Robust kernels of loop edges (``'none'``: plain least squares).
KERNELS = ("cauchy", "huber", "dcs", "none")

_PERM = np.zeros((6, 6))
_PERM[:3, 3:] = np.eye(3)
_PERM[3:, :3] = np.eye(3)


class SlamUnavailable(DensevoError):
    """The pose-graph solver (the optional ``slam`` extra) is not installed."""


def gtsam_available() -> bool:
    try:
        import gtsam  # noqa: F401
    except ImportError:
        return False
    return True


def require_gtsam():
    """The ``gtsam`` module, or :class:`SlamUnavailable` with the line to install it."""
    try:
        import gtsam
    except ImportError:
        raise SlamUnavailable(
            "SLAM needs the gtsam solver: install the extra with pip install 'densevo[slam]'"
        ) from None
    return gtsam


def to_gtsam_covariance(covariance: np.ndarray) -> np.ndarray:
    """densevo's ``[v; w]`` covariance in GTSAM's ``[w; v]`` order."""
    return _PERM @ np.asarray(covariance, dtype=np.float64) @ _PERM.T


@dataclass
class OptimizeResult:
    poses: Dict[int, np.ndarray]
    initial_error: float
    final_error: float
    iterations: int


def _noise(gtsam, edge: Edge, covariance_scale: float, kernel: str, width: float,
           loop_covariance_scale: float = 1.0):
    # Prediction edges carry a covariance in real units; only alignment covariances are scaled.
    scale = {"loop": covariance_scale * loop_covariance_scale,
             "prediction": 1.0}.get(edge.kind, covariance_scale)
    C = to_gtsam_covariance(edge.covariance) * scale
    C = 0.5 * (C + C.T)
    base = gtsam.noiseModel.Gaussian.Covariance(C)
    if edge.kind != "loop" or kernel == "none":
        return base
    est = gtsam.noiseModel.mEstimator
    if kernel == "cauchy":
        m = est.Cauchy.Create(width)
    elif kernel == "huber":
        m = est.Huber.Create(width)
    elif kernel == "dcs":
        m = est.DCS.Create(width)
    else:
        raise ValueError(f"unknown kernel {kernel!r}")
    return gtsam.noiseModel.Robust.Create(m, base)


def optimize_poses(
    keyframes: Iterable[Keyframe],
    edges: Iterable[Edge],
    *,
    covariance_scale: float = 1.0,
    loop_covariance_scale: float = 1.0,
    kernel: str = "cauchy",
    kernel_width: float = 1.0,
    max_iterations: int = 100,
    fixed: Optional[int] = None,
) -> OptimizeResult:
    """Optimise the keyframe poses of a graph (Levenberg-Marquardt), the first keyframe (or
    ``fixed``) held at its pose. Alignment covariances (odometry and loop edges) are multiplied
    by ``covariance_scale``, those of loop edges by ``loop_covariance_scale`` as well;
    prediction edges are taken as they are. Returns the optimised ``T_world_kf`` by
    keyframe id."""
    gtsam = require_gtsam()
    kfs = list(keyframes)
    if not kfs:
        return OptimizeResult({}, 0.0, 0.0, 0)
    anchor = kfs[0].id if fixed is None else int(fixed)
    factors = gtsam.NonlinearFactorGraph()
    values = gtsam.Values()
    for kf in kfs:
        values.insert(kf.id, gtsam.Pose3(kf.T_world_kf))
        if kf.id == anchor:
            factors.add(gtsam.NonlinearEqualityPose3(kf.id, gtsam.Pose3(kf.T_world_kf)))
    for e in edges:
        factors.add(gtsam.BetweenFactorPose3(
            e.cur, e.ref, gtsam.Pose3(e.T_cur_ref),
            _noise(gtsam, e, covariance_scale, kernel, kernel_width, loop_covariance_scale),
        ))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(int(max_iterations))
    params.setRelativeErrorTol(1e-9)
    params.setAbsoluteErrorTol(1e-12)
    initial_error = float(factors.error(values))
    optimizer = gtsam.LevenbergMarquardtOptimizer(factors, values, params)
    result = optimizer.optimize()
    poses = {kf.id: np.array(result.atPose3(kf.id).matrix()) for kf in kfs}
    return OptimizeResult(poses, initial_error, float(factors.error(result)),
                          int(optimizer.iterations()))
