"""Ctrl-C during a run: stop where everything on disk is whole, and say how to continue.

Python turns Ctrl-C into a KeyboardInterrupt wherever the main thread happens to be. In
a run that is often inside XLA's compiler, whose garbage-collection callback swallows the
exception ("Exception ignored in: _xla_gc_callback"), so the key seems not to work; or
inside an orbax save, which it leaves half written behind a raw traceback.

`SafeStop` replaces that for the length of a run. The first Ctrl-C only asks the run to
stop: the driver stops at its next safe point (after the base policy's evaluation, after
each interval's evaluation and checkpoint) by raising `RunInterrupted`. The second
Ctrl-C stops at once, unless a file is being written (`SafeStop.writing`); then as soon
as it is whole. Either way the folder is what the last safe point left: `--resume`
continues it (stopping at once loses the interval in progress, compiling included).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Callable, Iterator

# The exit status of a process stopped by Ctrl-C (128 + SIGINT), as shells report it.
EXIT_STATUS = 128 + signal.SIGINT


class RunInterrupted(KeyboardInterrupt):
    """Raised at a safe point after Ctrl-C: every file of the run folder is whole.

    env_steps: the env steps per agent the folder holds (0 before the first checkpoint; None
    where the run had not looked at its folder yet: whatever that held).
    """

    def __init__(self, env_steps: int | None):
        super().__init__(env_steps)
        self.env_steps = env_steps


def _say(text: str) -> None:
    """A line on stderr that starts on its own line (a progress bar may be drawn there)."""
    sys.stderr.write("\n" + text + "\n")
    sys.stderr.flush()


class SafeStop:
    """SIGINT handling for one run (a context manager; see the module docstring).

    stopped_text: called when the process stops at once, for the line that says what the
    folder holds and how to continue. Outside the main thread (where Python allows no
    signal handler) it installs nothing and never stops the run.
    """

    def __init__(self, stopped_text: Callable[[], str]):
        self.stopped_text = stopped_text
        self.requested = False
        self._writing = 0
        self._exit_when_written = False
        self._previous = None

    def __enter__(self) -> SafeStop:
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._on_sigint)
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None

    def _on_sigint(self, signum, frame) -> None:
        if not self.requested:
            self.requested = True
            _say(
                "Ctrl-C: the run stops after the current evaluation and its checkpoint (the first interval "
                "also compiles its programs: minutes on a CPU); press Ctrl-C again to stop at once"
            )
        elif self._writing:
            self._exit_when_written = True
        else:
            self._exit_now()

    def _exit_now(self) -> None:
        """End the process here: no exception, since one raised inside XLA's callbacks is swallowed."""
        _say(self.stopped_text())
        sys.stdout.flush()
        os._exit(EXIT_STATUS)

    @contextlib.contextmanager
    def writing(self) -> Iterator[None]:
        """A stretch that writes the run folder: a second Ctrl-C waits for its end."""
        self._writing += 1
        try:
            yield
        finally:
            self._writing -= 1
            if not self._writing and self._exit_when_written:
                self._exit_now()

    def check(self, env_steps: int | None) -> None:
        """A safe point, where the folder holds `env_steps` per agent: stop here if asked to."""
        if self.requested:
            raise RunInterrupted(env_steps)


class NeverStops(SafeStop):
    """The driver's default: no signal handler; Ctrl-C is Python's KeyboardInterrupt."""

    def __init__(self):
        super().__init__(lambda: "")

    def __enter__(self) -> NeverStops:
        return self
