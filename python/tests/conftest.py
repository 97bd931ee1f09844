"""Fixtures shared by the test files (helper functions are in ``helpers.py``)."""

from __future__ import annotations

import pytest


@pytest.fixture
def in_tmp(tmp_path, monkeypatch):
    """Run the test in its ``tmp_path``, so that default outputs (e.g. ./<name>.densevo.txt,
    ./densevo_demo.png) land there. A test file applies it to all its tests with
    ``pytestmark = pytest.mark.usefixtures("in_tmp")``."""
    monkeypatch.chdir(tmp_path)
