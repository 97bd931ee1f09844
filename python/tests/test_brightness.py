"""The affine brightness model of the alignment (``AlignOptions.brightness``): a known gain and
offset of the current image are recovered with the motion, the motion is as accurate as without
the exposure change, the estimate reaches ``FrameResult`` and the per-frame CSV, and the
options round trip and reject bad values."""

from __future__ import annotations

import numpy as np
import pytest

import densevo
from densevo import synth
from densevo.cli.config import build_options, read_config
from densevo.io.resume import COLUMNS, COLUMNS_WITHOUT_BRIGHTNESS, MAGIC, format_row, read_frames
from densevo.odometry import FrameResult
from densevo.options import align_options_from_dict, align_options_to_dict

MOTION = [0.03, 0.02, -0.03, np.radians(-2.0), np.radians(2.5), np.radians(1.0)]


def error_mm_deg(T_est, T_true):
    x = densevo.se3_log(np.linalg.inv(T_true) @ T_est)
    return 1000 * np.linalg.norm(x[:3]), np.degrees(np.linalg.norm(x[3:]))


@pytest.fixture(scope="module")
def pair():
    p = synth.render_pair(np.array(MOTION), noise=False, seed=1)
    c = p["camera"]
    cam = densevo.PinholeCamera(c.fx, c.fy, c.cx, c.cy, c.width, c.height)
    return p, cam


def frames(p, cam, gain=1.0, offset=0.0):
    cur = (gain * p["cur_gray"] + offset).astype(np.float32)
    return densevo.RgbdFrame(p["ref_gray"], p["ref_depth"], cam), densevo.RgbdFrame(cur, p["cur_depth"], cam)


def test_known_gain_and_offset_are_recovered_with_the_motion(pair):
    p, cam = pair
    ref, cur = frames(p, cam)
    none = densevo.AlignOptions(brightness="none")
    base = densevo.align(ref, cur, none)
    assert base.ok and base.brightness == "off" and (base.gain, base.offset) == (1.0, 0.0)
    base_mm, base_deg = error_mm_deg(base.T_cur_ref, p["T_cur_ref"])
    affine = densevo.AlignOptions(brightness="affine")
    same = densevo.align(ref, cur, affine)
    assert same.ok and same.brightness == "estimated"
    for gain, offset in ((1.3, -0.05), (0.8, 0.1)):
        ref, cur = frames(p, cam, gain, offset)
        r = densevo.align(ref, cur, affine)
        assert r.ok and r.brightness == "estimated", r
        # The change of exposure within 1 %: the estimate against the one between the unchanged
        # images, whose gain is below 1 by the contrast that bilinear interpolation of the
        # current image loses on this sharp texture (about 2 % here; the C++ test's smooth
        # scene recovers the absolute gain within 1 %).
        assert abs(r.gain / same.gain - gain) < 0.01 * gain, (r.gain, same.gain)
        assert abs((r.offset - gain * same.offset) - offset) < 0.01, (r.offset, same.offset)
        assert abs(r.gain - gain) < 0.03 * gain and abs(r.offset - offset) < 0.02
        # The motion as accurately as without the exposure change and the model.
        t_mm, r_deg = error_mm_deg(r.T_cur_ref, p["T_cur_ref"])
        assert t_mm < max(1.5 * base_mm, 0.1) and r_deg < max(1.5 * base_deg, 0.005), (t_mm, base_mm)
        # Without the model the same pair is tracked worse.
        plain = densevo.align(ref, cur, none)
        assert error_mm_deg(plain.T_cur_ref, p["T_cur_ref"])[0] > 2 * t_mm


def test_an_implausible_gain_is_dropped_and_reported(pair):
    p, cam = pair
    ref, cur = frames(p, cam, 3.0, 0.0)
    r = densevo.align(ref, cur, densevo.AlignOptions(brightness="affine"))
    assert r.brightness == "out_of_range" and (r.gain, r.offset) == (1.0, 0.0)


def test_auto_uses_the_model_only_where_the_exposure_changed(pair):
    """``brightness="auto"``: on equally exposed images the alignment without the model, bit for
    bit (status ``unchanged``); on a changed exposure the affine alignment, bit for bit."""
    p, cam = pair
    auto = densevo.AlignOptions(brightness="auto")
    ref, cur = frames(p, cam)
    r = densevo.align(ref, cur, auto)
    plain = densevo.align(ref, cur, densevo.AlignOptions(brightness="none"))
    assert r.ok and r.brightness == "unchanged" and (r.gain, r.offset) == (1.0, 0.0)
    assert np.array_equal(r.T_cur_ref, plain.T_cur_ref) and r.iterations == plain.iterations
    affine = densevo.AlignOptions(brightness="affine")
    for gain, offset in ((1.1, 0.0), (0.9, 0.0), (1.0, 0.04), (1.0, -0.04)):
        ref, cur = frames(p, cam, gain, offset)
        r = densevo.align(ref, cur, auto)
        a = densevo.align(ref, cur, affine)
        assert r.ok and r.brightness == "estimated", (gain, offset, r)
        assert np.array_equal(r.T_cur_ref, a.T_cur_ref) and (r.gain, r.offset) == (a.gain, a.offset)
    # The gates are options, checked like the others.
    closed = densevo.AlignOptions(brightness="auto", brightness_auto_gain=1.0, brightness_auto_mean=1.0)
    assert densevo.align(ref, cur, closed).brightness == "unchanged"
    for name in ("brightness_auto_gain", "brightness_auto_mean"):
        with pytest.raises(ValueError, match=name):
            densevo.AlignOptions(**{name: -0.1})


