"""The per-frame sidecar of ``densevo run`` (``<trajectory>.frames.csv``): see
:mod:`densevo.io.resume`, where it is read and written; its names stay importable from here."""

from ..io.resume import (  # noqa: F401
    COLUMNS,
    COV_COLUMNS,
    MAGIC,
    POSE_COLUMNS,
    FramesWriter,
    format_row,
    read_frames,
    sidecar_path,
)

__all__ = ["COLUMNS", "MAGIC", "FramesWriter", "format_row", "read_frames", "sidecar_path"]
