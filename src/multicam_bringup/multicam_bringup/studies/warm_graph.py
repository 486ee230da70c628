"""A warm study graph: many lockstep episodes through one started graph (``multicam compare``).

:class:`StudyGraph` starts the graph of a run (every node its own process, or composed) once,
with ``study:=true`` on every node but the lifecycle manager, waits until the lifecycle
manager has brought the magnet drivers up, and then runs one episode after another
through it, in the three phases of :mod:`multicam_common.ros.study_follower`: ``prepare`` (until
the sim, the policy, the metrics node and the recorder report ready: a fresh simulation,
the episode's policy, fresh metrics, the episode's bag open), ``drivers`` (until each
driver, started afresh on the same topics, reports ready at the start triangle) and
``start`` (until the sim, the metrics node and the recorder report done: the last frame
out, the summary written, the bag closed with every message of the episode).

The node start-up, DDS discovery and shutdown of a fresh graph are paid once for all
episodes, and no endpoint is made or destroyed between them, so nothing depends on
discovery after the first. A node that exits, or a phase that takes longer than the
episode's timeout, is a :class:`StudyError` (the message names the node and the end of
its log); the context manager then shuts the graph down, as
:class:`~multicam_bringup.launcher.Launcher` does. The controller is a node of its own
(``/multicam/study_controller``) on its own rclpy context in this process, on the graph's
domain and on localhost only.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from types import TracebackType
from typing import Any

from multicam_bringup.errors import MulticamBringupError
from multicam_bringup.graph import DRIVER_NAMES, RunOptions, graph_nodes, subscriber_counts
from multicam_bringup.launcher import (
    SMALL_SEGMENT_MB,
    Launcher,
    fastdds_profile,
    this_process_on_the_graph_s_dds,
)
from multicam_common import topics

READY, DONE = "ready", "done"  # multicam_common.ros.study_follower's (which needs rclpy)

# Who reports in each phase: ready (prepared / at the start), then done (its part over).
PHASE_REPORTS = (
    ("prepare", ("sim_node", "policy_node", "metrics_node", "recorder"), READY),
    ("drivers", DRIVER_NAMES, READY),
    ("start", ("sim_node", "metrics_node", "recorder"), DONE),
)
POLL_S = 0.05


class StudyError(MulticamBringupError, RuntimeError):
    """An episode of a study graph failed or timed out (the message says where)."""


def episode_spec(index: int, options: RunOptions, phase: str) -> dict[str, Any]:
    """What the nodes of a study graph need of one run (multicam_common.ros.study_follower)."""
    counts = subscriber_counts(options)
    return {
        "index": index,
        "phase": phase,
        "algorithm": options.algorithm,
        "seed": options.seed,
        "frames": options.frames,
        "checkpoint": options.checkpoint,
        "planner_settings": options.planner_settings,
        "bag": str(options.bag_dir),
        "summary_path": str(options.metrics_path),
        "stats_path": str(options.sim_stats_path),
        "wait_for_subscribers": [f"{topic}={count}" for topic, count in counts.items()],
    }


class StudyGraph:
    """One started graph for many episodes of the same mode, config and layout.

    Args:
        template: the options of the graph (mode lockstep, config file, ``compose``,
            ``record``); each episode brings its own algorithm, seed, frames, checkpoint
            and output folder.
        domain_id: the ROS domain of the graph.
        log_dir: one ``<node>.log`` per process, for every episode.

    Raises:
        StudyError: the options are not a lockstep graph with a recorder.
    """

    def __init__(self, template: RunOptions, domain_id: int, log_dir: Path) -> None:
        if template.mode != "lockstep" or not template.record or template.driver_backend != "sim":
            raise StudyError("a study graph runs recorded lockstep episodes on sim drivers")
        self.template = template.replace(study=True)
        self.domain_id = domain_id
        self.log_dir = Path(log_dir)
        self.launcher = Launcher(graph_nodes(self.template), domain_id, self.log_dir)
        self.episodes = 0
        self.states: dict[str, tuple[int, str]] = {}  # node name -> (index, state)
        self.drivers_ready: dict[str, bool] = dict.fromkeys(DRIVER_NAMES, False)

    def __enter__(self) -> StudyGraph:
        self.launcher.start()
        try:
            self._connect()
        except BaseException:
            self.launcher.shutdown()
            raise
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        error: BaseException | None,
        trace: TracebackType | None,
    ) -> None:
        try:
            self.node.destroy_node()
            self.rclpy.try_shutdown(context=self.context)
        finally:
            self.launcher.shutdown()

    def _connect(self) -> None:
        import rclpy
        from diagnostic_msgs.msg import DiagnosticStatus
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node
        from std_msgs.msg import String

        from multicam_common.ros.qos import topic_qos
        from multicam_common.ros.study_follower import STATUS_READER_QOS, STUDY_QOS, encode

        self.rclpy, self.context, self.encode = rclpy, Context(), encode
        with this_process_on_the_graph_s_dds(fastdds_profile(SMALL_SEGMENT_MB)):  # (made here)
            rclpy.init(context=self.context, domain_id=self.domain_id)
            self.node = Node("study_controller", namespace=topics.NAMESPACE, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.episode = self.node.create_publisher(String, topics.STUDY_EPISODE, STUDY_QOS)
        self.node.create_subscription(
            String, topics.STUDY_STATUS, self._on_status, STATUS_READER_QOS
        )
        for camera_id, name in zip(topics.CAMERA_IDS, DRIVER_NAMES, strict=True):
            status = topics.magnet_status(camera_id)
            self.node.create_subscription(
                DiagnosticStatus,
                status,
                lambda m, name=name: self._on_driver(name, m),
                topic_qos(status),
            )

    def _on_status(self, message: Any) -> None:
        report = json.loads(message.data)
        self.states[report["node"].rsplit("/", 1)[-1]] = (report["index"], report["state"])

    def _on_driver(self, name: str, message: Any) -> None:
        values = {entry.key: entry.value for entry in message.values}
        self.drivers_ready[name] = values.get("ready") == "true"

    def run_episode(self, options: RunOptions, timeout_s: float) -> dict[str, float]:
        """Run one episode of ``options`` (its folder must exist).

        Returns:
            The seconds of each phase (``bring_up``: the first episode's wait for the
            drivers, ``prepare``, ``drivers``, ``start``) and their sum, ``episode``.

        Raises:
            StudyError: a node exited or a phase took longer than ``timeout_s``.
        """
        started = time.monotonic()
        deadline = started + timeout_s
        seconds = {}
        if not self.episodes:  # the lifecycle manager brings the drivers up
            self._wait(
                lambda: all(self.drivers_ready.values()),
                "the magnet drivers to be configured and active",
                deadline,
            )
            seconds["bring_up"] = time.monotonic() - started
        index = self.episodes
        self.episodes += 1
        for phase, nodes, state in PHASE_REPORTS:
            begun = time.monotonic()
            self.episode.publish(self.encode(episode_spec(index, options, phase)))
            self._wait(
                lambda nodes=nodes, state=state: self._reported(nodes, index, state),
                f"{', '.join(nodes)} to be {state} in episode {index} ({phase})",
                deadline,
            )
            seconds[phase] = time.monotonic() - begun
        return {**seconds, "episode": time.monotonic() - started}

    def _reported(self, nodes: tuple[str, ...], index: int, state: str) -> bool:
        """Every one of ``nodes`` has reported ``state`` (or, for ready, done) for ``index``."""
        reached = (state,) if state == DONE else (READY, DONE)
        return all(
            self.states.get(node, (None, ""))[0] == index and self.states[node][1] in reached
            for node in nodes
        )

    def _wait(self, done: Callable[[], bool], what: str, deadline: float) -> None:
        while not done():
            self.executor.spin_once(timeout_sec=POLL_S)
            exited = {
                name: code for name, code in self.launcher.returncodes().items() if code is not None
            }
            if exited:
                raise StudyError(
                    "; ".join(
                        f"{name} exited with status {code}: {self.launcher.log_tail(name)}"
                        for name, code in exited.items()
                    )
                )
            if time.monotonic() > deadline:
                tails = "; ".join(
                    f"{name}: {self.launcher.log_tail(name)}" for name in self.launcher.processes
                )
                raise StudyError(f"gave up waiting for {what}; {tails}")
