"""What the writer, the reader and the torn-file recovery share: the type store and a bag's
topic and message records."""

from __future__ import annotations

from dataclasses import dataclass
from types import TracebackType
from typing import Any

from rosbags.interfaces import Qos
from rosbags.typesys import Stores, get_typestore

TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
"""CDR (de)serialisation of the ROS 2 Jazzy message types."""


@dataclass(frozen=True)
class TopicInfo:
    """A topic in a bag: its type, message count and offered QoS profiles."""

    name: str
    type_name: str
    message_count: int
    offered_qos: tuple[Qos, ...]


@dataclass(frozen=True)
class BagMessage:
    """One message read back: topic, type, receive time (ns) and the deserialised message."""

    topic: str
    type_name: str
    log_time_ns: int
    message: Any


class ClosedOnExit:
    """A resource that a ``with`` block closes however the block ends (its ``close()``)."""

    def close(self) -> None:
        raise NotImplementedError

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
