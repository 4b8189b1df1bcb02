"""Start child processes that can never print a ``KeyboardInterrupt`` traceback.

A terminal's Ctrl-C reaches every process of the foreground group. A worker that ignores
SIGINT from its initializer still has a window — the interpreter's start-up and the imports
of the spawn bootstrap — in which Python's default handler turns the signal into a traceback.
:func:`children_ignore_sigint` closes it: while it is active SIGINT is blocked and ignored in
this (main) thread, so processes spawned inside it start with SIGINT ignored (``exec`` keeps
an ignored signal, and Python then installs no handler of its own), and a Ctrl-C pressed
meanwhile stays pending and reaches this process when the block ends.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator

__all__ = ["children_ignore_sigint", "unblock_sigint"]

_MASKABLE = hasattr(signal, "pthread_sigmask")


@contextlib.contextmanager
def children_ignore_sigint() -> Iterator[None]:
    """Within the block, child processes are started with SIGINT ignored; a Ctrl-C in the
    meantime is delivered to this process at the end of the block (outside the main thread
    signals cannot be changed and the block runs unchanged)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _MASKABLE:
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, signal.SIG_DFL if previous is None else previous)
        if _MASKABLE:  # a pending Ctrl-C is delivered now, to the restored handler
            signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})


def unblock_sigint() -> None:
    """In a child started by :func:`children_ignore_sigint`: unblock SIGINT (it stays
    ignored), so the process's own children do not inherit a blocked signal."""
    if _MASKABLE:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGINT})
