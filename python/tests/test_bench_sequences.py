"""The benchmark's synthetic variants (bench/sequences.py): the contrast and exposure changes
are applied to a rendered sequence as documented, and fr1/rpy is found only where it is."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture(scope="module")
def sequences():
    spec = importlib.util.spec_from_file_location("bench_sequences_under_test",
                                                  BENCH / "sequences.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop(spec.name, None)


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    from densevo import synth

    out = tmp_path_factory.mktemp("variants") / "room"
    synth.write_sequence(out, frames=4, motion="slow", width=64, height=48, seed=3, supersample=1)
    return out


def _colour(folder: Path):
    names = [l.split()[1] for l in (folder / "rgb.txt").read_text().splitlines()
             if l.strip() and not l.startswith("#")]
    return [np.asarray(Image.open(folder / n).convert("RGB"), dtype=np.float64) for n in names]


def _copy(src: Path, dst: Path) -> Path:
    import shutil

    shutil.copytree(src, dst)
    return dst


def test_contrast_variant_scales_about_mid_grey(sequences, rendered, tmp_path):
    before = _colour(rendered)
    out = _copy(rendered, tmp_path / "low")
    sequences.apply_variant(out, "contrast_0.3")
    for a, b in zip(before, _colour(out)):
        assert np.abs(b - (128.0 + 0.3 * (a - 128.0))).max() <= 0.5
        assert b.std() == pytest.approx(0.3 * a.std(), rel=0.05)


def test_exposure_variant_records_what_it_applied(sequences, rendered, tmp_path):
    before = _colour(rendered)
    out = _copy(rendered, tmp_path / "exp")
    sequences.apply_variant(out, "exposure", seed=7)
    after = _colour(out)
    rows = [l.split() for l in (out / "exposure.txt").read_text().splitlines()
            if l.strip() and not l.startswith("#")]
    assert len(rows) == len(before)
    gains = [float(r[1]) for r in rows]
    assert gains[0] == 1.0 and all(0.75 <= g <= 4.0 / 3.0 for g in gains)
    assert len(set(gains[1:])) == len(gains) - 1  # a new draw per frame
    for (_, g, o), a, b in zip(rows, before, after):
        expected = np.clip(float(g) * a + 255.0 * float(o), 0, 255)
        assert np.abs(b - expected).max() <= 0.5
    with pytest.raises(ValueError, match="unknown variant"):
        sequences.apply_variant(out, "sepia")


def test_fr1_rpy_only_where_it_is(sequences, tmp_path, monkeypatch):
    monkeypatch.delenv("DENSEVO_FR1_RPY", raising=False)
    monkeypatch.setenv("DENSEVO_DATA", str(tmp_path))
    assert sequences.fr1_rpy_folder() is None
    assert "fr1_rpy" not in sequences.default_sequences()
    (tmp_path / "rgbd_dataset_freiburg1_rpy").mkdir()
    assert sequences.fr1_rpy_folder() == tmp_path / "rgbd_dataset_freiburg1_rpy"
    assert "fr1_rpy" in sequences.default_sequences()
