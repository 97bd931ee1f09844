"""``camera.txt`` of a sequence folder, and the choice of a run's camera.

The file holds one line ``fx fy cx cy width height``, optionally followed by the five distortion
coefficients ``k1 k2 p1 p2 k3``; ``#`` starts a comment line. ``densevo synth`` writes it
(:func:`write_camera_file`); ``densevo run`` reads it (:func:`resolve_camera`).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any, List, Optional, Sequence, Tuple

from ..errors import InputError
from ._text import PathLike
from .camera_presets import CAMERA_PRESETS, CameraSpec, parse_camera
from .tum import TumSequence

__all__ = [
    "CAMERA_FILE",
    "camera_list",
    "read_camera_file",
    "resolve_camera",
    "scale_camera",
    "write_camera_file",
]

#: Name of the camera file in a sequence folder.
CAMERA_FILE = "camera.txt"


def read_camera_file(path: PathLike) -> CameraSpec:
    """``camera.txt``: one line ``fx fy cx cy width height`` (as written by ``densevo synth``),
    optionally followed by the five distortion coefficients ``k1 k2 p1 p2 k3``; ``#`` comments."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read camera file {path}: {exc}") from None
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{path}:{number}"
        tokens = line.replace(",", " ").split()
        if len(tokens) not in (6, 11):
            raise InputError(
                f"{where}: expected 'fx fy cx cy width height [k1 k2 p1 p2 k3]', "
                f"got {len(tokens)} fields"
            )
        try:
            values = [float(t) for t in tokens]
        except ValueError:
            raise InputError(f"{where}: camera values must be numbers, got {line!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise InputError(f"{where}: camera values must be finite")
        w, h = values[4], values[5]
        if w != int(w) or h != int(h):
            raise InputError(f"{where}: width and height must be integers, got {w:g} {h:g}")
        distortion = tuple(values[6:]) if len(values) == 11 else None
        try:
            return CameraSpec(values[0], values[1], values[2], values[3], int(w), int(h),
                              distortion)
        except InputError as exc:
            raise InputError(f"{where}: {exc}") from None
    raise InputError(f"{path}: no camera line 'fx fy cx cy width height'")


def write_camera_file(
    path: PathLike, camera: CameraSpec, comments: Sequence[str] = ()
) -> Path:
    """Write ``camera`` as :func:`read_camera_file` reads it: ``#`` comment lines, then
    ``fx fy cx cy width height`` with six decimals (and the distortion coefficients, when there
    are any, in ``repr`` precision). Returns the path."""
    if not isinstance(camera, CameraSpec):
        raise InputError(f"camera must be a densevo.io.CameraSpec, got {type(camera).__name__}")
    path = Path(path)
    header = "fx fy cx cy width height" + (" k1 k2 p1 p2 k3" if camera.distortion else "")
    line = (f"{camera.fx:.6f} {camera.fy:.6f} {camera.cx:.6f} {camera.cy:.6f} "
            f"{camera.width} {camera.height}")
    if camera.distortion is not None:
        line += "".join(f" {float(k)!r}" for k in camera.distortion)
    with open(path, "w", encoding="ascii") as f:
        for comment in comments:
            f.write(f"# {comment}\n")
        f.write(f"# {header}\n")
        f.write(line + "\n")
    return path


def scale_camera(spec: CameraSpec, width: int, height: int) -> CameraSpec:
    """The camera of an image resized from ``spec``'s size to ``width x height``: focal lengths
    scale, and so does the principal point measured from the image corner (pixel centres at
    integer coordinates, hence the half-pixel shifts). Distortion acts on normalised
    coordinates and is unchanged."""
    sx, sy = width / spec.width, height / spec.height
    return CameraSpec(
        spec.fx * sx, spec.fy * sy, (spec.cx + 0.5) * sx - 0.5, (spec.cy + 0.5) * sy - 0.5,
        width, height, spec.distortion,
    )


def resolve_camera(
    sequence: TumSequence, camera_arg: Optional[str], image_size: Tuple[int, int]
) -> Tuple[CameraSpec, str, Optional[str]]:
    """The camera of a run: ``camera_arg`` (``--camera``: a preset name or numbers, see
    :func:`densevo.io.parse_camera`), else ``camera.txt`` in the folder, else the preset of
    the folder name. Returns ``(spec, description, warning or None)``.

    Numbers given with ``--camera`` are taken for the image size as it is; a preset (named or
    implied) is scaled to images of another size with the same aspect ratio; ``camera.txt`` must
    match the images.
    """
    width, height = image_size
    camera_file = sequence.root / CAMERA_FILE
    if camera_arg is not None:
        spec = parse_camera(camera_arg)
        preset = camera_arg.strip().lower()
        if preset not in CAMERA_PRESETS:
            spec = CameraSpec(spec.fx, spec.fy, spec.cx, spec.cy, width, height, spec.distortion)
            return spec, f"--camera {camera_arg}", None
        source = f"preset {preset} (--camera)"
    elif camera_file.is_file():
        spec = read_camera_file(camera_file)
        if (spec.width, spec.height) != (width, height):
            raise InputError(
                f"{camera_file} is for {spec.width}x{spec.height} images, but "
                f"{sequence.rgb_paths[0]} is {width}x{height}"
            )
        return spec, str(camera_file), None
    else:
        preset = sequence.camera_preset
        spec = CAMERA_PRESETS[preset]
        source = f"preset {preset} (from the folder name)"
    if (spec.width, spec.height) == (width, height):
        return spec, source, None
    if spec.width * height != spec.height * width:
        raise InputError(
            f"images are {width}x{height} but camera {source} is for "
            f"{spec.width}x{spec.height} (another aspect ratio); give --camera fx,fy,cx,cy"
        )
    warning = (
        f"images are {width}x{height}: camera {source} scaled from {spec.width}x{spec.height}"
    )
    return scale_camera(spec, width, height), source + f" scaled to {width}x{height}", warning


def camera_list(spec: CameraSpec) -> List[Any]:
    """``[fx, fy, cx, cy, width, height, distortion or None]`` (JSON-ready)."""
    return [spec.fx, spec.fy, spec.cx, spec.cy, spec.width, spec.height,
            None if spec.distortion is None else list(spec.distortion)]
