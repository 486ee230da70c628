"""A live view in Foxglove: ROS 2 messages as recorded, over the Foxglove WebSocket protocol.

:class:`FoxgloveView` runs the ``foxglove-sdk`` WebSocket server on 127.0.0.1 and streams
serialised ROS 2 messages (the CDR bytes as they came off DDS or out of a bag, never
decoded) on channels with ``cdr`` encoding and ``ros2msg`` schemas, the way Foxglove's
own ROS 2 bridge advertises them. A channel is advertised when its topic's first message
arrives, so the topic list shows what is flowing. The last message of a latched
(transient-local) topic (``episode/info``) is sent again to each client that subscribes
later.

The view knows nothing of rclpy: the live-view node (``multicam run --foxglove``) and
the bag player (``multicam bag play --foxglove``) hand it bytes. ``foxglove`` is imported
only when a view is made, so commands without ``--foxglove`` do not load it.

:func:`layout` is the shipped Foxglove layout (``docs/foxglove_layout.json``): the tissue
cloud coloured by ``n_views``, the camera poses, the state image and the M_R / M_J plots.
"""

from __future__ import annotations

import json
import threading
from typing import Any, Self

from rosbags.typesys import Stores, get_typestore

from multicam_common import topics
from multicam_metrics.bags.types import ClosedOnExit
from multicam_metrics.errors import MulticamMetricsError
from multicam_metrics.online import METRIC_NAMES

HOST = "127.0.0.1"
DEFAULT_PORT = 8765
SUBPROTOCOL = "foxglove.sdk.v1"  # what foxglove-sdk's server speaks (the successor of
# foxglove.websocket.v1; same operations and binary message frames)
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class FoxgloveError(MulticamMetricsError, RuntimeError):
    """The view cannot start (SDK missing, port taken) or a type has no schema."""


def has_schema(type_name: str) -> bool:
    """Whether :func:`ros2msg_schema` knows ``type_name``."""
    return type_name in _TYPESTORE.types


def ros2msg_schema(type_name: str) -> str:
    """The ``ros2msg`` text of ``pkg/msg/Name`` with its dependencies (as MCAP stores it).

    Raises:
        FoxgloveError: a type the ROS 2 Jazzy type store does not know.
    """
    if not has_schema(type_name):
        raise FoxgloveError(f"no ros2msg schema for unknown type {type_name!r}")
    return _TYPESTORE.generate_msgdef(type_name, ros_version=2)[0]


class FoxgloveView(ClosedOnExit):
    """A Foxglove WebSocket server streaming serialised ROS 2 messages; a context manager.

    Args:
        port: TCP port on 127.0.0.1 (0: any free one; see :attr:`port`).
        name: the server name clients show.

    Raises:
        FoxgloveError: foxglove-sdk is not installed, or the port cannot be bound.
    """

    def __init__(self, port: int = DEFAULT_PORT, name: str = "multicam") -> None:
        try:
            import foxglove
        except ImportError as error:  # pragma: no cover - it is in the pinned set
            raise FoxgloveError(f"foxglove-sdk is not installed: {error}") from None
        self._foxglove = foxglove
        self._context = foxglove.Context()
        self._lock = threading.Lock()
        self._channels: dict[str, Any] = {}
        self._latched: dict[int, bytes] = {}  # channel id -> last message
        self.messages_logged = 0
        try:
            self._server = foxglove.start_server(
                name=name,
                host=HOST,
                port=port,
                context=self._context,
                server_listener=_ResendLatched(self),
            )
        except Exception as error:  # the SDK raises its own RuntimeError subclasses
            raise FoxgloveError(f"cannot serve Foxglove on {HOST}:{port}: {error}") from None

    @property
    def port(self) -> int:
        """The port the server listens on."""
        return int(self._server.port)

    @property
    def url(self) -> str:
        """``ws://127.0.0.1:PORT``: open it in Foxglove (Open connection > Foxglove WebSocket)."""
        return f"ws://{HOST}:{self.port}"

    def log(self, topic: str, type_name: str, data: bytes, latched: bool = False) -> None:
        """Stream one serialised message of ``topic`` (advertising the topic on first use)."""
        channel = self._channel(topic, type_name)
        if latched:
            with self._lock:
                self._latched[channel.id()] = data
        channel.log(data)
        self.messages_logged += 1

    def close(self) -> None:
        """Stop the server (idempotent)."""
        self._server.stop()

    def __enter__(self) -> Self:
        return self

    def _channel(self, topic: str, type_name: str) -> Any:
        with self._lock:
            channel = self._channels.get(topic)
            if channel is None:
                schema = self._foxglove.Schema(
                    name=type_name, encoding="ros2msg", data=ros2msg_schema(type_name).encode()
                )
                channel = self._foxglove.Channel(
                    topic, message_encoding="cdr", schema=schema, context=self._context
                )
                self._channels[topic] = channel
            return channel

    def _resend_latched(self, channel_id: int) -> None:
        with self._lock:
            data = self._latched.get(channel_id)
            channel = next((c for c in self._channels.values() if c.id() == channel_id), None)
        if data is not None and channel is not None:
            channel.log(data)


