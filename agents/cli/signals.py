"""SIGINT and SIGTERM during a ``skyrelay`` command: :class:`StopSignals` turns them into
:class:`Interrupted` (or only records them, while a run must not be cut short), so that a command
exits 130 / 143 with what it wrote in a consistent state.

Signals are counted where they arrive: CPython runs a Python handler only between bytecodes of the
main thread, so two signals that come while it is inside native code (a MILP solve) reach the
handler as one call. The C-level handler also writes one byte per signal to the wakeup fd
(``signal.set_wakeup_fd``); :class:`StopSignals` installs a pipe there and counts those bytes, so
a second signal is seen as a second signal however long the first waited."""

from __future__ import annotations

import os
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
    :attr:`count` is the number of signals that arrived (see the module docstring), :attr:`second`
    whether it is two or more.
    """

    def __init__(self) -> None:
        self.signum: int | None = None
        self.count = 0
        self.mode: Literal["raise", "soft", "hold"] = "raise"
        self._old: dict[int, Any] = {}
        self._pipe: tuple[int, int] | None = None
        self._old_wakeup: int | None = None

    def _arrived(self) -> int:
        """How many SIGINT / SIGTERM arrived since the last call (at least 1 when called from the
        handler without a wakeup pipe)."""
        if self._pipe is None:
            return 1
        n = 0
        while True:
            try:
                data = os.read(self._pipe[0], 512)
            except (BlockingIOError, InterruptedError):
                break
            if not data:
                break
            n += sum(1 for b in data if b in (signal.SIGINT, signal.SIGTERM))
        return n

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        first = self.signum is None
        if first:
            self.signum = signum
        before = self.count
        self.count += self._arrived()
        if self.count == before:  # its byte was read by an earlier call: already counted
            return
        if self.mode == "raise" or (self.mode == "soft" and self.count >= 2):
            raise Interrupted(signum)
        if first and self.mode == "soft":
            print(f"\nskyrelay: {signal.Signals(signum).name}: stopping before the next solve and keeping the best "
                  "plan so far (once more to stop at once without writing)", file=sys.stderr)

    @property
    def second(self) -> bool:
        """Whether a second signal arrived (the run must then write nothing)."""
        return self.count >= 2

    def check_second(self) -> None:
        """Raise :class:`Interrupted` when a second signal arrived (for ``RunFolder.commit``'s
        ``before_rename``: nothing is put in place after a second signal)."""
        if self.count >= 2:
            raise Interrupted(self.signum if self.signum is not None else int(signal.SIGINT))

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
        if self._old:
            r, w = os.pipe()
            os.set_blocking(r, False)
            os.set_blocking(w, False)
            try:
                self._old_wakeup = signal.set_wakeup_fd(w, warn_on_full_buffer=False)
                self._pipe = (r, w)
            except ValueError:
                os.close(r)
                os.close(w)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pipe is not None:
            signal.set_wakeup_fd(self._old_wakeup if self._old_wakeup is not None else -1)
            for fd in self._pipe:
                os.close(fd)
            self._pipe, self._old_wakeup = None, None
        for sig, old in self._old.items():
            signal.signal(sig, old)
        self._old = {}
