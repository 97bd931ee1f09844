"""The depth check of the odometry (``densevo.depth_check.depth_agreement``): the core's count
against a direct numpy evaluation of the documented rule, the shares that separate a correct
motion from a wrong one, and the errors on bad input."""

from __future__ import annotations

import numpy as np
import pytest

import densevo
from densevo import synth
from densevo.depth_check import _check_level, depth_agreement
from densevo.errors import InputError


def _frames(motion, seed=0):
    p = synth.render_pair(np.asarray(motion, dtype=float), noise=True, seed=seed)
    c = p["camera"]
    cam = densevo.PinholeCamera(c.fx, c.fy, c.cx, c.cy, c.width, c.height)
    odo = densevo.Odometry(cam)
    return odo.make_frame(p["ref_rgb"], p["ref_depth"]), odo.make_frame(p["cur_rgb"], p["cur_depth"]), p


def _numpy_rule(reference, current, T, tolerance=0.03, tolerance_abs=0.01):
    """The rule of depth_agreement's docstring, written out with numpy arrays."""
    level = _check_level(reference)
    cam = reference.camera.at_level(level)
    z_ref, z_cur = reference.depth(level), current.depth(level)
    h, w = z_ref.shape
    v, u = np.nonzero(np.isfinite(z_ref))
    z = z_ref[v, u].astype(np.float64)
    p = np.stack(((u - cam.cx) / cam.fx * z, (v - cam.cy) / cam.fy * z, z))
    q = T[:3, :3] @ p + T[:3, 3:4]
    q = q[:, q[2] > 1e-6]
    uq = np.rint(cam.fx * q[0] / q[2] + cam.cx)
    vq = np.rint(cam.fy * q[1] / q[2] + cam.cy)
    inside = (uq >= 0) & (uq <= w - 1) & (vq >= 0) & (vq <= h - 1)
    measured = z_cur[vq[inside].astype(np.intp), uq[inside].astype(np.intp)].astype(np.float64)
    predicted = q[2][inside]
    ok = np.isfinite(measured)
    measured, predicted = measured[ok], predicted[ok]
    agree = np.abs(predicted - measured) <= tolerance_abs + tolerance * predicted
    return (np.count_nonzero(agree) / measured.size if measured.size else np.nan), int(measured.size)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_core_counts_as_the_documented_rule(seed):
    rng = np.random.default_rng(seed)
    ref, cur, p = _frames([0.03, -0.01, 0.02, 0.02, -0.03, 0.01], seed=seed)
    for k in range(6):
        # The true motion, and motions off by up to 10 cm and 6 deg.
        d = np.zeros(6) if k == 0 else rng.normal(0.0, [0.05, 0.05, 0.05, 0.05, 0.05, 0.05])
        T = densevo.se3_exp(d) @ p["T_cur_ref"]
        for tol, tol_abs in ((0.03, 0.01), (0.005, 0.0)):
            share, compared = depth_agreement(ref, cur, T, tol, tol_abs)
            want_share, want_compared = _numpy_rule(ref, cur, T, tol, tol_abs)
            assert compared == want_compared
            assert compared > 500
            assert abs(share - want_share) <= 1.0 / compared  # a tie may round either way


def test_a_correct_motion_agrees_and_a_wrong_one_does_not():
    ref, cur, p = _frames([0.03, -0.01, 0.02, 0.02, -0.03, 0.01])
    good, n = depth_agreement(ref, cur, p["T_cur_ref"])
    assert good > 0.95 and n > 1000
    wrong = densevo.se3_exp(np.array([0.0, 0.0, 0.0, 0.0, np.radians(8.0), 0.0])) @ p["T_cur_ref"]
    bad, _ = depth_agreement(ref, cur, wrong)
    assert bad < 0.7


def test_nothing_compared_gives_nan():
    ref, cur, p = _frames([0.0] * 6)
    behind = np.eye(4)
    behind[2, 3] = -100.0  # every point ends behind the camera
    share, compared = depth_agreement(ref, cur, behind)
    assert compared == 0 and np.isnan(share)


def test_bad_input_is_rejected():
    ref, cur, p = _frames([0.0] * 6)
    with pytest.raises(InputError, match="4x4"):
        depth_agreement(ref, cur, np.eye(3))
    T = np.eye(4)
    T[0, 3] = np.nan
    with pytest.raises(InputError, match="finite"):
        depth_agreement(ref, cur, T)