class _ResendLatched:
    """Server listener: a client subscribing to a latched channel gets its last message."""

    def __init__(self, view: FoxgloveView) -> None:
        self._view = view

    def on_subscribe(self, client: Any, channel: Any) -> None:
        self._view._resend_latched(channel.id)

    def __getattr__(self, name: str) -> Any:
        if name.startswith("on_"):  # every other callback of the protocol: nothing to do
            return lambda *args, **kwargs: None
        raise AttributeError(name)


# --- the shipped layout ---------------------------------------------------------------------


def layout() -> Any:
    """The Foxglove layout of a multicam run (``foxglove.layouts.Layout``).

    Left: the 3D scene in frame ``abdomen``, the tissue cloud coloured by ``n_views``
    (0-3 cameras, turbo) and the three camera poses as arrows. Right: the state image
    (R = n_views, G = staleness, B = tool weight) above the M_R and M_J plots of
    ``/multicam/metrics`` (a JointState whose ``name`` / ``position`` are the metric
    names / values, in :data:`~multicam_metrics.online.METRIC_NAMES` order).
    """
    import foxglove.layouts as fl

    def metric(name: str) -> Any:
        index = METRIC_NAMES.index(name)
        return fl.PlotSeries(
            value=f"{topics.METRICS}.position[{index}]",
            label=name,
            timestamp_method="headerStamp",
        )

    scene = fl.ThreeDeePanel(
        title="tissue cloud (n_views) and cameras",
        config=fl.ThreeDeeConfig(
            follow_tf=topics.WORLD_FRAME,
            topics={
                topics.TISSUE_POINTS: fl.BaseRendererPointCloudTopicSettings(
                    visible=True,
                    color_mode="colormap",
                    color_field="n_views",
                    color_map="turbo",
                    min_value=0.0,
                    max_value=3.0,
                    point_size=3.0,
                ),
                topics.CAMERA_POSES: fl.BaseRendererBaseSettings(visible=True),
                topics.TOOL_POSE: fl.BaseRendererBaseSettings(visible=True),
            },
        ),
    )
    image = fl.ImagePanel(
        title="state image",
        config=fl.ImageConfig(image_mode=fl.ImageModeConfig(image_topic=topics.STATE_IMAGE)),
    )
    m_r = fl.PlotPanel(title="M_R", config=fl.PlotConfig(paths=[metric("M_R")]))
    m_j = fl.PlotPanel(
        title="M_J",
        config=fl.PlotConfig(
            paths=[metric(f"M_J_camera{i}") for i in topics.CAMERA_IDS] + [metric("M_J_all")]
        ),
    )
    right = fl.SplitContainer(
        direction="column",
        items=[fl.SplitItem(content=image), fl.SplitItem(content=m_r), fl.SplitItem(content=m_j)],
    )
    return fl.Layout(
        content=fl.SplitContainer(
            direction="row",
            items=[fl.SplitItem(proportion=2, content=scene), fl.SplitItem(content=right)],
        )
    )


def layout_json() -> str:
    """:func:`layout` as the indented JSON of ``docs/foxglove_layout.json``."""
    return json.dumps(json.loads(layout().to_json()), indent=2) + "\n"
