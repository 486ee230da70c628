"""Two test workers on two cores (``make test`` runs ``pytest -n 2``, pytest-xdist).

Most tests wait on DDS, processes and discovery more than they compute, so two of them at
once fill the cores a single one leaves idle. What must not share the machine:

- A ``realtime`` test (a realtime graph with timing assertions: missed ticks, stalls,
  "obeyed within a second") runs with no ``graph`` or ``training`` test beside it; a
  ``unit`` or ``repo`` test (one process), or a ``training`` one marked ``one_core`` (one
  worker process, one thread), may run beside it, the "one core kept busy" a realtime run
  must tolerate. :func:`cores` is the machine's share a test takes: a
  writer-preferring readers-writer lock on two files, exclusive for ``realtime``, shared
  for ``graph`` and ``training``, none for the rest (a waiting exclusive test lets no new
  shared one in).
- The tests of a module that share a module-scoped fixture (a graph run several tests read)
  go to one worker, which runs that fixture once (:func:`group_of`).

:func:`schedule` orders the collection so that the scheduler hands one worker the
realtime tests and the other the unit and repo tests first, and the two overlap; the
groups of module-sharing tests come next and the single tests last, which even out the
two workers' ends. xdist hands out the units of work in that order (test/conftest.py turns
off its default re-sorting by size, which handed out the light group first and the
realtime group only after a module group: the two overlapped 53 s of the realtime 148 s).
Without ``-n`` nothing changes: no lock, the collection's own order.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

REALTIME, LIGHT, ONE_CORE = "realtime", "light", "one_core"
SHARED_KINDS = ("graph", "training")  # several processes: both cores
LIGHT_KINDS = ("unit", "repo")  # one process: at most one core


def is_light(item: pytest.Item) -> bool:
    """At most one core busy: a unit or repo test, or one marked ``one_core``."""
    markers = (*LIGHT_KINDS, ONE_CORE)
    return any(item.get_closest_marker(marker) for marker in markers)


def under_workers() -> bool:
    """This process is a pytest-xdist worker."""
    return "PYTEST_XDIST_WORKER" in os.environ


def shares_a_module_fixture(item: pytest.Item) -> bool:
    """The test uses a module-scoped fixture (pytest keeps the resolved fixtures on the
    item's ``_fixtureinfo``; no public accessor says a fixture's scope)."""
    definitions = item._fixtureinfo.name2fixturedefs.values()  # noqa: SLF001
    return any(defs and defs[-1].scope == "module" for defs in definitions)


def group_of(item: pytest.Item) -> str | None:
    """The xdist group of a test: every realtime test in one, the light ones (unit, repo,
    ``one_core``) in another, a module sharing a module fixture in its own; None: any
    worker."""
    if item.get_closest_marker(REALTIME):
        return REALTIME
    if is_light(item):
        return LIGHT
    if shares_a_module_fixture(item):
        return Path(item.path).stem
    return None


def schedule(items: list[pytest.Item]) -> None:
    """Group the tests (:func:`group_of`) and order them: the realtime group first, then
    the light one, then the modules that share a fixture (a group each, the longest units
    of work), then the single tests, so that the run does not end on one worker's long
    group while the other has nothing left (a stable sort: each module's tests stay
    together)."""
    order = {REALTIME: 0, LIGHT: 1}
    groups = {item.nodeid: group_of(item) for item in items}
    for item in items:
        if groups[item.nodeid] is not None:
            item.add_marker(pytest.mark.xdist_group(groups[item.nodeid]))
    items.sort(key=lambda item: order.get(groups[item.nodeid], 2 if groups[item.nodeid] else 3))


@contextmanager
def cores(item: pytest.Item) -> Iterator[None]:
    """Hold the machine's share ``item`` needs while it runs (module docstring)."""
    exclusive = item.get_closest_marker(REALTIME) is not None
    shared = not is_light(item) and any(item.get_closest_marker(k) for k in SHARED_KINDS)
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID")
    if run is None or not (exclusive or shared):
        yield
        return
    base = Path(tempfile.gettempdir()) / f"multicam-tests-{run}"
    with base.with_suffix(".gate").open("a") as gate, base.with_suffix(".lock").open("a") as lock:
        fcntl.flock(gate, fcntl.LOCK_EX)  # while an exclusive test waits, no one gets in
        try:
            fcntl.flock(lock, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        finally:
            fcntl.flock(gate, fcntl.LOCK_UN)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)
