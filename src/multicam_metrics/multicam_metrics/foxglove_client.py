"""A headless Foxglove WebSocket client: see what a live view streams without the app.

Speaks the protocol as the Foxglove app does (subprotocol ``foxglove.sdk.v1``, the one
foxglove-sdk's server accepts): reads the server's ``serverInfo`` and channel
advertisements, subscribes to every channel as it is advertised, and keeps the binary
message frames (``0x01``, u32 subscription id, u64 log time, payload) per topic. The
tests check ``multicam run --foxglove`` with it; ``benchmarks/foxglove_stream_figure.py``
renders what it received.

    client = FoxgloveClient(8765)
    client.pump_until(lambda: "/multicam/tissue/points" in client.messages, timeout_s=30)
"""

from __future__ import annotations

import json
import struct
import time
from collections.abc import Callable
from typing import Any

from multicam_metrics.bags.foxglove_view import HOST, SUBPROTOCOL

MESSAGE_DATA = 0x01


class FoxgloveClient:
    """Subscribes to every advertised channel; keeps each topic's messages (CDR bytes).

    Args:
        port: the server's port on 127.0.0.1.
        timeout_s: keep trying to connect this long (the server may still be starting).
        gave_up: checked between tries; True stops trying (e.g. the server process ended).

    Raises:
        OSError, websockets.exceptions.WebSocketException: no connection within the time.
    """

    def __init__(
        self, port: int, timeout_s: float = 120.0, gave_up: Callable[[], bool] = lambda: False
    ) -> None:
        from websockets.exceptions import WebSocketException
        from websockets.sync.client import connect

        deadline = time.monotonic() + timeout_s
        while True:
            try:
                self.ws = connect(f"ws://{HOST}:{port}", subprotocols=[SUBPROTOCOL], open_timeout=5)
                break
            except (OSError, WebSocketException):
                if time.monotonic() > deadline or gave_up():
                    raise
                time.sleep(0.2)
        self.server_info: dict[str, Any] = {}
        self.channels: dict[int, dict[str, Any]] = {}  # channel id -> advertisement
        self.subscriptions: dict[int, int] = {}  # subscription id -> channel id
        # channel id -> when to subscribe again if nothing came: a server that advertises a
        # channel before it can take subscriptions to it refuses the first ("unknown channel")
        self.retry_at: dict[int, float] = {}
        self.first: dict[str, float] = {}  # topic -> monotonic time of its first message
        self.messages: dict[str, list[bytes]] = {}
        self.log_times: dict[str, list[int]] = {}

    @property
    def advertised(self) -> dict[str, dict[str, Any]]:
        """Topic -> its channel advertisement (encoding, schemaName, schema, ...)."""
        return {channel["topic"]: channel for channel in self.channels.values()}

    def pump(self, until: float) -> None:
        """Receive and handle frames until monotonic time ``until``."""
        while (left := until - time.monotonic()) > 0:
            try:
                frame = self.ws.recv(timeout=min(left, 0.5))
            except TimeoutError:
                continue
            self._subscribe_again(time.monotonic())
            if isinstance(frame, str):
                self._on_text(json.loads(frame))
            elif frame[0] == MESSAGE_DATA:
                subscription, log_time = struct.unpack_from("<IQ", frame, 1)
                topic = self.channels[self.subscriptions[subscription]]["topic"]
                self.first.setdefault(topic, time.monotonic())
                self.messages.setdefault(topic, []).append(bytes(frame[13:]))
                self.log_times.setdefault(topic, []).append(log_time)

    def pump_until(self, condition: Callable[[], Any], timeout_s: float) -> bool:
        """Pump until ``condition()`` is true or ``timeout_s`` passed; the condition then."""
        deadline = time.monotonic() + timeout_s
        while not condition() and time.monotonic() < deadline:
            self.pump(min(deadline, time.monotonic() + 0.2))
        return bool(condition())

    def close(self) -> None:
        self.ws.close()

    def _subscribe_again(self, now: float) -> None:
        """Once, a second after it was advertised: a channel nothing came on yet."""
        received = set(self.messages)
        due = [c for c, at in self.retry_at.items() if at <= now]
        again = [c for c in due if self.channels[c]["topic"] not in received]
        for channel_id in due:
            del self.retry_at[channel_id]
        if again:
            self._subscribe(again)

    def _subscribe(self, channel_ids: list[int]) -> None:
        new = []
        for channel_id in channel_ids:
            subscription = len(self.subscriptions) + 1
            self.subscriptions[subscription] = channel_id
            new.append({"id": subscription, "channelId": channel_id})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": new}))

    def _on_text(self, message: dict[str, Any]) -> None:
        if message["op"] == "serverInfo":
            self.server_info = message
        elif message["op"] == "advertise":
            for channel in message["channels"]:
                self.channels[channel["id"]] = channel
                self.retry_at[channel["id"]] = time.monotonic() + 1.0
            self._subscribe([channel["id"] for channel in message["channels"]])
