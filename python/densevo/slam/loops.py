"""Loop-closure search and verification between keyframes.

Search (Kerl, Sturm, Cremers, "Dense Visual SLAM for RGB-D Cameras", IROS 2013, Sec. IV-B:
the metric search): the candidates of a keyframe are the earlier keyframes whose current pose
estimate lies within a distance and an angle of its own, nearest first (distance and angle each
measured against its limit). The keyframe just before is a candidate too: its loop alignment
(with the depth term, see ``SlamOptions.loop_geometric_weight``) is a second, independent
measurement beside the tracker's photometric odometry edge.

Verification: the candidate (reference) is aligned with the keyframe (current), starting from
the relative pose of the current estimate. The loop edge is kept only when

1. the alignment reports success (``AlignResult.ok``);
2. the estimate explains the current keyframe's measured depth
   (:func:`densevo.odometry.depth_agreement` at least ``min_depth_agreement``), a test
   independent of the photometric cost the alignment minimised;
3. the entropy ratio test of IROS 2013 (Sec. IV-B) holds: the differential entropy of the
   loop edge's covariance over a reference entropy (that of the first frame tracked against the
   keyframe, the best-conditioned alignment the keyframe took part in) is at least
   ``min_entropy_ratio``. Entropies of these small covariances are negative, so a less certain
   loop edge has a ratio below 1.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Dict, List, Optional, Sequence

import numpy as np

from .._core import AlignOptions, RgbdFrame, align
from ..depth_check import DEPTH_CHECK_MIN_POINTS, depth_agreement
from ..odometry import differential_entropy
from .graph import distance_angle, relative

__all__ = ["LoopCheck", "loop_candidates", "verify_loop"]


def loop_candidates(
    poses: Dict[int, np.ndarray], kid: int, max_distance: float, max_angle_deg: float,
    limit: int, exclude: Sequence[int] = (),
) -> List[int]:
    """Ids of the earlier keyframes (id < ``kid``) within ``max_distance`` metres and
    ``max_angle_deg`` degrees of keyframe ``kid``, nearest first, at most ``limit``."""
    T_world_cur = poses[kid]
    scored = []
    skip = set(exclude)
    for other, T_world_other in poses.items():
        if other >= kid or other in skip:
            continue
        d, a = distance_angle(relative(T_world_other, T_world_cur))
        if d <= max_distance and a <= max_angle_deg:
            scored.append((d / max_distance + a / max_angle_deg, other))
    scored.sort()
    return [other for _, other in scored[:limit]]


@dataclass
class LoopCheck:
    """Outcome of :func:`verify_loop`."""

    accepted: bool
    reason: str
    T_cur_ref: np.ndarray
    covariance: np.ndarray
    status: str
    depth_agreement: float = float("nan")
    entropy_ratio: float = float("nan")
    ms: float = 0.0


def verify_loop(
    reference: RgbdFrame, current: RgbdFrame, initial_T_cur_ref: np.ndarray,
    options: AlignOptions, *, min_depth_agreement: float, reference_entropy: Optional[float],
    min_entropy_ratio: float,
) -> LoopCheck:
    """Align ``reference`` with ``current`` from ``initial_T_cur_ref`` and run the three tests
    of the module docstring. ``reference_entropy`` None (or not negative) skips the entropy
    test."""
    import time

    t0 = time.perf_counter()
    result = align(reference, current, options, initial=np.asarray(initial_T_cur_ref, dtype=np.float64))
    T = np.array(result.T_cur_ref, dtype=np.float64)
    C = np.array(result.covariance, dtype=np.float64)
    status = str(result.status)

    def done(accepted: bool, reason: str, agreement=float("nan"), ratio=float("nan")) -> LoopCheck:
        return LoopCheck(accepted, reason, T, C, status, agreement, ratio,
                         1000.0 * (time.perf_counter() - t0))

    if not result.ok:
        return done(False, f"alignment {status}")
    agreement, compared = depth_agreement(reference, current, T)
    if compared < DEPTH_CHECK_MIN_POINTS or not agreement >= min_depth_agreement:
        return done(False, "depth disagrees", agreement)
    ratio = float("nan")
    if reference_entropy is not None and math.isfinite(reference_entropy) and reference_entropy < 0:
        h = differential_entropy(C)
        ratio = h / reference_entropy if math.isfinite(h) else float("nan")
        if not ratio >= min_entropy_ratio:
            return done(False, "entropy ratio too low", agreement, ratio)
    return done(True, "accepted", agreement, ratio)
