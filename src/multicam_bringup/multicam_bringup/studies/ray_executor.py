"""``--ray ADDRESS``: a study's tasks on Ray (docs/scaling.md).

:class:`RayExecutor` hands each :class:`~multicam_bringup.studies.executor.Task` to Ray as
one task that declares the CPUs it needs, and yields every outcome as it arrives (the
executor's one bar and failure policy). Ray is an optional extra
(``requirements-ray.txt``); nothing here imports it until ``--ray`` is given, so
``multicam run`` never does. :func:`executor_for` is the executor a command's ``--ray``
picks.

A task runs on whichever worker machine Ray picks. Everything it starts stays on that
machine: a graph run leases its ROS domain there (:func:`~multicam_bringup.launcher.
lease_domain_id`, a lock file per id on that machine) and keeps DDS on its localhost.
A task is never retried by Ray (``max_retries=0``): a failed or killed task is reported
with its log, and the next identical command runs it again, as without Ray.
"""

from __future__ import annotations

import contextlib
import os
import socket
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from multicam_bringup.errors import MulticamBringupError
from multicam_bringup.studies.executor import (
    Executor,
    LocalExecutor,
    Outcome,
    StudyBar,
    Task,
    failure_reason,
)

RAY_REQUIREMENT = "ray==2.61.0"
LOCAL = "local"
CANCEL_GRACE_S = 20.0  # after Ctrl-C, how long running tasks get to shut their graph down


class RayUnavailableError(MulticamBringupError, RuntimeError):
    """``--ray`` was given but the ``ray`` package is not installed (the message says what
    to install)."""


class RayConnectError(MulticamBringupError, RuntimeError):
    """Ray could not be started or reached at the given address (the message names it)."""


def add_ray_argument(parser) -> None:
    """``--ray ADDRESS`` (host:port, ``auto`` or ``local``) on a study command."""
    parser.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run the study's tasks on Ray: a cluster's host:port, auto (the cluster this "
        "machine belongs to), or local (a Ray instance on this machine for the command's "
        f"duration); needs {RAY_REQUIREMENT} (pip install -r requirements-ray.txt). "
        "Default: one after the other in this process",
    )


def loopback_only(address: str) -> bool:
    """``local`` or an address on 127.0.0.1 / localhost: a Ray of this machine only."""
    host = address.rpartition(":")[0] if ":" in address else address
    return address == LOCAL or host in ("127.0.0.1", "localhost")


