"""Reading a rosbag2 bag back, closed or left unfinished by a crash (docs/recording.md).

A closed bag is read by rosbags through its metadata. A bag left by SIGKILL (no
``metadata.yaml``, no MCAP summary) is read record by record up to the last complete
chunk (:mod:`multicam_metrics.bagio.torn`); it is flagged ``complete=False`` with the
warning "bag was not closed". Messages are deserialised from CDR with the rosbags type
store (ROS 2 Jazzy types). No rclpy import.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Self

from rosbags.rosbag2 import Reader, ReaderError

from multicam_metrics.bagio.errors import BagCorruptError, BagNotFoundError
from multicam_metrics.bagio.torn import TornMcap
from multicam_metrics.bagio.types import TYPESTORE, BagMessage, TopicInfo

NOT_CLOSED = "bag was not closed"


class BagReader:
    """Read a rosbag2 bag, closed or left unfinished by a crash; use as a context manager.

    Attributes:
        complete: False if the bag was not closed (read up to its last complete chunk).
        warnings: what was odd about the bag (e.g. "bag was not closed ...").
        topics: name -> :class:`TopicInfo`.
        start_ns, end_ns: receive time of the first and (closed: just after) the last
            message, 0 if there is none.
        mcap_files: the bag's .mcap files.

    Raises:
        BagNotFoundError: no bag at ``path``.
        BagCorruptError: the files are not a readable bag.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.warnings: list[str] = []
        self.topics: dict[str, TopicInfo] = {}
        self.complete = False
        self.start_ns = 0
        self.end_ns = 0
        self.mcap_files: list[Path] = []
        self._reader: Reader | None = None
        self._partial: TornMcap | None = None

    def __enter__(self) -> Self:
        if not self.path.is_dir():
            raise BagNotFoundError(self.path, "no such bag directory")
        if (self.path / "metadata.yaml").exists():
            self._open_closed_bag()
        else:
            self._open_partial_bag()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._reader is not None:
            self._reader.close()
            self._reader = None

    @property
    def message_count(self) -> int:
        """Messages in the bag (a torn bag: in its complete chunks)."""
        return sum(info.message_count for info in self.topics.values())

    def messages(self, topic_names: Sequence[str] | None = None) -> Iterator[BagMessage]:
        """Every message (of ``topic_names`` if given), deserialised, in file order."""
        for topic, type_name, timestamp, raw in self.raw_messages(topic_names):
            yield self.decode(topic, type_name, timestamp, raw)

    def raw_messages(
        self, topic_names: Sequence[str] | None = None
    ) -> Iterator[tuple[str, str, int, bytes]]:
        """``(topic, type, receive time ns, CDR bytes)`` of every message, as recorded."""
        wanted = None if topic_names is None else set(topic_names)
        if self._reader is not None:
            connections = [
                c for c in self._reader.connections if wanted is None or c.topic in wanted
            ]
            try:
                for connection, timestamp, raw in self._reader.messages(connections=connections):
                    yield connection.topic, connection.msgtype, int(timestamp), bytes(raw)
            except ReaderError as error:
                raise BagCorruptError(self.path, f"unreadable message: {error}") from error
        elif self._partial is not None:
            yield from self._partial.messages(wanted)

    # ---- internals ---------------------------------------------------------------------
    def _open_closed_bag(self) -> None:
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except (ReaderError, OSError, KeyError, ValueError) as error:
            raise BagCorruptError(self.path, f"not a readable rosbag2 bag: {error}") from error
        self.complete = True
        self.mcap_files = sorted(self.path.glob("*.mcap"))
        if self._reader.message_count:
            self.start_ns, self.end_ns = self._reader.start_time, self._reader.end_time
        for connection in self._reader.connections:
            info = self.topics.get(connection.topic)
            count = connection.msgcount + (info.message_count if info else 0)
            qos = tuple(getattr(connection.ext, "offered_qos_profiles", ()) or ())
            self.topics[connection.topic] = TopicInfo(
                connection.topic, connection.msgtype, count, qos
            )

    def _open_partial_bag(self) -> None:
        files = sorted(self.path.glob("*.mcap"))
        if not files:
            raise BagNotFoundError(self.path, "neither metadata.yaml nor an .mcap file")
        if len(files) > 1:
            raise BagCorruptError(self.path, f"no metadata.yaml and {len(files)} .mcap files")
        self._partial = TornMcap(files[0])
        self.topics = self._partial.scan()
        self.complete = False
        self.mcap_files = files
        self.start_ns, self.end_ns = self._partial.first_log_ns, self._partial.last_log_ns
        self.warnings.append(
            f"{NOT_CLOSED}: {self.path} has no metadata.yaml; read {self._partial.message_count} "
            f"messages in {self._partial.chunk_count} complete chunks, "
            f"{self._partial.trailing_bytes} trailing bytes ignored"
        )

    def decode(
        self, topic: str, type_name: str, timestamp: int, raw: bytes | memoryview
    ) -> BagMessage:
        """One raw message (:meth:`raw_messages`) deserialised.

        Raises:
            BagCorruptError: the bytes are not a ``type_name`` (names the topic).
        """
        try:
            message = TYPESTORE.deserialize_cdr(raw, type_name)
        except Exception as error:  # rosbags raises several kinds on bad CDR
            raise BagCorruptError(
                self.path, f"topic {topic}: cannot deserialise {type_name}: {error}"
            ) from error
        return BagMessage(topic, type_name, int(timestamp), message)
