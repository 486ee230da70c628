"""Our own process launcher for the multicam graph (``ros2 launch`` is not on PyPI).

Every node is its own OS process, ``python -m <module> --ros-args -r __node:=<name>
-p <name>:=<value> ...``, in its own session (a Ctrl-C in the terminal reaches only the
launcher, which then shuts the graph down in order) and with a parent-death signal (if
the launcher itself is killed, the kernel sends SIGTERM to every node). The environment
keeps DDS on this host: ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` and the run's own
``ROS_DOMAIN_ID``.

The episode is over when every node marked ``ends_episode`` (the sim and the metrics
node) has exited with status 0. Shutdown then signals the remaining nodes, producers
first and the recorder last: SIGINT, then SIGTERM, then SIGKILL, each after a timeout.
After a finished episode a node may first exit on its own within its ``exit_grace_s``
(the recorder closes its bag once the producers are gone and its queue is drained).
No process outlives :meth:`Launcher.__exit__`, and a node that printed nothing leaves
no (empty) log.

:func:`lease_domain_id` hands out ROS domain ids that no other multicam run or test on
this machine holds (an advisory lock file per id).
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml

from multicam_bringup.errors import MulticamBringupError

DOMAIN_IDS = tuple(d for d in range(1, 100) if d != 42)  # safe on Linux; 42: make; 100+: tests
PR_SET_PDEATHSIG = 1
# A node's own error line: run_node's "error: ..." (start-up) or an rclpy "[ERROR] [t] [n]: ..."
_ERROR_LINE = re.compile(r"^(?:error: |\[ERROR\] \[[\d.]+\] \[[^\]]*\]: )(.+)$", re.MULTILINE)


class LaunchError(MulticamBringupError, RuntimeError):
    """A node failed to start, exited with an error, or the episode did not finish in time."""


class DomainsExhaustedError(LaunchError):
    """Every ROS domain id in :data:`DOMAIN_IDS` is held by another run."""


SMALL_SEGMENT_MB = 16  # a process's Fast DDS shared-memory segment (see FASTDDS_PROFILE)
LARGE_SEGMENT_MB = 128  # ... of a process that writes tissue clouds
HEARTBEAT_PERIOD_NS = 100_000_000  # a reliable writer's periodic heartbeat (FASTDDS_PROFILE)


@dataclass(frozen=True)
class NodeSpec:
    """One node process.

    Attributes:
        name: node name (``__node:=``) and log file stem.
        package, executable: the ``ros2 run`` names (used by launch/multicam.launch.py).
        module: the module run with ``python -m``.
        parameters: ROS parameters, passed as ``-p name:=value`` (YAML-encoded).
        ends_episode: the episode is over once this process has exited with status 0.
        stop_last: stopped after the others at shutdown (the recorder).
        exit_grace_s: after a finished episode, first wait this long for the node to exit
            on its own (the recorder closes its bag once the graph is quiet).
        members: a container (:mod:`multicam_bringup.container`): these nodes, each with
            its own name and parameters, in this one process (``multicam run --compose``).
        shm_segment_mb: the Fast DDS shared-memory segment of the process (a writer of
            clouds needs :data:`LARGE_SEGMENT_MB`).
        params_file: a ROS parameters YAML (``--params-file``), read before ``parameters``
            (which win where both set a name).
    """

    name: str
    package: str
    executable: str
    module: str
    parameters: Mapping[str, Any] = field(default_factory=dict)
    ends_episode: bool = False
    stop_last: bool = False
    exit_grace_s: float = 0.0
    members: tuple[NodeSpec, ...] = ()
    shm_segment_mb: int = SMALL_SEGMENT_MB
    params_file: str = ""

    def ros_args(self) -> list[str]:
        """``--ros-args -r __node:=NAME [--params-file F] -p key:=value ...`` of this node."""
        argv = ["--ros-args", "-r", f"__node:={self.name}"]
        if self.params_file:
            argv += ["--params-file", self.params_file]
        for key, value in self.parameters.items():
            argv += ["-p", f"{key}:={encode_parameter(value)}"]
        return argv

    def command(self, python: str = sys.executable) -> list[str]:
        """The argv that starts this node (a container: its members, as JSON)."""
        if self.members:
            members = [{"module": m.module, "ros_args": m.ros_args()} for m in self.members]
            return [python, "-m", self.module, json.dumps(members)]
        return [python, "-m", self.module, *self.ros_args()]


def encode_parameter(value: Any) -> str:
    """A parameter value as ``--ros-args -p`` parses it (YAML flow style)."""
    if isinstance(value, Path):
        value = str(value)
    text = yaml.safe_dump(value, default_flow_style=True, width=1 << 16).strip()
    return text.removesuffix("\n...").strip()


# Fast DDS on this host only: UDP on the loopback interface, and a shared-memory segment
# for each process's samples. Data between processes goes through shared memory, the 460
# kB cloud in 8 fragments of at most 65,500 bytes: with
# ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST rmw_fastrtps (Jazzy) adds a default SHM and a
# default UDPv4 transport to the profile's, and a participant fragments by the smallest
# largest message of its transports (UDP's 65,500). A profile of SHM alone at 1 MB
# (possible only outside LOCALHOST) sends it whole, but costs no less CPU per cloud
# (docs/performance.md). With the default 512 kB segment the fragments went over UDP, and
# one lost fragment stalled a reliable topic until the next heartbeat (3 s). A writer's
# segment holds every sample its readers have not taken yet, and Fast DDS touches all of
# it: the writers of clouds (the sim, the composed core, bag play) get 128 MB, ~280 clouds
# of slack for a reader (the metrics node, the recorder) that falls behind a fast lockstep
# sim (at 16 MB, ~34 clouds, a composed sim outran a loaded metrics node and 98 clouds
# never reached it); every other node, whose messages are small, 16 MB
# (docs/performance.md; Docker needs --shm-size). Each participant announces itself 30
# times 50 ms apart when it starts (Fast DDS: 5 times, 100 ms apart), so seven processes
# starting together find each other in well under a second instead of waiting for the 3 s
# periodic announcement. A reliable writer's periodic heartbeat comes every 100 ms, not 3 s:
# its readers acknowledge only when asked, so a node's exit (which waits until every reader
# has acknowledged all it published: runtime.run_nodes) waited up to 3 s for the next one
# (1.1-2.5 s a run, measured 2026-12-25; docs/performance.md). Fast DDS 2.14 drops a whole
# profile file that has one element it does not know (the snake_case ``heartbeat_period``
# of its later docs is one): test_launcher checks that it parses this one. Used unless the
# user names a profile of their own.
_PROFILE_TEMPLATE = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>multicam_shm</transport_id>
      <type>SHM</type>
      <segment_size>{segment_bytes}</segment_size>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>multicam_loopback</transport_id>
      <type>UDPv4</type>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="multicam_localhost" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>multicam_shm</transport_id>
        <transport_id>multicam_loopback</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
      <builtin>
        <discovery_config>
          <initialAnnouncements>
            <count>30</count>
            <period><sec>0</sec><nanosec>50000000</nanosec></period>
          </initialAnnouncements>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="multicam_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod><sec>0</sec><nanosec>{heartbeat_ns}</nanosec></heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
"""


