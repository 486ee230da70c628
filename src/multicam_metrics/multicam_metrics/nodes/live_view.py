"""live_view: the running graph in Foxglove (``multicam run --foxglove [PORT]``).

Subscribes to every graph topic (``multicam_common.ros.qos.GRAPH_TOPICS``) serialised
(``raw=True``) and hands the bytes to a :class:`multicam_metrics.bags.foxglove_view.FoxgloveView`
on ws://127.0.0.1:PORT. A viewer must never slow the graph: per-frame and status topics
are read best effort (a best-effort reader puts no back-pressure on a reliable writer,
and a late frame is worth nothing to a viewer once the next exists); the latched topics
(episode/info, estop, episode/done) are read with their transient-local profile so a
view that starts late still shows them. Each per-frame topic is forwarded at most
``max_rate_hz`` times a second (30: the realtime rate): a lockstep graph runs at 100+
frames/s, and 460 kB clouds at that rate fill a WebSocket client's backlog until the SDK
drops messages, so a client saw no state image at all within 5 s.

``ros2 run multicam_metrics live_view --ros-args -p port:=8765``
"""

from __future__ import annotations

import time
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data

from multicam_common import topics
from multicam_common.errors import ParameterError
from multicam_common.ros.params import declare, declare_shared
from multicam_common.ros.qos import GRAPH_TOPICS, topic_qos
from multicam_common.ros.runtime import run_node
from multicam_metrics.bags.foxglove_view import DEFAULT_PORT, FoxgloveError, FoxgloveView
from multicam_metrics.nodes.recorder import message_class


def viewer_qos(topic: str, mode: str) -> QoSProfile:
    """What the view reads ``topic`` with: its own profile if latched, else best effort."""
    profile = topic_qos(topic, mode)
    if profile.durability == DurabilityPolicy.TRANSIENT_LOCAL and profile.depth == 1:
        return profile
    return qos_profile_sensor_data


class LiveView(Node):
    """Every graph topic, serialised, to Foxglove."""

    def __init__(self, **node_options: Any) -> None:
        super().__init__("live_view", namespace=topics.NAMESPACE, **node_options)
        port = declare(
            self,
            "port",
            DEFAULT_PORT,
            "Foxglove WebSocket port on 127.0.0.1",
            integer_range=(1, 65535),
            read_only=True,
        )
        max_rate_hz = declare(
            self,
            "max_rate_hz",
            30.0,
            "forward each per-frame topic at most this often",
            float_range=(0.1, 1000.0),
            read_only=True,
        )
        self.min_interval_s = 1.0 / max_rate_hz
        self.forwarded_at: dict[str, float] = {}
        (mode,) = declare_shared(self, "mode")  # it chooses the QoS
        try:
            self.view = FoxgloveView(port)
        except FoxgloveError as error:
            raise ParameterError(f"parameter port={port}: {error}") from None
        for spec in GRAPH_TOPICS:
            profile = viewer_qos(spec.name, mode)
            latched = profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
            self.create_subscription(
                message_class(spec.type_name),
                spec.name,
                lambda data, spec=spec, latched=latched: self.forward(spec, data, latched),
                profile,
                raw=True,
            )
        self.get_logger().info(f"Foxglove view of {len(GRAPH_TOPICS)} topics on {self.view.url}")

    def forward(self, spec, data: bytes, latched: bool) -> None:
        now = time.monotonic()
        if not latched:
            if now - self.forwarded_at.get(spec.name, -1e9) < self.min_interval_s:
                return  # a newer frame will come; the viewer needs no more than its rate
            self.forwarded_at[spec.name] = now
        self.view.log(spec.name, spec.type_name, data, latched)

    def destroy_node(self) -> None:
        self.view.close()
        super().destroy_node()


def main(args: list[str] | None = None) -> int:
    """``ros2 run multicam_metrics live_view``."""
    return run_node(LiveView, args)


if __name__ == "__main__":
    raise SystemExit(main())
