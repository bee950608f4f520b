"""Worker processes that die with their parent, and SIGTERM handled as Ctrl-C.

A process pool's workers hold the caller's pipes (its stdout and stderr),
so a worker that outlives a killed parent keeps a caller that reads to the
end waiting for good. Every pool of the project is made by
:func:`worker_pool`: each worker watches its parent and exits when the
parent is gone (killed with SIGKILL, which no handler sees), and ignores
Ctrl-C (the parent decides what an interrupt stops).

:func:`terminate_as_interrupt` makes SIGTERM do what Ctrl-C does: raise
:class:`KeyboardInterrupt` in the main thread, so every ``finally`` and
context manager runs (locks released, staging folders removed), as a
service manager or ``timeout`` expects of a command.
"""

from __future__ import annotations

import os
import signal
import threading
from concurrent.futures import ProcessPoolExecutor

__all__ = [
    "PARENT_POLL_SECONDS",
    "Terminated",
    "exit_with_parent",
    "terminate_as_interrupt",
    "worker_pool",
]

#: How often a worker looks for its parent (s).
PARENT_POLL_SECONDS = 0.5


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised as an interrupt (:func:`terminate_as_interrupt`)."""


def exit_with_parent(parent: int | None = None) -> None:
    """End this process (``os._exit(1)``) as soon as ``parent`` (default: the
    current parent) is gone: a daemon thread polls every
    :data:`PARENT_POLL_SECONDS`."""
    parent = os.getppid() if parent is None else parent

    def watch() -> None:
        # os.getppid() changes when the parent dies (the worker is re-parented)
        while os.getppid() == parent:
            threading.Event().wait(PARENT_POLL_SECONDS)
        os._exit(1)

    threading.Thread(target=watch, name="wmr-parent-watch", daemon=True).start()


def _worker_start(parent: int, initializer, initargs) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    exit_with_parent(parent)
    if initializer is not None:
        initializer(*initargs)


def worker_pool(
    max_workers: int, *, mp_context=None, initializer=None, initargs=()
) -> ProcessPoolExecutor:
    """A ``ProcessPoolExecutor`` whose workers exit when this process dies
    (module doc); ``initializer(*initargs)`` runs in each worker after that."""
    return ProcessPoolExecutor(
        max_workers=max_workers,
        mp_context=mp_context,
        initializer=_worker_start,
        initargs=(os.getpid(), initializer, tuple(initargs)),
    )


def _terminated(signum, frame) -> None:
    raise Terminated(f"signal {signal.Signals(signum).name}")


def terminate_as_interrupt() -> None:
    """SIGTERM raises :class:`Terminated` (a :class:`KeyboardInterrupt`) in
    the main thread from now on (module doc); a no-op outside the main
    thread."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminated)
