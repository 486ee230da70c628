"""Which executor a multicam process spins, and how: :func:`make_executor`, :func:`spin_until`.

The executor is rclpy's ``EventsExecutor`` (docs/performance.md: it cuts the graph's CPU per
frame several-fold against ``SingleThreadedExecutor``), or the latter with
``MULTICAM_EXECUTOR=single``. In the pinned rclpy 7.1.6 the EventsExecutor's ``spin()`` and
``spin_until_future_complete()`` without a timeout never run a callback: they busy-wait in
C++ and ignore SIGINT. So every node spins with :func:`spin_until`, ``spin_once`` calls with
a finite timeout.
"""

from __future__ import annotations

import os
from collections.abc import Callable

import rclpy
from rclpy.executors import Executor, SingleThreadedExecutor
from rclpy.experimental import EventsExecutor

from multicam_common.errors import ParameterError

EXECUTORS = ("events", "single")
SPIN_PERIOD_S = 0.05  # spin_once's wait when nothing happens: how soon a signal is seen


def make_executor() -> Executor:
    """The executor ``MULTICAM_EXECUTOR`` names (``events``, the default, or ``single``)."""
    name = os.environ.get("MULTICAM_EXECUTOR", "events")
    if name not in EXECUTORS:
        raise ParameterError(f"MULTICAM_EXECUTOR={name!r} must be one of {EXECUTORS}")
    return EventsExecutor() if name == "events" else SingleThreadedExecutor()


def spin_until(executor: Executor, done: Callable[[], bool] = lambda: False) -> None:
    """Run callbacks until ``done()`` or the context shuts down."""
    while rclpy.ok() and not done():
        executor.spin_once(timeout_sec=SPIN_PERIOD_S)