def fastdds_profile(segment_mb: int = LARGE_SEGMENT_MB) -> str:
    """The localhost Fast DDS profile with a shared-memory segment of ``segment_mb`` MB."""
    return _PROFILE_TEMPLATE.format(
        segment_bytes=segment_mb * 1024 * 1024, heartbeat_ns=HEARTBEAT_PERIOD_NS
    )


def profile_file_name(segment_mb: int) -> str:
    """Where the launcher writes the profile of a segment size in a run's log folder."""
    return (
        "fastdds_localhost.xml"
        if segment_mb == SMALL_SEGMENT_MB
        else (f"fastdds_localhost_{segment_mb}mb.xml")
    )


FASTDDS_PROFILE = fastdds_profile(LARGE_SEGMENT_MB)
PROFILE_VARIABLES = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def graph_environment(
    domain_id: int, base: Mapping[str, str] | None = None, profile: Path | None = None
) -> dict[str, str]:
    """The environment of every node: DDS on localhost, the run's domain, unbuffered output.

    Args:
        domain_id: the run's ROS_DOMAIN_ID.
        base: the environment to start from (default: this process's).
        profile: a Fast DDS profile file (:data:`FASTDDS_PROFILE`) to use, unless the
            environment already names one.
    """
    env = dict(os.environ if base is None else base)
    env.update(
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        ROS_DOMAIN_ID=str(domain_id),
        PYTHONUNBUFFERED="1",
    )
    env.pop("ROS_STATIC_PEERS", None)
    named = {env[name] for name in PROFILE_VARIABLES if env.get(name)}
    missing = sorted(path for path in named if not Path(path).is_file())
    if missing:
        raise LaunchError(
            f"the Fast DDS profile {missing[0]} (named by {' or '.join(PROFILE_VARIABLES)}) "
            "does not exist; name an existing file or unset the variables"
        )
    if profile is not None and not named:
        env.update(dict.fromkeys(PROFILE_VARIABLES, str(profile)))
    return env


