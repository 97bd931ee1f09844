"""Config files: TOML (or JSON) mappings of option names to values (``densevo run --config``).

Keys are :class:`densevo.OdometryOptions` fields (``mode``, ``use_prior``,
``prior_information``, ``keyframe_*``, ``depth_scale``, ``min_depth``, ``max_depth``) and
:class:`densevo.AlignOptions` fields (``levels``, ``weight``, ``solver``, ...), either at the top
level or in ``[odometry]`` / ``[align]`` tables::

    mode = "keyframe"
    use_prior = true
    prior_information = [1e8, 1e8, 1e8, 1e8, 1e8, 1e8]

    [align]
    levels = 5
    weight = "huber"
    weight_param = 0.05

TOML needs Python 3.11 (``tomllib``) or the ``tomli`` package; files ending in ``.json`` are read
as JSON on any version. :func:`densevo.options.build_options` turns the mapping into options
(keys in any order).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Dict

from ..errors import InputError

__all__ = ["read_config"]


def _toml_loads(text: str, path: Path) -> Dict[str, Any]:
    try:
        import tomllib as toml  # Python >= 3.11
    except ImportError:  # pragma: no cover - depends on the Python version
        try:
            import tomli as toml  # type: ignore[no-redef]
        except ImportError:
            raise InputError(
                f"config {path}: reading TOML needs Python 3.11 or the 'tomli' package; "
                "write the config as JSON (a .json file) instead"
            ) from None
    try:
        return toml.loads(text)
    except toml.TOMLDecodeError as exc:
        raise InputError(f"config {path}: invalid TOML: {exc}") from None
    except RecursionError:
        raise InputError(f"config {path}: invalid TOML: arrays or tables nested too deeply"
                         ) from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts
        raise InputError(f"config {path}: invalid TOML: {exc}") from None


def read_config(path: Any) -> Dict[str, Any]:
    """The mapping stored in a TOML or JSON config file; errors name the file."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"config file not found: {p}")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError(f"config {p}: not a UTF-8 text file") from None
    except OSError as exc:
        raise InputError(f"cannot read config {p}: {exc.strerror or exc}") from None
    if p.suffix.lower() == ".json":
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise InputError(f"config {p}: invalid JSON: {exc}") from None
        except RecursionError:
            raise InputError(f"config {p}: invalid JSON: nested too deeply") from None
        except ValueError as exc:  # e.g. an integer of more digits than Python converts
            raise InputError(f"config {p}: invalid JSON: {exc}") from None
    else:
        data = _toml_loads(text, p)
    if not isinstance(data, dict):
        raise InputError(f"config {p}: expected a table of options, got {type(data).__name__}")
    return data
