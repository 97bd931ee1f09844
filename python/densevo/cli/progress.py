"""Progress on stderr, drawn by tqdm.

tqdm (a small, dependency-free, widely kept library) draws the bar only when the stream is a
terminal; when stderr is a file or a pipe, or the command prints JSON, nothing is drawn, so logs
get only the final summary line. Messages go above the bar with ``tqdm.write``.
"""

from __future__ import annotations

import sys
import time
from typing import Optional, TextIO

from tqdm import tqdm

_REDRAW_SECONDS = 0.1


class Progress:
    """``Progress(total, label)``; call :meth:`update` as work is done, :meth:`note` for a message
    line, and :meth:`close` with the final line."""

    def __init__(
        self,
        total: int,
        label: str,
        stream: Optional[TextIO] = None,
        interactive: Optional[bool] = None,
        unit: str = "frames",
    ) -> None:
        self.total = max(0, int(total))
        self.label = label
        self.unit = unit
        self.stream = sys.stderr if stream is None else stream
        if interactive is None:
            isatty = getattr(self.stream, "isatty", None)
            interactive = bool(isatty and isatty())
        self.interactive = interactive
        self.done = 0
        self._start = time.perf_counter()
        self._bar: Optional[tqdm] = None
        if interactive:
            self._bar = tqdm(total=self.total, desc=label, unit=f" {unit}", file=self.stream,
                             mininterval=_REDRAW_SECONDS, leave=False, dynamic_ncols=True)

    @property
    def rate(self) -> float:
        """Items per second since the bar was created."""
        elapsed = time.perf_counter() - self._start
        return self.done / elapsed if elapsed > 0 else 0.0

    def update(self, done: int, extra: str = "", force: bool = False) -> None:
        """Set the number of items done; the bar redraws at most ten times a second."""
        step = int(done) - self.done
        self.done = int(done)
        if self._bar is None:
            return
        try:
            if extra:
                self._bar.set_postfix_str(extra, refresh=False)
            self._bar.update(step)
            if force:
                self._bar.refresh()
        except (OSError, ValueError):
            pass  # a closed or broken stderr must not stop the computation

    def note(self, text: str) -> None:
        """Print a whole line (e.g. a warning) without garbling the bar."""
        if self._bar is not None:
            try:
                self._bar.write(text, file=self.stream)
            except (OSError, ValueError):
                pass
        else:
            self._write(text + "\n")

    def close(self, final_line: Optional[str] = None) -> None:
        """Remove the bar and print ``final_line`` (also when not interactive)."""
        if self._bar is not None:
            try:
                self._bar.close()
            except (OSError, ValueError):
                pass
            self._bar = None
        if final_line:
            self._write(final_line + "\n")

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):
            # A closed or broken stderr must not stop the computation.
            pass
