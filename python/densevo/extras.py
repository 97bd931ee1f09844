"""Optional dependencies ("extras" of the package): imported only when a feature needs them.

``pip install "densevo[viz]"`` adds rerun (the viewer of ``densevo run --rerun``),
``pip install "densevo[recon]"`` adds Open3D (``densevo run --mesh/--cloud``, ``densevo fuse``).
Nothing in the tracking path imports them, so a run without these flags does not load them.
"""

from __future__ import annotations

import importlib
from types import ModuleType

from .errors import DensevoError

__all__ = ["MissingExtraError", "require"]

#: extra name -> (module imported, what it provides)
EXTRAS = {
    "viz": ("rerun", "rerun-sdk"),
    "recon": ("open3d", "open3d"),
}


class MissingExtraError(DensevoError, ImportError):
    """A feature needs an optional dependency that is not installed (one-line CLI error)."""


def require(extra: str, feature: str) -> ModuleType:
    """The module of ``extra`` (see :data:`EXTRAS`), or :class:`MissingExtraError` saying which
    extra ``feature`` (e.g. ``"--rerun"``) needs."""
    module, package = EXTRAS[extra]
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise MissingExtraError(
            f"{feature} needs the optional extra [{extra}] ({package}): "
            f"pip install \"densevo[{extra}]\" ({exc})"
        ) from None