@contextlib.contextmanager
def this_process_on_the_graph_s_dds(
    profile_text: str = "", domain_id: int | None = None
) -> Iterator[tuple[str, str]]:
    """This process's own DDS like the graph's while the block runs (start rclpy inside).

    The domain is ``domain_id`` if given, else the user's ``ROS_DOMAIN_ID``; the discovery
    range the user's, else LOCALHOST; unless the user names a Fast DDS profile,
    ``profile_text`` (default :data:`FASTDDS_PROFILE`) is written to a scratch file and
    named. On the way out the variables are as they were and the file is gone, so that an
    in-process command leaves nothing behind that a later graph would inherit.

    Yields:
        (the ROS_DOMAIN_ID, the discovery range) in force.
    """
    names = (*PROFILE_VARIABLES, "ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")
    saved = {name: os.environ.get(name) for name in names}
    try:
        with tempfile.TemporaryDirectory(prefix="multicam-dds-") as scratch:
            if domain_id is not None:
                os.environ["ROS_DOMAIN_ID"] = str(domain_id)
            os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
            if not any(os.environ.get(name) for name in PROFILE_VARIABLES):
                profile = Path(scratch) / "fastdds_localhost.xml"
                profile.write_text(profile_text or FASTDDS_PROFILE)
                os.environ.update(dict.fromkeys(PROFILE_VARIABLES, str(profile)))
            yield os.environ.get("ROS_DOMAIN_ID", "0"), os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _die_with_parent() -> None:  # runs in the child between fork and exec
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


