"""The rotation search of the odometry (``OdometryOptions.rotation_search_agreement``): a turn
beyond the basin of convergence of the coarse-to-fine alignment, tracked from a still
prediction, is found from turned guesses; frames that need no search are tracked exactly as
without it; the options are checked."""

from __future__ import annotations

import numpy as np
import pytest

import densevo
from densevo import synth


def _pair(yaw_deg, pitch_deg=0.0, seed=0):
    motion = np.array([0.0, 0.0, 0.0, np.radians(pitch_deg), np.radians(yaw_deg), 0.0])
    p = synth.render_pair(motion, noise=True, seed=seed)
    c = p["camera"]
    return p, densevo.PinholeCamera(c.fx, c.fy, c.cx, c.cy, c.width, c.height)


def _track(p, cam, **options):
    odo = densevo.Odometry(cam, densevo.OdometryOptions(**options))
    odo.track(p["ref_rgb"], p["ref_depth"], timestamp=0.0)
    fr = odo.track(p["cur_rgb"], p["cur_depth"], timestamp=1.0)
    x = densevo.se3_log(np.linalg.inv(p["T_cur_ref"]) @ np.linalg.inv(fr.T_world_cam))
    return fr, 1000 * np.linalg.norm(x[:3]), np.degrees(np.linalg.norm(x[3:]))


@pytest.mark.parametrize("yaw, pitch", [(8.0, 0.0), (-8.0, 0.0), (6.0, 6.0)])
def test_a_turn_beyond_the_basin_is_found(yaw, pitch):
    p, cam = _pair(yaw, pitch)
    plain, plain_mm, plain_deg = _track(p, cam, rotation_search_agreement=0.0)
    # Without the search the turn is missed: a wrong pose (sometimes even passing the checks)
    # or a failure.
    assert plain_deg > 3.0 or not plain.ok
    fr, mm, deg = _track(p, cam, rotation_search_agreement=0.8)
    assert fr.ok, fr.status
    assert mm < 2.0 and deg < 0.1, (mm, deg)
    assert fr.depth_agreement > 0.9


def test_a_frame_that_needs_no_search_is_tracked_as_without_it():
    p, cam = _pair(3.0)
    plain, _, _ = _track(p, cam, rotation_search_agreement=0.0)
    searched, mm, _ = _track(p, cam, rotation_search_agreement=0.8)
    assert plain.ok and mm < 2.0
    assert np.array_equal(plain.T_world_cam, searched.T_world_cam)
    assert plain.iterations == searched.iterations and plain.status == searched.status


def test_options_are_checked():
    o = densevo.OdometryOptions(rotation_search_agreement=0.8, rotation_search_deg=4.0)
    back = densevo.OdometryOptions.from_dict(o.to_dict())
    assert (back.rotation_search_agreement, back.rotation_search_deg) == (0.8, 4.0)
    for bad in ({"rotation_search_agreement": -0.1}, {"rotation_search_agreement": 1.5},
                {"rotation_search_deg": 0.0}, {"rotation_search_deg": float("nan")}):
        with pytest.raises(ValueError, match=next(iter(bad))):
            densevo.OdometryOptions(**bad).validate()
