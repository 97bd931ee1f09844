"""Helper functions shared by the test files (fixtures are in ``conftest.py``)."""

from __future__ import annotations

from pathlib import Path

import pytest

from densevo.cli import main


def cli(capsys, *args):
    """Run ``densevo *args`` in this process: ``(exit code, stdout, stderr)``."""
    code = main([str(a) for a in args])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code, err, expected_code=1, match=None):
    """The command failed with ``expected_code`` and printed exactly one line
    ``densevo: error: ...`` (containing ``match``) and no traceback."""
    assert code == expected_code, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("densevo: error: "), err
    assert "Traceback" not in err
    if match is not None:
        assert match in lines[0], lines[0]


def write_room(tmp_path_factory, name: str, frames: int, width: int, height: int,
               seed: int, folder: str = "room") -> Path:
    """``frames`` rendered frames (slow motion) of the synthetic room at ``width`` x ``height``
    in TUM layout, with camera.txt and groundtruth.txt: ``<new temporary folder name>/folder``."""
    synth = pytest.importorskip("densevo.synth")
    out = tmp_path_factory.mktemp(name) / folder
    synth.write_sequence(out, frames=frames, motion="slow", width=width, height=height, seed=seed)
    return out