class Launcher:
    """Starts a graph of node processes and guarantees they all end.

    Args:
        nodes: the processes, started in this order.
        domain_id: the ROS domain of the run.
        log_dir: one ``<name>.log`` per node (stdout and stderr).
        sigint_timeout_s, sigterm_timeout_s: how long each shutdown stage waits.
    """

    def __init__(
        self,
        nodes: Sequence[NodeSpec],
        domain_id: int,
        log_dir: Path,
        *,
        sigint_timeout_s: float = 10.0,
        sigterm_timeout_s: float = 3.0,
    ) -> None:
        names = [node.name for node in nodes]
        if len(set(names)) != len(names):
            raise LaunchError(f"node names must be unique, got {names}")
        self.nodes = list(nodes)
        self.domain_id = domain_id
        self.log_dir = Path(log_dir)
        self.sigint_timeout_s = sigint_timeout_s
        self.sigterm_timeout_s = sigterm_timeout_s
        self.processes: dict[str, subprocess.Popen] = {}
        self.escalations: dict[str, str] = {}

    def __enter__(self) -> Launcher:
        self.start()
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        self.shutdown(graceful=kind is None)

    def start(self) -> None:
        """Start every node process (output to ``log_dir/<name>.log``)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        environments = {}
        for segment_mb in sorted({node.shm_segment_mb for node in self.nodes}):
            profile = self.log_dir / profile_file_name(segment_mb)
            profile.write_text(fastdds_profile(segment_mb))
            environments[segment_mb] = graph_environment(self.domain_id, profile=profile)
        for node in self.nodes:
            with open(self.log_dir / f"{node.name}.log", "wb") as log:
                self.processes[node.name] = subprocess.Popen(
                    node.command(),
                    env=environments[node.shm_segment_mb],
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                    preexec_fn=_die_with_parent,
                )

    def returncodes(self) -> dict[str, int | None]:
        """Exit status of each node (None while it runs)."""
        return {name: process.poll() for name, process in self.processes.items()}

    def wait_for_episode(self, timeout_s: float, poll_s: float = 0.05) -> float:
        """Block until every ``ends_episode`` node has exited with status 0.

        Returns:
            The seconds waited.

        Raises:
            LaunchError: a node exited with an error or the timeout passed; the message
                names the node and the end of its log.
        """
        started = time.monotonic()
        finishers = {node.name for node in self.nodes if node.ends_episode}
        while True:
            codes = self.returncodes()
            failed = [name for name, code in codes.items() if code not in (None, 0)]
            if failed:
                raise LaunchError("; ".join(self.failure(name, codes[name]) for name in failed))
            if all(codes[name] == 0 for name in finishers):
                return time.monotonic() - started
            if time.monotonic() - started > timeout_s:
                running = [name for name in finishers if codes[name] is None]
                raise LaunchError(
                    f"the episode did not finish within {timeout_s:.0f} s; still running: "
                    + "; ".join(f"{name}: {self.log_tail(name)}" for name in running)
                )
            time.sleep(poll_s)

    def shutdown(self, graceful: bool = False) -> None:
        """Stop every running node: producers first, then ``stop_last`` ones.

        Args:
            graceful: the episode finished, so give each node its ``exit_grace_s`` to
                exit by itself before it is signalled.
        """
        first = [n for n in self.nodes if not n.stop_last and n.name in self.processes]
        last = [n for n in self.nodes if n.stop_last and n.name in self.processes]
        for group in (first, last):
            if graceful:
                for node in group:
                    with contextlib.suppress(subprocess.TimeoutExpired):
                        self.processes[node.name].wait(node.exit_grace_s)
            self._stop([node.name for node in group])
        for name in self.processes:  # a node that printed nothing leaves no empty log
            log = self.log_dir / f"{name}.log"
            with contextlib.suppress(OSError):
                if log.stat().st_size == 0:
                    log.unlink()

    def _stop(self, names: list[str]) -> None:
        stages = (
            (signal.SIGINT, self.sigint_timeout_s),
            (signal.SIGTERM, self.sigterm_timeout_s),
            (signal.SIGKILL, 5.0),
        )
        for signal_number, timeout_s in stages:
            running = [name for name in names if self.processes[name].poll() is None]
            if not running:
                return
            for name in running:
                if signal_number != signal.SIGINT:
                    self.escalations[name] = signal_number.name
                with contextlib.suppress(ProcessLookupError):
                    self.processes[name].send_signal(signal_number)
            deadline = time.monotonic() + timeout_s
            for name in running:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    self.processes[name].wait(max(0.0, deadline - time.monotonic()))

    def unclean_exits(self) -> dict[str, str]:
        """``{name: failure(name, code)}`` of each node that has exited with an error or
        a signal."""
        codes = self.returncodes()
        return {name: self.failure(name, code) for name, code in codes.items() if code}

    def failure(self, name: str, code: int) -> str:
        """``<name> exited with status N: <why>``: the node's own error line if it logged
        one (``error: ...`` or an rclpy ``[ERROR]`` line), else the end of its log."""
        if code < 0:
            how = f"was killed by {signal.Signals(-code).name}"
        else:
            how = f"exited with status {code}"
        path = self.log_dir / f"{name}.log"
        text = path.read_text(errors="replace") if path.exists() else ""
        errors = [match.group(1) for match in _ERROR_LINE.finditer(text)]
        return f"{name} {how}: {errors[-1] if errors else self.log_tail(name)}"

    def log_tail(self, name: str, lines: int = 5) -> str:
        """The last lines of a node's log, on one line."""
        path = self.log_dir / f"{name}.log"
        text = path.read_text(errors="replace") if path.exists() else ""
        return " | ".join(text.strip().splitlines()[-lines:]) or "(no output)"


@contextlib.contextmanager
def lease_domain_id(
    preferred: int | None = None, domain_ids: tuple[int, ...] = DOMAIN_IDS
) -> Iterator[int]:
    """Hold a ROS domain id no other multicam run or test on this machine holds.

    Args:
        preferred: use exactly this id (still locked, so others avoid it).
        domain_ids: the ids to choose from (the tests hold their own range, 100-229).

    Raises:
        DomainsExhaustedError: no id in ``domain_ids`` is free.
    """
    lock_dir = Path(tempfile.gettempdir()) / "multicam-ros-domains"
    lock_dir.mkdir(exist_ok=True)
    start = os.getpid() % len(domain_ids)  # spread parallel runs over the ids
    candidates = (preferred,) if preferred is not None else domain_ids[start:] + domain_ids[:start]
    for domain_id in candidates:
        handle = open(lock_dir / f"{domain_id}.lock", "w")
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.close()
            if preferred is not None:  # an explicit id is the user's choice: share it
                yield preferred
                return
            continue
        try:
            yield domain_id
        finally:
            handle.close()
        return
    raise DomainsExhaustedError(f"all ROS domain ids {domain_ids[0]}..{domain_ids[-1]} are in use")
