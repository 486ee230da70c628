"""A warm study graph's side of a node: many lockstep episodes in one started graph.

``multicam compare`` starts the graph once with ``study:=true`` on every node but the
lifecycle manager, and its controller (:mod:`multicam_bringup.studies.warm_graph`) runs the episodes
one after another through two topics (std_msgs/String, JSON, reliable, transient-local,
depth 1; not graph topics, so never recorded):

- ``/multicam/study/episode`` (controller -> nodes): ``index`` (0, 1, ...), ``phase`` and
  the episode's settings: ``algorithm``, ``seed``, ``frames``, ``checkpoint``,
  ``planner_settings``, ``bag``, ``summary_path``, ``stats_path``,
  ``wait_for_subscribers``. Each node reads what it needs. The phases, in order:

  1. ``prepare``: the sim takes a fresh ``Simulation``, the policy the episode's policy
     (subscribed to what it observes), the metrics node fresh metrics, the recorder opens
     the episode's bag; each reports ``ready``;
  2. ``drivers``: each magnet driver starts afresh on the same topics (a new backend and
     driver core: it reads its magnet, walks it to the start triangle, frame 0 again) and
     reports ``ready`` once it announces ready on ``camera_i/magnet/status``;
  3. ``start``: the sim publishes episode/info and frame 0 once its start handshake holds.

- ``/multicam/study/status`` (nodes -> controller): ``{"node", "index", "state",
  "detail"}`` with ``state`` ``ready`` or ``done`` (the node's part of the episode is
  over: the sim published the last frame and wrote its statistics, the metrics node wrote
  the summary, the recorder closed the bag with every message of the episode).

A node follows with a :class:`StudyFollower` (:func:`follow_study`), which calls its
callback of each phase once per episode, in order (also a phase it saw only the next one
of). So every episode starts
as a freshly started graph does, on endpoints that stay matched: the same results, bag and
summary as ``multicam run`` (test/graph/test_study.py).
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from multicam_common import topics
from multicam_common.ros.params import declare

READY, DONE = "ready", "done"
PHASES = ("prepare", "drivers", "start")
STUDY_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
# The controller's reader of every node's status: one topic, many writers, so that reports
# sent at the same moment all wait for its callback (a depth of 1 would keep the newest).
STATUS_READER_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=100,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)


def declare_study(node: Node) -> bool:
    """Declare the read-only ``study`` parameter; True: the node follows a study graph."""
    return declare(
        node,
        "study",
        False,
        f"follow a study graph's episodes on {topics.STUDY_EPISODE} (multicam compare)",
        read_only=True,
    )


def follow_study(node: Node, **callbacks: Callable[[dict[str, Any]], None]) -> StudyFollower | None:
    """Declare ``study``; with ``study:=true`` a :class:`StudyFollower` calling ``callbacks``
    (``{phase: callback(spec)}``), else None."""
    return StudyFollower(node, **callbacks) if declare_study(node) else None


def encode(document: dict[str, Any]) -> String:
    """A study message: the JSON of ``document``."""
    return String(data=json.dumps(document))


class StudyFollower:
    """Calls the node's callback of each phase (:data:`PHASES`) once per episode, in order;
    :meth:`report` tells the controller how the node stands.

    Args:
        node: the following node.
        callbacks: ``{phase: callback(spec)}`` for the phases the node takes part in.
    """

    def __init__(self, node: Node, **callbacks: Callable[[dict[str, Any]], None]) -> None:
        unknown = set(callbacks) - set(PHASES)
        if unknown:
            raise ValueError(f"unknown study phases {sorted(unknown)}; phases are {PHASES}")
        self.node, self.callbacks = node, callbacks
        self.index: int | None = None
        self.done_phases = 0  # of the current episode
        self.status = node.create_publisher(String, topics.STUDY_STATUS, STUDY_QOS)
        node.create_subscription(String, topics.STUDY_EPISODE, self.on_episode, STUDY_QOS)

    def on_episode(self, message: String) -> None:
        spec = json.loads(message.data)
        if spec["index"] != self.index:
            self.index, self.done_phases = spec["index"], 0
        reached = PHASES.index(spec["phase"]) + 1
        while self.done_phases < reached:
            callback = self.callbacks.get(PHASES[self.done_phases])
            self.done_phases += 1
            if callback is not None:
                callback(spec)

    def report(self, state: str, detail: str = "") -> None:
        """``state`` (:data:`READY` or :data:`DONE`) of the current episode, to the controller."""
        name = self.node.get_fully_qualified_name()
        self.status.publish(
            encode({"node": name, "index": self.index, "state": state, "detail": detail})
        )
