"""Reading sequences in the TUM RGB-D benchmark layout.

Layout (https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats)::

    <folder>/rgb.txt            "timestamp filename" per line, e.g. "1305031102.175304 rgb/....png"
    <folder>/depth.txt          same for the depth images
    <folder>/associations.txt   optional: "t_rgb rgb_file t_depth depth_file" per line
    <folder>/groundtruth.txt    optional: "timestamp tx ty tz qx qy qz qw" (T_world_cam)
    <folder>/rgb/*.png          8-bit colour images
    <folder>/depth/*.png        16-bit depth images, depth in metres = value / 5000, 0 = missing

Colour and depth are recorded by separate sensors with unsynchronised clocks, so a sequence is a
list of colour/depth *pairs* found by time association (TUM's ``associate.py``) unless an
``associations.txt`` provides them.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, List, Optional, Sequence, Tuple

import numpy as np

from ..errors import InputError
from . import png_decode
from ._text import PathLike, iter_records, parse_float
from .camera_presets import CAMERA_PRESETS, CameraSpec, preset_for_folder
from .trajectory import Trajectory, read_trajectory

__all__ = [
    "DEPTH_SCALE",
    "TumSequence",
    "associate",
    "load_sequence",
    "read_depth",
    "read_file_list",
    "read_frame_pair",
    "read_rgb",
]

#: TUM depth PNGs store depth in units of 1/5000 m (file_formats page, "depth images").
DEPTH_SCALE = 5000.0


def read_file_list(path: PathLike) -> List[Tuple[float, List[str]]]:
    """Read a TUM list file (``rgb.txt``, ``depth.txt``, ``associations.txt``, ...).

    Each data line is a timestamp followed by at least one field; fields are separated by spaces,
    tabs or commas; lines starting with ``#`` and blank lines are ignored. Returns
    ``[(timestamp, [field, ...]), ...]`` in file order (an empty list for a file without data
    lines). A line whose first field is not a finite number, or that has no field after the
    timestamp, raises :class:`InputError` naming ``file:line``.
    """
    entries: List[Tuple[float, List[str]]] = []
    for number, fields in iter_records(path, "list file"):
        where = f"{path}:{number}"
        stamp = parse_float(fields[0], where, "timestamp")
        if len(fields) < 2:
            raise InputError(f"{where}: expected 'timestamp data...', got only a timestamp")
        entries.append((stamp, fields[1:]))
    return entries


def associate(
    stamps_a: Sequence[float],
    stamps_b: Sequence[float],
    max_difference: float = 0.02,
    offset: float = 0.0,
) -> List[Tuple[int, int]]:
    """Pair two lists of timestamps, with the semantics of TUM's ``associate.py``.

    All pairs with ``|a - (b + offset)| < max_difference`` are candidates; they are taken greedily
    in order of increasing time difference (ties: smaller ``a``, then smaller ``b``), each stamp of
    either list being used at most once. Returns ``[(index_a, index_b), ...]`` sorted by
    ``stamps_a[index_a]``. Stamps need not be sorted.
    """
    a = np.asarray(stamps_a, dtype=np.float64).reshape(-1)
    b = np.asarray(stamps_b, dtype=np.float64).reshape(-1)
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise InputError("associate: timestamps must be finite")
    if not (np.isfinite(max_difference) and max_difference > 0):
        raise InputError(
            f"associate: max_difference must be a positive number, got {max_difference!r}"
        )
    if not np.isfinite(offset):
        raise InputError(f"associate: offset must be finite, got {offset!r}")
    if a.size == 0 or b.size == 0:
        return []

    # Candidate generation in O((N + M) log M + K) instead of the reference's O(N M): for every a,
    # the b's inside a window that is slightly wider than needed (so rounding in b + offset cannot
    # lose a pair); the exact strict test below then decides, as in associate.py.
    shifted = b + offset
    order_b = np.argsort(shifted, kind="stable")
    sorted_b = shifted[order_b]
    # A few ulps of the largest stamp bound the rounding of b + offset and of a -/+ max_difference.
    scale = max(1.0, float(np.max(np.abs(shifted))), float(np.max(np.abs(a))))
    margin = 8.0 * np.finfo(np.float64).eps * scale
    lo = np.searchsorted(sorted_b, a - max_difference - margin, side="left")
    hi = np.searchsorted(sorted_b, a + max_difference + margin, side="right")
    counts = hi - lo
    total = int(counts.sum())
    if total == 0:
        return []
    ia = np.repeat(np.arange(a.size), counts)
    starts = np.repeat(lo - np.cumsum(counts) + counts, counts)
    ib = order_b[starts + np.arange(total)]
    diff = np.abs(a[ia] - (b[ib] + offset))
    keep = diff < max_difference
    ia, ib, diff = ia[keep], ib[keep], diff[keep]

    # associate.py sorts (diff, a, b) tuples; lexsort's last key is the primary one.
    order = np.lexsort((b[ib], a[ia], diff))
    used_a = np.zeros(a.size, dtype=bool)
    used_b = np.zeros(b.size, dtype=bool)
    matches: List[Tuple[int, int]] = []
    for i, j in zip(ia[order].tolist(), ib[order].tolist()):
        if not used_a[i] and not used_b[j]:
            used_a[i] = used_b[j] = True
            matches.append((i, j))
    matches.sort(key=lambda m: (a[m[0]], m[0]))
    return matches


def _decode_image(path: PathLike, to_array: Callable[[Any], np.ndarray]) -> np.ndarray:
    """Open an image with Pillow, decode it fully and convert it with ``to_array(img)``.

    Decoding happens inside the ``with`` block so the file is closed on every path, and so that
    truncated or corrupt data fails here, as an :class:`InputError` naming the file.
    """
    from PIL import Image, UnidentifiedImageError

    p = Path(path)
    if not p.is_file():
        raise InputError(f"image not found: {p}")
    try:
        with Image.open(p) as img:
            img.load()
            return to_array(img)
    except InputError:
        raise
    except (
        UnidentifiedImageError,
        Image.DecompressionBombError,
        OSError,
        SyntaxError,
        ValueError,
    ) as exc:
        raise InputError(f"cannot read image {p}: {exc}") from None


def _rgb_array(path: PathLike, img: Any) -> np.ndarray:
    if img.mode not in ("RGB", "L", "P", "RGBA", "LA", "1", "RGBX"):
        raise InputError(
            f"{path}: expected an 8-bit colour or gray image, got Pillow mode {img.mode!r}"
        )
    return np.array(img if img.mode == "RGB" else img.convert("RGB"), dtype=np.uint8)


def _depth_array(path: PathLike, img: Any) -> np.ndarray:
    if img.mode.startswith("I;16"):
        return np.array(img).astype(np.uint16, copy=False)
    if img.mode == "I":
        # Older Pillow versions decode 16-bit gray PNGs as 32-bit "I"; accept if the values fit.
        data = np.array(img)
        if data.size and (data.min() < 0 or data.max() > 0xFFFF):
            raise InputError(f"{path}: depth must be 16-bit, got 32-bit values outside 0..65535")
        return data.astype(np.uint16)
    raise InputError(f"{path}: depth must be 16-bit single-channel, got Pillow mode {img.mode!r}")


def read_rgb(path: PathLike) -> np.ndarray:
    """Read a colour image as a ``(H, W, 3)`` uint8 array in RGB order.

    8-bit gray, palette and RGBA images are converted to 3 channels (alpha dropped); other modes
    (e.g. 16-bit) raise :class:`InputError`, as do missing, unreadable or corrupt files.
    Plain 8-bit RGB PNGs are decoded by OpenCV when it is installed (the same pixels, faster:
    :mod:`densevo.io.png_decode`), everything else by Pillow.
    """
    fast = png_decode.read_png(Path(path), png_decode.RGB8)
    if fast is not None:
        return fast
    return _decode_image(path, lambda img: _rgb_array(path, img))


def read_depth(path: PathLike) -> np.ndarray:
    """Read a TUM depth image as a ``(H, W)`` uint16 array (metres = value / :data:`DEPTH_SCALE`).

    The image must be single-channel 16-bit; an 8-bit image (which would silently quantise depth
    to 256 levels) raises :class:`InputError` ("depth must be 16-bit"), as do missing, unreadable
    or corrupt files. 16-bit gray PNGs are decoded by OpenCV when it is installed, as in
    :func:`read_rgb`.
    """
    fast = png_decode.read_png(Path(path), png_decode.GRAY16)
    if fast is not None:
        return fast
    return _decode_image(path, lambda img: _depth_array(path, img))


def read_frame_pair(rgb_path: PathLike, depth_path: PathLike) -> Tuple[np.ndarray, np.ndarray]:
    """Read a colour image and its depth image; they must have the same size."""
    rgb = read_rgb(rgb_path)
    depth = read_depth(depth_path)
    if rgb.shape[:2] != depth.shape:
        raise InputError(
            f"image sizes differ: {rgb_path} is {rgb.shape[1]}x{rgb.shape[0]}, "
            f"{depth_path} is {depth.shape[1]}x{depth.shape[0]}"
        )
    return rgb, depth


@dataclass
class TumSequence:
    """Associated colour/depth frames of one TUM-layout folder.

    Attributes:
        root: the sequence folder.
        rgb_stamps, depth_stamps: ``(N,)`` float64 timestamps of frame ``i``'s two images.
        rgb_paths, depth_paths: absolute image paths.
        groundtruth: the ``groundtruth.txt`` trajectory, or ``None`` when absent.
        camera_preset: preset name implied by the folder name (see ``preset_for_folder``).
        association_source: ``"associations.txt"`` or ``"rgb.txt+depth.txt"`` (associated here).
    """

    root: Path
    rgb_stamps: np.ndarray
    rgb_paths: List[Path]
    depth_stamps: np.ndarray
    depth_paths: List[Path]
    groundtruth: Optional[Trajectory] = None
    camera_preset: str = "ros"
    association_source: str = "associations.txt"

    def __len__(self) -> int:
        return len(self.rgb_paths)

    @property
    def timestamps(self) -> np.ndarray:
        """Frame timestamps: the colour stamps (the convention of TUM's evaluation tools)."""
        return self.rgb_stamps

    @property
    def camera(self) -> CameraSpec:
        """The :class:`CameraSpec` of :attr:`camera_preset`."""
        return CAMERA_PRESETS[self.camera_preset]

    def read_frame(self, index: int) -> Tuple[np.ndarray, np.ndarray]:
        """``(rgb (H,W,3) uint8, depth (H,W) uint16)`` of frame ``index``."""
        return read_frame_pair(self.rgb_paths[index], self.depth_paths[index])


def _read_associations(path: Path) -> List[Tuple[float, str, float, str]]:
    rows = []
    for number, fields in iter_records(path, "associations file"):
        where = f"{path}:{number}"
        if len(fields) != 4:
            raise InputError(
                f"{where}: expected 4 fields 't_rgb rgb_file t_depth depth_file', got {len(fields)}"
            )
        t_rgb = parse_float(fields[0], where, "rgb timestamp")
        t_depth = parse_float(fields[2], where, "depth timestamp")
        rows.append((t_rgb, fields[1], t_depth, fields[3]))
    return rows


def _listed_image(root: Path, name: str, source: str) -> Path:
    """The absolute path of an image named in a list file, which must exist. A name the file
    system cannot even look up (a NUL character, a component longer than the system allows)
    is reported like a missing file, naming the list file."""
    try:
        path = (root / name).resolve()
        exists = path.is_file()
    except (OSError, ValueError) as exc:
        raise InputError(f"{root}: image listed in {source} cannot be opened: {name!r} ({exc})"
                         ) from None
    if not exists:
        raise InputError(f"{root}: image listed in {source} does not exist: {path}")
    return path


def load_sequence(folder: PathLike, max_difference: float = 0.02) -> TumSequence:
    """Load the frame list of a TUM-layout folder (images are read later, on demand).

    Pairs come from ``associations.txt`` when it exists, else from associating ``rgb.txt`` and
    ``depth.txt`` with :func:`associate` (``max_difference`` in seconds). ``groundtruth.txt`` is
    read when present. Raises :class:`InputError` when the folder is missing, not a folder or
    empty, when neither ``associations.txt`` nor both ``rgb.txt`` and ``depth.txt`` exist, when
    no pair is found, or when a listed image file does not exist.
    """
    root = Path(folder)
    if not root.exists():
        raise InputError(f"dataset folder not found: {root}")
    if not root.is_dir():
        raise InputError(f"dataset path is not a folder: {root}")
    if not any(root.iterdir()):
        raise InputError(f"dataset folder is empty: {root}")

    assoc_file = root / "associations.txt"
    if assoc_file.is_file():
        source = "associations.txt"
        rows = _read_associations(assoc_file)
        rgb_stamps = [r[0] for r in rows]
        rgb_names = [r[1] for r in rows]
        depth_stamps = [r[2] for r in rows]
        depth_names = [r[3] for r in rows]
        if not rows:
            raise InputError(f"{assoc_file}: no colour/depth pairs listed")
    else:
        source = "rgb.txt+depth.txt"
        for name in ("rgb.txt", "depth.txt"):
            if not (root / name).is_file():
                raise InputError(
                    f"{root}: no {name} (a TUM folder needs rgb.txt and depth.txt, "
                    "or associations.txt)"
                )
        rgb_list = read_file_list(root / "rgb.txt")
        depth_list = read_file_list(root / "depth.txt")
        pairs = associate([e[0] for e in rgb_list], [e[0] for e in depth_list], max_difference)
        if not pairs:
            raise InputError(
                f"{root}: no colour/depth pairs within {max_difference} s between rgb.txt "
                f"({len(rgb_list)} entries) and depth.txt ({len(depth_list)} entries)"
            )
        rgb_stamps = [rgb_list[i][0] for i, _ in pairs]
        rgb_names = [rgb_list[i][1][0] for i, _ in pairs]
        depth_stamps = [depth_list[j][0] for _, j in pairs]
        depth_names = [depth_list[j][1][0] for _, j in pairs]

    rgb_paths = [_listed_image(root, n, source) for n in rgb_names]
    depth_paths = [_listed_image(root, n, source) for n in depth_names]

    gt_file = root / "groundtruth.txt"
    groundtruth = read_trajectory(gt_file) if gt_file.is_file() else None

    return TumSequence(
        root=root.resolve(),
        rgb_stamps=np.array(rgb_stamps, dtype=np.float64),
        rgb_paths=rgb_paths,
        depth_stamps=np.array(depth_stamps, dtype=np.float64),
        depth_paths=depth_paths,
        groundtruth=groundtruth,
        camera_preset=preset_for_folder(root),
        association_source=source,
    )
