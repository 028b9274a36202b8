"""How a command ends on a signal: SIGINT, SIGTERM and SIGHUP end it as Ctrl-C does.

Python raises KeyboardInterrupt on SIGINT, and every cleanup in fdi-bench already runs
on it: pools stopped, contestants ended, a results folder still under its temporary name
removed. SIGTERM and SIGHUP raise :class:`Stopped`, a KeyboardInterrupt, so that the same
cleanups run for them; the command then says so in one line and exits as a shell reports
a process ended by the signal (128 + its number: 130, 143, 129). A signal that comes
while the command is already ending is not raised again, so that its cleanup is not cut
halfway; one ignored when the command starts (``nohup``, a background job) stays ignored.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator

__all__ = ["SIGNALS", "Stopped", "ending_on_signals", "deferred", "exit_status", "describe"]

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Stopped(KeyboardInterrupt):
    """The command was asked to end by the signal ``signum``."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


def _interrupt(signum: int) -> KeyboardInterrupt:
    return KeyboardInterrupt() if signum == signal.SIGINT else Stopped(signum)


# A signal that came within a deferred() block, raised at its end.
_deferring = [0]
_pending: list[int] = []


@contextlib.contextmanager
def deferred() -> Iterator[None]:
    """Within the block, a signal that ends the command (within :func:`ending_on_signals`)
    is raised only at its end: a step that must not stop halfway (a lock taken and its
    holder recorded, a folder made and remembered for its removal) completes first."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signals are handled in the main thread only
        return
    _deferring[0] += 1
    try:
        yield
    finally:
        _deferring[0] -= 1
        if not _deferring[0] and _pending:
            raise _interrupt(_pending.pop())


def _signum(exc: KeyboardInterrupt) -> int:
    return exc.signum if isinstance(exc, Stopped) else signal.SIGINT


def exit_status(exc: KeyboardInterrupt) -> int:
    """The exit status of a command ended by ``exc``: 128 + the signal's number."""
    return 128 + _signum(exc)


def describe(exc: KeyboardInterrupt) -> str:
    """``interrupted``, with the signal's name unless it was Ctrl-C."""
    signum = _signum(exc)
    return (
        "interrupted"
        if signum == signal.SIGINT
        else f"interrupted ({signal.Signals(signum).name})"
    )


@contextlib.contextmanager
def ending_on_signals(*, then_exit: str | None = None) -> Iterator[None]:
    """Within the block, :data:`SIGNALS` raise KeyboardInterrupt (:class:`Stopped`) once.

    Afterwards the handlers are restored, or with ``then_exit`` (the process is the
    command, which only returns its status after the block; the value is the command's
    name) a signal ends the process at once with 128 + its number: nothing is left to
    clean up, and Python's own exit, interrupted, would print a traceback or go on
    waiting for its children. Outside the main thread (where Python runs no handler)
    nothing changes.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {s: signal.getsignal(s) for s in SIGNALS}
    raised = []

    def handler(signum, frame):
        if raised:  # already ending: let the cleanup finish
            return
        raised.append(signum)
        if _deferring[0]:
            _pending[:] = [signum]
            return
        raise _interrupt(signum)

    def exit_now(signum, frame):
        if not raised:  # the command has said nothing about a signal yet
            line = f"{then_exit}: {describe(Stopped(signum))}\n"
            with contextlib.suppress(OSError):
                os.write(2, line.encode())
        os._exit(128 + (raised[0] if raised else signum))

    for s in SIGNALS:
        if saved[s] is not signal.SIG_IGN:
            signal.signal(s, handler)
    try:
        yield
    finally:
        _pending.clear()
        for s in SIGNALS:
            if saved[s] is signal.SIG_IGN:
                continue
            if then_exit is not None:
                signal.signal(s, exit_now)
            elif saved[s] is not None:  # None: set outside Python; left as it is now
                signal.signal(s, saved[s])