def import_ray(address: str = LOCAL):
    """The ``ray`` module, set up for ``address``.

    No usage report is sent. For a loopback address Ray is told to stay on this machine
    (``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``: its node address is then 127.0.0.1, and its
    servers listen there only; docs/scaling.md).

    Raises:
        RayUnavailableError: it is not installed (the message names the requirement).
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if loopback_only(address):
        os.environ["RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"] = "0"
    try:
        import ray
    except ImportError:
        raise RayUnavailableError(
            f"--ray needs the ray package, which is not installed here: "
            f"pip install {RAY_REQUIREMENT} (or pip install -r requirements-ray.txt)"
        ) from None
    return ray


@contextlib.contextmanager
def ray_session(address: str, num_cpus: int | None = None) -> Iterator[Any]:
    """Connected to Ray for the block: the cluster at ``address``, or with ``local`` a
    Ray instance of this machine (loopback only, no dashboard) that ends with the block.

    Raises:
        RayUnavailableError: ray is not installed.
        RayConnectError: no cluster answers at ``address`` / the local one did not start.
    """
    ray = import_ray(address)
    if address == LOCAL:
        temp_dir = tempfile.mkdtemp(prefix="ray-")  # short: Ray's socket paths have a limit
        options = dict(
            address="local",
            include_dashboard=False,
            _node_ip_address="127.0.0.1",
            num_cpus=num_cpus or os.cpu_count(),
            _temp_dir=temp_dir,
        )
    else:
        options = dict(address=address)
    try:
        ray.init(**options, log_to_driver=False, configure_logging=False)
    except (ConnectionError, RuntimeError, ValueError) as error:
        raise RayConnectError(f"--ray {address}: {error}") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _execute(
    function: Callable[..., Any], args: tuple, log: str, cwd: str
) -> tuple[Any, str, float]:
    """Worker side: ``function(*args)`` in the driver's folder ``cwd`` (when the worker
    has it: shared storage; relative paths then mean the same) with its output in
    ``log``; (result, host, seconds)."""
    before = os.getcwd()
    with contextlib.suppress(OSError):
        os.chdir(cwd)
    try:
        path = Path(log)
        path.parent.mkdir(parents=True, exist_ok=True)
        started = time.monotonic()
        with path.open("a") as handle, contextlib.redirect_stdout(handle):
            with contextlib.redirect_stderr(handle):
                print(f"== {socket.gethostname()} pid {os.getpid()} in {os.getcwd()}", flush=True)
                try:
                    result = function(*args)
                except BaseException:
                    traceback.print_exc()
                    raise
        return result, socket.gethostname(), time.monotonic() - started
    finally:
        os.chdir(before)


class RayExecutor(Executor):
    """The tasks as Ray tasks of the cluster at ``address`` (``local``: a Ray of this
    machine for the executor's lifetime); connected when the first tasks come.

    Raises:
        RayUnavailableError: ray is not installed (when made: before anything is written).
    """

    def __init__(self, address: str, quiet: bool = False):
        super().__init__(quiet)
        self.address = address
        import_ray(address)
        self._session: contextlib.ExitStack | None = None
        self.ray: Any = None

    def close(self) -> None:
        if self._session is not None:
            self._session.close()
            self._session, self.ray = None, None

    def _connect(self) -> Any:
        """The ``ray`` module, connected (raises RayConnectError as :func:`ray_session`)."""
        if self._session is None:
            session = contextlib.ExitStack()
            self.ray = session.enter_context(ray_session(self.address))
            self._session = session
        return self.ray

    def _outcomes(self, tasks: list[Task], bar: StudyBar) -> Iterator[Outcome]:
        """Every task sent at once; outcomes as they arrive. Whatever is still running
        when this ends early (Ctrl-C / SIGTERM, or the caller stopped reading) is
        cancelled: told to stop, then killed after :data:`CANCEL_GRACE_S`."""
        ray = self._connect()
        remote = ray.remote(_execute)
        pending = {}
        for task in tasks:
            ref = remote.options(num_cpus=task.cpus, max_retries=0, name=task.name).remote(
                task.function, task.args, str(task.log), os.getcwd()
            )
            pending[ref] = task
        try:
            while pending:
                bar.running(str(_running(ray, pending)))
                ready, _ = ray.wait(list(pending), num_returns=1, timeout=2.0)
                for ref in ready:
                    task = pending.pop(ref)
                    try:
                        value, host, seconds = ray.get(ref)
                    except ray.exceptions.RayError as error:
                        cause = getattr(error, "cause", None)  # the task's own exception
                        why = failure_reason(cause if isinstance(cause, BaseException) else error)
                        yield Outcome(task, error=f"{why} (log: {task.log})")
                    else:
                        yield Outcome(task, value, host=host, seconds=seconds)
        finally:
            if pending:
                _cancel(ray, list(pending))


def executor_for(address: str | None, quiet: bool = False) -> Executor:
    """The executor of a command's ``--ray``: a :class:`RayExecutor` for ``address``, or
    without it a :class:`~multicam_bringup.studies.executor.LocalExecutor`.

    Raises:
        RayUnavailableError: ``address`` is given and ray is not installed.
    """
    return LocalExecutor(quiet) if address is None else RayExecutor(address, quiet)


def _running(ray, pending: dict) -> int:
    """How many of the pending tasks are running: the CPUs in use on the cluster over a
    task's CPUs (without the dashboard Ray keeps no cheaper count), at most all pending."""
    if not pending:
        return 0
    try:
        used = ray.cluster_resources().get("CPU", 0.0) - ray.available_resources().get("CPU", 0.0)
    except Exception:  # noqa: BLE001 - the count is for the bar only
        return len(pending)
    per_task = max(min(task.cpus for task in pending.values()), 1e-9)
    return min(len(pending), max(0, round(used / per_task)))


def _cancel(ray, refs: list) -> None:
    """Ask every task to stop (KeyboardInterrupt on its worker: a graph shuts down in
    order), then kill the workers of those still running after the grace time."""
    for ref in refs:
        with contextlib.suppress(Exception):
            ray.cancel(ref, force=False)
    deadline = time.monotonic() + CANCEL_GRACE_S
    left = refs
    while left and time.monotonic() < deadline:
        _, left = ray.wait(left, num_returns=len(left), timeout=0.5)
    for ref in left:
        with contextlib.suppress(Exception):
            ray.cancel(ref, force=True)
