"""The depth check of the odometry: does an estimated motion explain the current frame's depth?

The photometric consistency test of the alignment (the share of residuals below
``AlignOptions.inlier_threshold``) can be met by chance: the intensities of unrelated views of
low-contrast scenes agree within 0.1 for 60-90 % of the pixels, so a wrong estimate after a jump,
or against a frame of another scene, can come back ``'converged'``. The depth of the current
frame is not used by the photometric cost, so it is an independent witness: a correct estimate
moves the reference's points onto the current frame's measured depth almost everywhere
(>= 0.87 of them on TUM fr1/xyz, >= 0.97 on synthetic sequences), a wrong one rarely (<= 0.25 in
the same tests).
"""

from __future__ import annotations

from typing import Tuple

import numpy as np

from ._core import RgbdFrame, _depth_agreement
from .errors import InputError

__all__ = ["DEPTH_CHECK_MIN_POINTS", "depth_agreement"]

#: :func:`depth_agreement` needs at least this many comparable points to decide; with fewer
#: (sparse depth, little overlap) the depth check is not applied.
DEPTH_CHECK_MIN_POINTS = 100

def _check_level(frame: RgbdFrame) -> int:
    """Pyramid level of the depth check: the coarsest one at least 80 pixels wide (80x60 for
    640x480 frames), where a few thousand points decide in well under a millisecond."""
    level = 0
    while level + 1 < frame.max_levels and (frame.width >> (level + 1)) >= 80:
        level += 1
    return level


def depth_agreement(
    reference: RgbdFrame, current: RgbdFrame, T_cur_ref: np.ndarray,
    tolerance: float = 0.03, tolerance_abs: float = 0.01,
) -> Tuple[float, int]:
    """How well ``T_cur_ref`` explains the current frame's depth: ``(share, compared)``.

    Every reference pixel with valid depth (on a coarse pyramid level, see ``_check_level``) is
    back-projected, moved into the current camera by ``T_cur_ref`` and projected (nearest
    pixel). ``compared`` counts the points that land in front of the camera, inside the image,
    on a pixel with valid depth; ``share`` is the fraction of them whose predicted depth ``z``
    is within ``tolerance_abs + tolerance * z`` of the measured one (NaN when none is
    compared). The tolerance covers Kinect noise (about 1.5 % at 4 m), the averaging of depth
    on coarse levels and a little occlusion; a wrong motion sends most points to the wrong
    surface. Both frames must have the same size. Computed in double precision by the core
    (``depthAgreement``, cpp/include/densevo/odometry/depth_check.hpp).
    """
    if reference.width != current.width or reference.height != current.height:
        raise InputError("depth_agreement: the frames differ in size")
    T = np.asarray(T_cur_ref, dtype=np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        raise InputError("depth_agreement: T_cur_ref must be a finite 4x4 matrix")
    level = _check_level(reference)
    share, compared = _depth_agreement(reference, current, T, level, float(tolerance), float(tolerance_abs))
    return float(share), int(compared)


