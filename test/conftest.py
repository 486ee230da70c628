"""Shared test set-up: DDS stays on this host, each graph test on a domain of its own."""

from __future__ import annotations

import itertools
import os
import signal

import pytest

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))
os.environ.setdefault("MPLBACKEND", "Agg")

# The Ctrl-C tests send SIGINT to the processes they start. A shell that starts the test
# run in the background (``make test &`` in a script) makes SIGINT ignored, children
# inherit that, and Python then never raises KeyboardInterrupt. A handler here (not
# SIG_IGN) is reset to the default in every child at exec, so they see Ctrl-C again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# Domain ids 100-229 for graph tests; the start is spread by pid so that two test runs on
# one machine rarely meet.
_DOMAIN_IDS = itertools.cycle(range(100, 230))
for _ in range(os.getpid() % 130):
    next(_DOMAIN_IDS)


@pytest.fixture
def ros_domain_id() -> int:
    """A fresh ROS_DOMAIN_ID for processes a test starts (pass it in their env)."""
    return next(_DOMAIN_IDS)