def test_auto_compares_the_part_of_the_scene_both_images_see():
    """A 6 deg pitch brings new content into the view: the whole images' spreads differ by more
    than the gate's 3 % with the same exposure. From a good prediction (what the odometry's
    constant-velocity guess gives), ``auto`` compares the part of the scene both images see,
    keeps the model off and aligns as ``none``, bit for bit; from the identity, the overlap is
    misjudged and the gate opens."""
    p = synth.render_pair(np.array([0.0, 0.0, 0.0, np.radians(6.0), 0.0, 0.0]), noise=False, seed=0)
    c = p["camera"]
    cam = densevo.PinholeCamera(c.fx, c.fy, c.cx, c.cy, c.width, c.height)

    def coarse(img):  # the coarsest level of 640x480 (80x60), as block means
        return img.reshape(60, 8, 80, 8).mean(axis=(1, 3))

    assert abs(np.log(coarse(p["cur_gray"]).std() / coarse(p["ref_gray"]).std())) > 0.03
    ref = densevo.RgbdFrame(p["ref_gray"], p["ref_depth"], cam)
    cur = densevo.RgbdFrame(p["cur_gray"], p["cur_depth"], cam)
    auto = densevo.AlignOptions(brightness="auto")
    guided = densevo.align(ref, cur, auto, initial=p["T_cur_ref"])
    plain = densevo.align(ref, cur, densevo.AlignOptions(brightness="none"), initial=p["T_cur_ref"])
    assert guided.ok and guided.brightness == "unchanged"
    assert np.array_equal(guided.T_cur_ref, plain.T_cur_ref)
    assert densevo.align(ref, cur, auto).brightness != "unchanged"


def test_options_round_trip_and_reject_bad_values(tmp_path):
    o = densevo.AlignOptions(brightness="affine", brightness_max_gain=3.0)
    d = align_options_to_dict(o)
    assert d["brightness"] == "affine" and d["brightness_max_gain"] == 3.0
    back = align_options_from_dict(d)
    assert back.brightness == "affine" and back.brightness_max_gain == 3.0
    assert densevo.AlignOptions().brightness in ("none", "affine", "auto")
    with pytest.raises(ValueError, match="brightness"):
        densevo.AlignOptions(brightness="linear")
    with pytest.raises(ValueError, match="brightness_max_gain"):
        densevo.AlignOptions(brightness_max_gain=1.0)
    with pytest.raises(ValueError, match="brightness"):
        align_options_from_dict({"brightness": "gamma"})
    pytest.importorskip("tomllib", reason="reading TOML needs Python 3.11 (tomllib)")
    path = tmp_path / "opts.toml"
    path.write_text('[align]\nbrightness = "affine"\nbrightness_max_gain = 1.5\n')
    options = build_options(read_config(path), source=f"config {path}")
    assert options.align.brightness == "affine" and options.align.brightness_max_gain == 1.5
    path.write_text('[align]\nbrightness = "exposure"\n')
    with pytest.raises(ValueError, match="brightness"):
        build_options(read_config(path), source=f"config {path}")


def test_odometry_reports_the_estimate_and_the_csv_keeps_it(pair, tmp_path):
    p, cam = pair
    odo = densevo.Odometry(cam, densevo.OdometryOptions(align=densevo.AlignOptions(brightness="affine")))
    odo.track((255 * p["ref_gray"]).astype(np.uint8), p["ref_depth"], timestamp=0.0)
    cur = np.clip(255 * (1.2 * p["cur_gray"] - 0.03), 0, 255).astype(np.uint8)
    fr = odo.track(cur, p["cur_depth"], timestamp=1.0)
    assert fr.ok and fr.brightness == "estimated", fr.status
    assert abs(fr.gain - 1.2) < 0.04 and abs(fr.offset + 0.03) < 0.02
    path = tmp_path / "t.txt.frames.csv"
    path.write_text(MAGIC + "{}\n" + ",".join(COLUMNS) + "\n" + format_row(fr))
    _, rows = read_frames(path)
    assert (rows[0].gain, rows[0].offset, rows[0].brightness) == (fr.gain, fr.offset, "estimated")
    # A file written before the brightness columns existed is still read.
    old = format_row(fr).split(",")
    k = COLUMNS.index("gain")
    path.write_text(MAGIC + "{}\n" + ",".join(COLUMNS_WITHOUT_BRIGHTNESS) + "\n" + ",".join(old[:k] + old[k + 3:]))
    _, rows = read_frames(path)
    assert (rows[0].gain, rows[0].offset, rows[0].brightness) == (1.0, 0.0, "off")
    assert np.allclose(rows[0].T_world_cam, fr.T_world_cam)
