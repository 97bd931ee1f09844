"""A mixin for objects that hold a resource released by ``close()``."""

from __future__ import annotations

from typing import TypeVar

_T = TypeVar("_T", bound="Closing")


class Closing:
    """Context manager and finaliser around the subclass's ``close()``.

    ``with obj:`` closes it on leaving the block, and garbage collection closes it too if the
    caller forgot to, so that a descriptor, thread or child process is always released. ``close``
    must be idempotent; an exception it raises while the object is collected is swallowed
    (``__del__`` may run during interpreter shutdown, when there is nobody to report it to).
    """

    def close(self) -> None:  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def __enter__(self: _T) -> _T:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
