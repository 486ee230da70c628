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
