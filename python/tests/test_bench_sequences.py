"""The benchmark's sequences (bench/sequences.py): full fr1/rpy is found only where it is, and
every synthetic variant names options that densevo.synth accepts."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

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


def test_fr1_rpy_only_where_it_is(sequences, tmp_path, monkeypatch):
    monkeypatch.delenv("DENSEVO_FR1_RPY", raising=False)
    monkeypatch.setenv("DENSEVO_DATA", str(tmp_path))
    assert sequences.fr1_rpy_folder() is None
    assert "fr1_rpy" not in sequences.default_sequences()
    (tmp_path / "rgbd_dataset_freiburg1_rpy").mkdir()
    assert sequences.fr1_rpy_folder() == tmp_path / "rgbd_dataset_freiburg1_rpy"
    assert "fr1_rpy" in sequences.default_sequences()


def test_synthetic_variants_render(sequences, tmp_path):
    from densevo import synth

    for name, params in sequences.SYNTHETIC.items():
        assert name in sequences.DESCRIPTIONS
        synth.write_sequence(tmp_path / name, frames=2, width=32, height=24, supersample=1,
                             **params)
        assert (tmp_path / name / "groundtruth.txt").is_file()
