"""Reading a rosbag2 bag back, closed, left unfinished by a crash, or damaged (docs/recording.md).

A closed bag is read by rosbags through its metadata, once its data-section and summary
CRCs check out (:mod:`multicam_metrics.bags.checksums`; rosbags checks each chunk's CRC
as it decompresses it). Every other bag is read chunk by chunk by the record walker of
:mod:`multicam_metrics.bags.torn`, which skips what it cannot read, and is flagged
``complete=False`` with a warning that says why:

- no ``metadata.yaml`` (left by SIGKILL): "bag was not closed", up to its last chunk;
- ``metadata.yaml`` but an ``.mcap`` without its summary (truncated): the same;
- a CRC that fails: "bag is damaged", every chunk that passes its CRC is read (through
  the summary's chunk index when the summary itself passes) and each one that fails
  is named with the receive times of the messages it held.

Messages are deserialised from CDR with the rosbags type store (ROS 2 Jazzy types). No
rclpy import.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from mcap.reader import make_reader
from rosbags.rosbag2 import Reader, ReaderError

from multicam_metrics.bags import checksums
from multicam_metrics.bags.errors import BagCorruptError, BagNotFoundError
from multicam_metrics.bags.torn import ChunkSpan, TornMcap
from multicam_metrics.bags.types import TYPESTORE, BagMessage, TopicInfo

NOT_CLOSED = "bag was not closed"
DAMAGED = "bag is damaged"


class BagReader:
    """Read a rosbag2 bag, closed or left unfinished by a crash; use as a context manager.

    Attributes:
        complete: False if the bag was not closed or is damaged (read chunk by chunk).
        damaged: a CRC failed or a chunk could not be read (``warnings`` say which).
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
        self.damaged = False
        self.start_ns = 0
        self.end_ns = 0
        self.mcap_files: list[Path] = []
        self._reader: Reader | None = None
        self._partial: TornMcap | None = None

    def __enter__(self) -> Self:
        if not self.path.is_dir():
            raise BagNotFoundError(self.path, "no such bag directory")
        if not (self.path / "metadata.yaml").exists():
            self._open_partial_bag(f"{self.path} has no metadata.yaml")
            return self
        self.mcap_files = sorted(self.path.glob("*.mcap"))
        problems = [
            (mcap, problem)
            for mcap in self.mcap_files
            for problem in checksums.verify(mcap).problems()
        ]
        if problems:
            self._open_damaged_bag(problems)
            return self
        try:
            self._open_closed_bag()
        except BagCorruptError as error:
            if not self.mcap_files:
                raise
            self._open_partial_bag(f"{self.path} has a metadata.yaml, but {error.problem}")
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def close(self) -> None:
        """Close the rosbags reader, if one is open (idempotent)."""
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
            except Exception as error:  # ReaderError, or what a damaged chunk makes zstd raise
                raise BagCorruptError(self.path, f"unreadable message: {error}") from error
        elif self._partial is not None:
            yield from self._partial.messages(wanted)

    # ---- internals ---------------------------------------------------------------------
    def _open_closed_bag(self) -> None:
        try:
            reader = Reader(self.path)
            reader.open()
        except (ReaderError, OSError, KeyError, ValueError) as error:
            raise BagCorruptError(self.path, f"not a readable rosbag2 bag: {error}") from error
        self._reader = reader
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

    def _open_partial_bag(self, why: str) -> None:
        files = sorted(self.path.glob("*.mcap"))
        if not files:
            raise BagNotFoundError(self.path, "neither metadata.yaml nor an .mcap file")
        if len(files) > 1:
            raise BagCorruptError(self.path, f"{why} and {len(files)} .mcap files")
        self._scan(TornMcap(files[0], recover=True), files)
        partial = self._partial
        self.warnings.append(
            f"{NOT_CLOSED}: {why}; read {partial.message_count} messages in "
            f"{partial.chunk_count} complete chunks, {partial.trailing_bytes} trailing bytes "
            "ignored" + self._bad_chunks_text()
        )

    def _open_damaged_bag(self, problems: list[tuple[Path, str]]) -> None:
        if len(self.mcap_files) > 1:
            what = "; ".join(f"{mcap.name}: {problem}" for mcap, problem in problems)
            raise BagCorruptError(self.path, f"{DAMAGED}: {what}")
        mcap = self.mcap_files[0]
        summary = None
        if not any("summary" in problem for _, problem in problems):
            summary = _summary(mcap)
        spans = _chunk_spans(summary)
        self._scan(TornMcap(mcap, spans, recover=True, summary=summary), self.mcap_files)
        self.damaged = True
        how = "through its chunk index" if spans is not None else "record by record"
        self.warnings.append(
            f"{DAMAGED}: {mcap.name}: {'; '.join(p for _, p in problems)}; read {how}: "
            f"{self._partial.message_count} messages in {self._partial.chunk_count} chunks "
            "that pass their CRC" + self._bad_chunks_text()
        )

    def _scan(self, partial: TornMcap, files: list[Path]) -> None:
        self._partial = partial
        self.topics = partial.scan()
        self.complete = False
        self.damaged = self.damaged or bool(partial.bad_chunks)
        self.mcap_files = files
        self.start_ns, self.end_ns = partial.first_log_ns, partial.last_log_ns

    def _bad_chunks_text(self) -> str:
        bad = self._partial.bad_chunks
        if not bad:
            return ""
        named = []
        for chunk in bad:
            when = ""
            if chunk.log_times_ns is not None and self.start_ns:
                first, last = ((t - self.start_ns) / 1e9 for t in chunk.log_times_ns)
                when = f" (messages received {first:.3f}-{last:.3f} s into the bag)"
            named.append(f"byte {chunk.offset}{when}: {chunk.problem}")
        return f"; {len(bad)} chunks skipped, unreadable: " + "; ".join(named)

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


def _summary(mcap: Path) -> Any:
    """The MCAP summary of ``mcap`` (None if it cannot be read)."""
    try:
        with mcap.open("rb") as stream:
            return make_reader(stream).get_summary()
    except Exception:  # a damaged summary: the caller walks the records instead
        return None


def _chunk_spans(summary: Any) -> list[ChunkSpan] | None:
    """The chunk spans of a summary's chunk index (None: no summary or no index)."""
    if summary is None or not summary.chunk_indexes:
        return None
    return [
        ChunkSpan(
            index.chunk_start_offset,
            index.chunk_length,
            (index.message_start_time, index.message_end_time),
        )
        for index in sorted(summary.chunk_indexes, key=lambda index: index.chunk_start_offset)
    ]
