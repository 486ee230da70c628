"""Shared test set-up: DDS stays on this host, each graph test on a domain of its own.

Tests are sorted by what they need (test/README.md): ``test/unit`` (pure Python, no
processes, no DDS), ``test/graph`` (real ROS nodes over DDS, the CLI end to end),
``test/training`` (real torch training and checkpoints) and ``test/repo`` (the repository:
lint, Docker files, colcon layout, pip-only install). Each test is marked with its folder's
kind, so ``-m unit`` / ``-m graph`` / ``-m training`` / ``-m repo`` select the same sets
from anywhere. The code the tests share is the package ``test/helpers``.
"""

from __future__ import annotations

import os
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

from helpers import workers
from helpers.commands import graph_run
from helpers.domains import leased_domain

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("MPLBACKEND", "Agg")

# The Ctrl-C tests send SIGINT to the processes they start. A shell that starts the test
# run in the background (``make test &`` in a script) makes SIGINT ignored, children
# inherit that, and Python then never raises KeyboardInterrupt. A handler here (not
# SIG_IGN) is reset to the default in every child at exec, so they see Ctrl-C again.
if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
    signal.signal(signal.SIGINT, signal.default_int_handler)

# The test process's own nodes get a leased domain too, held until it exits.
_PROCESS_DOMAIN = leased_domain()
os.environ["ROS_DOMAIN_ID"] = str(_PROCESS_DOMAIN.__enter__())


def _use_the_graph_s_dds_profile() -> None:
    """The test process's own participants (the probes, in-process commands) take the
    graph's Fast DDS profile: DDS on loopback and shared memory, and participants that
    announce themselves 30 times 50 ms apart, so that a probe and a graph find each other
    within a second, not at the next 3 s announcement. Fast DDS reads the default profile
    file once, when the process makes its first participant: one is made here with the
    variable set, and the variable is removed again, so that no graph a test starts
    inherits it (the launcher gives each node its own)."""
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    from multicam_bringup.launcher import FASTDDS_PROFILE, PROFILE_VARIABLES

    if any(os.environ.get(name) for name in PROFILE_VARIABLES):
        return  # the tester's own profile
    profile = Path(tempfile.gettempdir()) / f"multicam_tests_{os.getpid()}.xml"
    profile.write_text(FASTDDS_PROFILE)
    os.environ.update(dict.fromkeys(PROFILE_VARIABLES, str(profile)))
    context = Context()
    try:
        rclpy.init(context=context)
        Node("test_process_profile", context=context).destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
        for name in PROFILE_VARIABLES:
            del os.environ[name]
        profile.unlink()


_use_the_graph_s_dds_profile()


KINDS = ("unit", "graph", "training", "repo")
TEST_ROOT = Path(__file__).resolve().parent


def pytest_configure(config: pytest.Config) -> None:
    """Under workers, xdist hands out the groups in the order :func:`helpers.workers.schedule`
    gives them (its default sorts them by size: the light group first, the realtime one
    later, so that the two overlapped less)."""
    if hasattr(config.option, "loadscopereorder"):
        config.option.loadscopereorder = False


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    """Mark every test with its folder's kind (one of :data:`KINDS`); under workers, group
    and order them (:func:`helpers.workers.schedule`)."""
    for item in items:
        kind = Path(item.path).resolve().relative_to(TEST_ROOT).parts[0]
        if kind not in KINDS:
            folders = ", ".join(f"test/{name}" for name in KINDS)
            raise pytest.UsageError(f"{item.path}: a test lives in one of {folders}")
        item.add_marker(getattr(pytest.mark, kind))
    if workers.under_workers():
        workers.schedule(items)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item: pytest.Item, nextitem: pytest.Item | None):
    """Each test holds the share of the machine it needs (:mod:`helpers.workers`)."""
    with workers.cores(item):
        return (yield)


@pytest.fixture
def ros_domain_id() -> Iterator[int]:
    """A fresh ROS_DOMAIN_ID for processes a test starts (pass it in their env)."""
    with leased_domain() as domain_id:
        yield domain_id


@pytest.fixture(scope="session")
def graph_run_120(tmp_path_factory: pytest.TempPathFactory):
    """A real 120-frame random run through the graph (``multicam run``): its out folder."""
    return graph_run(tmp_path_factory.mktemp("graph_run_120"), seed=1000, frames=120)
