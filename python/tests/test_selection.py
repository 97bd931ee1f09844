"""Reference point selection (``AlignOptions.selection``) on smooth, low-contrast synthetic scenes.

The scenes come from :mod:`densevo.synth` with ``texture="smooth"``: slowly varying paint on every
surface, where the fixed gradient threshold keeps only object outlines (about 2 % of the pixels).
"""

from __future__ import annotations

import numpy as np
import pytest

import densevo
from densevo import synth
from densevo.errors import InputError
from densevo.options import align_options_from_dict

#: Per-pair bound on the translation error against ground truth (mm). Measured on these three
#: pairs: adaptive selection at most ~0.8 mm; the fixed threshold (the only rule before
#: ``selection`` existed) 2-2.7 mm.
BOUND_MM = 1.2


def _motions():
    rng = np.random.default_rng(5)
    return [np.concatenate([rng.normal(0, 0.01, 3), rng.normal(0, 0.01, 3)]) for _ in range(3)]


def _frames(pair):
    cam = pair["camera"]
    camera = densevo.PinholeCamera(cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height)
    return (densevo.RgbdFrame(pair["ref_rgb"], pair["ref_depth"], camera),
            densevo.RgbdFrame(pair["cur_rgb"], pair["cur_depth"], camera))


@pytest.fixture(scope="module")
def smooth_pairs():
    return [synth.render_pair(xi, noise=True, seed=i, texture="smooth") for i, xi in enumerate(_motions())]


def _translation_errors_mm(pairs, **options):
    errors = []
    for pair in pairs:
        ref, cur = _frames(pair)
        result = densevo.align(ref, cur, densevo.AlignOptions(threads=1, **options))
        D = np.linalg.inv(pair["T_cur_ref"]) @ result.T_cur_ref
        errors.append(1000 * float(np.linalg.norm(D[:3, 3])) if result.ok else np.inf)
    return errors


def test_smooth_texture_stays_accurate_with_adaptive_selection(smooth_pairs):
    adaptive = _translation_errors_mm(smooth_pairs, selection="adaptive")
    assert max(adaptive) < BOUND_MM, adaptive
    # The fixed threshold keeps too few pixels on this scene: the bound fails with it.
    fixed = _translation_errors_mm(smooth_pairs, selection="threshold")
    assert max(fixed) > BOUND_MM, fixed


def test_selected_points_change_by_less_than_twice_at_contrast_0_3():
    xi = _motions()[0]
    counts = {}
    for contrast in (1.0, 0.3):
        pair = synth.render_pair(xi, noise=True, seed=0, texture="smooth", contrast=contrast)
        ref, cur = _frames(pair)
        for rule in ("adaptive", "threshold"):
            result = densevo.align(ref, cur, densevo.AlignOptions(threads=1, selection=rule))
            counts[rule, contrast] = np.array([level.points for level in result.levels], float)
    ratio = counts["adaptive", 1.0] / counts["adaptive", 0.3]
    assert np.all(counts["adaptive", 0.3] > 1000)
    assert np.all((ratio < 2.0) & (ratio > 0.5)), ratio
    # The fixed threshold loses most of its points at some level.
    assert np.max(counts["threshold", 1.0] / counts["threshold", 0.3]) > 2.0


def test_selection_options_from_a_config_mapping():
    options = align_options_from_dict({"selection": "adaptive", "selection_density": 0.3,
                                       "selection_block": 16, "selection_floor": 0.5,
                                       "selection_block_factor": 1.0})
    assert options.selection == "adaptive"
    assert options.selection_density == pytest.approx(0.3)
    assert densevo.AlignOptions().selection in ("adaptive", "threshold")
    for bad, name in (({"selection": "dso"}, "selection"), ({"selection_density": 0.0}, "selection_density"),
                      ({"selection_floor": 0.0}, "selection_floor"), ({"selection_block": 1}, "selection_block"),
                      ({"selection_block_factor": -1.0}, "selection_block_factor")):
        with pytest.raises(InputError, match=name):
            align_options_from_dict(bad)


def test_smooth_scene_options_are_checked():
    with pytest.raises(InputError, match="texture"):
        synth.Scene.default(0, texture="marble")
    with pytest.raises(InputError, match="contrast"):
        synth.Scene.default(0, contrast=0.0)
    low = synth.Scene.default(0, texture="smooth", contrast=0.3)
    full = synth.Scene.default(0, texture="smooth")
    a, b = np.array(full.room.surfaces[0].colour_a), np.array(full.room.surfaces[0].colour_b)
    la, lb = np.array(low.room.surfaces[0].colour_a), np.array(low.room.surfaces[0].colour_b)
    np.testing.assert_allclose(lb - la, 0.3 * (b - a))
    np.testing.assert_allclose(la + lb, a + b)
