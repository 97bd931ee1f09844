"""Decoding the common PNGs of RGB-D datasets with OpenCV when it is installed.

Decoding the frames is a large part of a run's CPU time (docs/performance.md gives the
numbers). PNG is lossless, so Pillow and OpenCV give the same pixels; this module takes the
OpenCV path only for the two layouts whose result is exactly what Pillow gives
(:func:`read_png`): 8-bit RGB colour and 16-bit gray depth, without a transparency chunk, in a
well-formed file (every chunk's CRC right, ``IEND`` last). For every other file, and when
``cv2`` is not importable, it returns None and the caller decodes with Pillow (a dependency;
OpenCV is not), which also gives the error messages for bad files. A truncated or bit-flipped
file thus never reaches libpng, which would print its own error line on stderr.

``DENSEVO_PNG_DECODER=pillow`` in the environment turns the OpenCV path off.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path
from typing import Any, Optional, Tuple

import numpy as np

__all__ = ["RGB8", "GRAY16", "opencv_available", "read_png"]

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_IEND = b"\x00\x00\x00\x00IEND\xaeB`\x82"
#: (bit depth, colour type) of the IHDR chunk (PNG specification, 11.2.2).
RGB8 = (8, 2)
GRAY16 = (16, 0)

_cv2: Any = None
_cv2_checked = False


def _opencv() -> Any:
    """The ``cv2`` module, or None (not installed, or turned off by the environment)."""
    global _cv2, _cv2_checked
    if not _cv2_checked:
        _cv2_checked = True
        if os.environ.get("DENSEVO_PNG_DECODER", "").strip().lower() != "pillow":
            try:
                import cv2
            except ImportError:
                cv2 = None
            _cv2 = cv2 if cv2 is not None and hasattr(cv2, "imread") else None
    return _cv2


def opencv_available() -> bool:
    """Whether :func:`read_png` decodes with OpenCV in this process."""
    return _opencv() is not None


def _layout(data: bytes) -> Optional[Tuple[int, int, bool]]:
    """``(bit depth, colour type, has a tRNS chunk)`` of a well-formed PNG, else None.

    Well-formed: the signature, IHDR first, every chunk's CRC right and ``IEND`` last with
    nothing after it. A truncated or damaged file thus goes to Pillow, which reports it."""
    if len(data) < 45 or data[:8] != _SIGNATURE or data[12:16] != b"IHDR":
        return None
    depth, colour = data[24], data[25]
    transparency = False
    pos, end = 8, len(data)
    while pos + 12 <= end:
        length, kind = struct.unpack_from(">I4s", data, pos)
        stop = pos + 8 + length
        if stop + 4 > end:
            return None
        (crc,) = struct.unpack_from(">I", data, stop)
        if zlib.crc32(memoryview(data)[pos + 4:stop]) != crc:
            return None
        transparency |= kind == b"tRNS"
        pos = stop + 4
        if kind == b"IEND":
            return (depth, colour, transparency) if pos == end else None
    return None


def read_png(path: Path, layout: tuple) -> Optional[np.ndarray]:
    """The pixels of PNG ``path`` when it has ``layout`` (:data:`RGB8`: a ``(H, W, 3)`` uint8
    array in RGB order; :data:`GRAY16`: a ``(H, W)`` uint16 array), decoded by OpenCV; None when
    OpenCV is not available, the file has another layout or a transparency chunk, is not
    well-formed (:func:`_layout`), or OpenCV cannot decode it (the caller then uses Pillow).

    The array is what Pillow gives for the same file (``np.array(Image.open(path))``): both
    decode the samples without gamma or colour-profile conversion and without EXIF rotation."""
    cv2 = _opencv()
    if cv2 is None or path.suffix.lower() != ".png":
        return None
    try:
        data = path.read_bytes()
    except OSError:
        return None
    found = _layout(data)
    if found is None or found[:2] != layout or found[2]:
        return None
    rgb_flag = getattr(cv2, "IMREAD_COLOR_RGB", None) if layout == RGB8 else None
    if rgb_flag is not None:
        # OpenCV >= 4.10 decodes straight to RGB order. The layout is already RGB8, so
        # IMREAD_COLOR converts nothing; EXIF orientation is ignored, as Pillow does.
        flags = rgb_flag | cv2.IMREAD_IGNORE_ORIENTATION
    else:
        flags = cv2.IMREAD_UNCHANGED
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), flags)
    if image is None:
        return None
    if layout == RGB8:
        if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            return None
        if rgb_flag is not None:
            return image
        # BGR -> RGB with numpy (about 3 ms for 640x480): cv2.cvtColor may run on OpenCV's
        # own thread pool, and a run must use no threads besides those it declares.
        return np.ascontiguousarray(image[:, :, ::-1])
    if image.ndim != 2 or image.dtype != np.uint16:
        return None
    return image
