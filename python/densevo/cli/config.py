"""Config files of ``densevo run``: read by :func:`densevo.io.read_config`, turned into options
by :func:`densevo.options.build_options` (names kept importable from here)."""

from ..io.config import read_config  # noqa: F401
from ..options import build_options  # noqa: F401

__all__ = ["build_options", "read_config"]
