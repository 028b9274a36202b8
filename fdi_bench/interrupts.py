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
import signal
import threading
from collections.abc import Iterator

__all__ = ["SIGNALS", "Stopped", "ending_on_signals", "exit_status", "describe"]

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class Stopped(KeyboardInterrupt):
    """The command was asked to end by the signal ``signum``."""

    def __init__(self, signum: int):
        super().__init__(signum)
        self.signum = signum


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
def ending_on_signals(*, then_ignore: bool = False) -> Iterator[None]:
    """Within the block, :data:`SIGNALS` raise KeyboardInterrupt (:class:`Stopped`) once.

    Afterwards the handlers are restored, or with ``then_ignore`` (the process is the
    command and only exits after the block) the signals are ignored: the results are
    written, and a signal then would only print a traceback from the interpreter's exit.
    Outside the main thread (where Python runs no handler) nothing changes.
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
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Stopped(signum)

    for s in SIGNALS:
        if saved[s] is not signal.SIG_IGN:
            signal.signal(s, handler)
    try:
        yield
    finally:
        for s in SIGNALS:
            if then_ignore:
                signal.signal(s, signal.SIG_IGN)
            elif saved[s] is not None:  # None: set outside Python; left as it is now
                signal.signal(s, saved[s])
