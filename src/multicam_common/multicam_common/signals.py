"""Process-level signal handling shared by the long-running commands (no rclpy import)."""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM raises KeyboardInterrupt, so it unwinds like Ctrl-C.

    Commands that own child processes or open files (``multicam run``, ``compare``,
    ``train``) then shut their children down and close what they write. Outside the main
    thread signal handlers cannot be set, and the block runs unchanged.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def interrupt(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def stop_requested() -> Iterator[threading.Event]:
    """Within the block, SIGINT and SIGTERM set the yielded event instead of interrupting.

    A ROS node process spins until the event is set and then shuts down in order (its
    callbacks have stopped before its context goes), so no callback meets a context shut
    down under it. Outside the main thread the event is never set by a signal.
    """
    requested = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield requested
        return
    previous = {
        number: signal.signal(number, lambda signum, frame: requested.set())
        for number in (signal.SIGINT, signal.SIGTERM)
    }
    try:
        yield requested
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
