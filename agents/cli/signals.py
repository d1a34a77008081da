"""SIGINT and SIGTERM during a ``skyrelay`` command: :class:`StopSignals` turns them into
:class:`Interrupted` (or only records them, while a run must not be cut short), so that a command
exits 130 / 143 with what it wrote in a consistent state."""

from __future__ import annotations

import signal
import sys
from contextlib import contextmanager
from types import FrameType
from typing import Any, Iterator, Literal

__all__ = ["Interrupted", "StopSignals"]


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived; :attr:`signum` says which."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class StopSignals:
    """SIGINT and SIGTERM handlers for one command run (a context manager; the previous handlers
    come back on exit, and a signal the process ignores stays ignored).

    ``mode``: ``"raise"`` (the default): a signal raises :class:`Interrupted`; ``"soft"``: the
    first signal is only recorded (the planner's ``should_stop`` polls :attr:`signum`), a second
    one raises; ``"hold"``: signals are only recorded (while files are renamed into place).
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.mode: Literal["raise", "soft", "hold"] = "raise"
        self._old: dict[int, Any] = {}

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        if self.mode == "raise" or (self.mode == "soft" and not first):
            raise Interrupted(signum)
        if first and self.mode == "soft":
            print(f"\nskyrelay: {signal.Signals(signum).name}: stopping before the next solve and keeping the best "
                  "plan so far (once more to stop at once without writing)", file=sys.stderr)

    @property
    def exit_code(self) -> int:
        """128 + the signal's number (130 for SIGINT, 143 for SIGTERM); 130 if none was recorded."""
        return 128 + (self.signum if self.signum is not None else int(signal.SIGINT))

    @contextmanager
    def in_mode(self, mode: Literal["raise", "soft", "hold"]) -> Iterator[None]:
        old, self.mode = self.mode, mode
        try:
            yield
        finally:
            self.mode = old

    def __enter__(self) -> "StopSignals":
        for sig in (signal.SIGINT, signal.SIGTERM):
            try:
                old = signal.getsignal(sig)
                if old is not signal.SIG_IGN:
                    self._old[sig] = signal.signal(sig, self._handle)
            except ValueError:  # not the main thread: leave signals alone
                pass
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}
