"""Recovering a torn MCAP file: one left without its summary by a crash (SIGKILL, power).

The writer closes a chunk at least every half second (:mod:`multicam_metrics.bags.writer`),
so a torn file holds complete chunks followed by at most one partial record. This module
walks the records from the magic, keeps every complete chunk (CRC-checked) and ignores the
trailing bytes; :func:`mcap_layout` tells an indexed file from a torn one. mcap's own
reader needs the summary, which is why the record walk is written here.

The same walker recovers a damaged file (:class:`TornMcap` with ``recover=True``): a
chunk that fails its CRC or does not decompress is skipped and listed in ``bad_chunks``
(its byte offset, its messages' receive times when an index gives them, and why). Given
the chunk spans of a summary that passed its CRC, it reads exactly those chunks, so a
damaged record header cannot hide the chunks after it.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk
from rosbags.interfaces import Qos
from rosbags.rosbag2 import ReaderError
from rosbags.rosbag2.metadata import parse_qos

from multicam_metrics.bags.errors import BagCorruptError
from multicam_metrics.bags.types import TopicInfo

MCAP_MAGIC = b"\x89MCAP0\r\n"
_OPCODES = frozenset(int(opcode) for opcode in Opcode)
RECORD_HEADER_BYTES = 9  # opcode (1) + length (8)


@dataclass(frozen=True)
class McapLayout:
    """How an .mcap file is laid out: what ``ros2 bag`` and Foxglove need to open it.

    Attributes:
        chunks: complete chunks in the file.
        compressions: the chunks' compression (``zstd``, ``none``, ...).
        schema_encodings: the schemas' encodings (``ros2msg`` for ROS 2 types).
        indexed: the file ends in a summary with chunk indexes (written at close); a
            file without one is read record by record.
    """

    chunks: int
    compressions: tuple[str, ...]
    schema_encodings: tuple[str, ...]
    indexed: bool


def mcap_layout(path: Path | str) -> McapLayout:
    """The :class:`McapLayout` of one .mcap file, from its summary or, if it has none
    (left by a crash), from its complete chunks.

    Raises:
        BagCorruptError: not an MCAP file, or an unreadable chunk.
    """
    path = Path(path)
    try:
        with path.open("rb") as stream:
            summary = make_reader(stream).get_summary()
    except (McapError, ValueError, EOFError, struct.error, IndexError):
        summary = None  # no summary (torn): read it record by record below
    except OSError as error:
        raise BagCorruptError(path, f"cannot read: {error}") from error
    if summary is not None and summary.chunk_indexes:
        return McapLayout(
            chunks=len(summary.chunk_indexes),
            compressions=tuple(sorted({c.compression or "none" for c in summary.chunk_indexes})),
            schema_encodings=tuple(sorted({s.encoding for s in summary.schemas.values()})),
            indexed=True,
        )
    partial = TornMcap(path, recover=True)
    partial.scan()
    return McapLayout(
        chunks=partial.chunk_count,
        compressions=tuple(sorted(partial.chunk_compressions)),
        schema_encodings=tuple(sorted({s.encoding for s in partial.schemas.values()})),
        indexed=False,
    )


@dataclass(frozen=True)
class BadChunk:
    """A chunk that could not be read: where it is, what it held (if known) and why."""

    offset: int
    problem: str
    log_times_ns: tuple[int, int] | None = None  # first and last receive time, from an index


@dataclass(frozen=True)
class ChunkSpan:
    """Where a chunk record is (its opcode) and how long it is, with its receive times."""

    offset: int
    length: int  # the whole record: opcode, length and body
    log_times_ns: tuple[int, int] | None = None


class TornMcap:
    """An MCAP file read record by record, complete chunks only (see the module docstring).

    Args:
        path: the .mcap file.
        spans: the chunks to read (a summary's chunk index); None: walk the records.
        recover: skip a chunk that cannot be read (``bad_chunks``) instead of raising.
        summary: a summary that passed its CRC: its schemas and channels are known up
            front, so a lost first chunk (where the writer puts them) loses only itself.
    """

    def __init__(
        self,
        path: Path,
        spans: list[ChunkSpan] | None = None,
        recover: bool = False,
        summary: Any = None,
    ) -> None:
        self.path = path
        self.spans = spans
        self.recover = recover
        self.bad_chunks: list[BadChunk] = []
        self.message_count = 0
        self.chunk_count = 0
        self.trailing_bytes = 0
        self.first_log_ns = 0
        self.last_log_ns = 0
        self.chunk_compressions: set[str] = set()
        self._chunk_offsets: list[tuple[int, int]] = []
        self._schemas: dict[int, Schema] = dict(summary.schemas) if summary else {}
        self._channels: dict[int, Channel] = dict(summary.channels) if summary else {}

    def scan(self) -> dict[str, TopicInfo]:
        """Find the complete chunks, channels and message counts."""
        counts: dict[int, int] = {}
        with self.path.open("rb") as stream:
            magic = stream.read(len(MCAP_MAGIC))
            if magic != MCAP_MAGIC[: len(magic)]:  # a shorter file is just torn early
                raise BagCorruptError(self.path, "not an MCAP file (bad magic)")
            for span in self.spans if self.spans is not None else self._walk(stream):
                stream.seek(span.offset + RECORD_HEADER_BYTES)
                body = stream.read(span.length - RECORD_HEADER_BYTES)
                try:
                    records = self._chunk_records(body, span.offset)
                except BagCorruptError as error:
                    if not self.recover:
                        raise
                    self.bad_chunks.append(BadChunk(span.offset, error.problem, span.log_times_ns))
                    continue
                for record in records:
                    if isinstance(record, Message):
                        counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                        self.message_count += 1
                        self._note_log_time(record.log_time)
                self._chunk_offsets.append((span.offset + RECORD_HEADER_BYTES, len(body)))
                self.chunk_count += 1
        topics: dict[str, TopicInfo] = {}
        for channel_id, channel in self._channels.items():
            schema = self._schemas.get(channel.schema_id)
            type_name = schema.name if schema else channel.topic
            topics[channel.topic] = TopicInfo(
                channel.topic, type_name, counts.get(channel_id, 0), _channel_qos(channel)
            )
        return topics

    def _walk(self, stream: Any) -> Iterator[ChunkSpan]:
        """The chunk records from the magic on, up to DataEnd or the first record that
        does not fit (the torn end; ``trailing_bytes``)."""
        size = self.path.stat().st_size
        offset = len(MCAP_MAGIC)
        while offset + RECORD_HEADER_BYTES <= size:
            stream.seek(offset)
            header = stream.read(RECORD_HEADER_BYTES)
            opcode, length = header[0], int.from_bytes(header[1:], "little")
            end = offset + RECORD_HEADER_BYTES + length
            if end > size or opcode == Opcode.DATA_END or opcode not in _OPCODES:
                break
            if opcode == Opcode.CHUNK:
                yield ChunkSpan(offset, end - offset)
            offset = end
        self.trailing_bytes = size - offset

    @property
    def schemas(self) -> dict[int, Schema]:
        """Schema id -> schema, of the chunks read so far."""
        return self._schemas

    def _note_log_time(self, log_ns: int) -> None:
        if self.message_count == 1:
            self.first_log_ns = self.last_log_ns = log_ns
        self.first_log_ns = min(self.first_log_ns, log_ns)
        self.last_log_ns = max(self.last_log_ns, log_ns)

    def messages(self, wanted: set[str] | None) -> Iterator[tuple[str, str, int, bytes]]:
        """(topic, type, log time, CDR bytes) of every message in the complete chunks."""
        with self.path.open("rb") as stream:
            for offset, length in self._chunk_offsets:
                stream.seek(offset)
                for record in self._chunk_records(stream.read(length), offset):
                    if not isinstance(record, Message):
                        continue
                    channel = self._channels[record.channel_id]
                    if wanted is None or channel.topic in wanted:
                        schema = self._schemas.get(channel.schema_id)
                        yield (
                            channel.topic,
                            schema.name if schema else "",
                            record.log_time,
                            record.data,
                        )

    def _chunk_records(self, body: bytes, offset: int) -> list[Any]:
        try:
            chunk = Chunk.read(ReadDataStream(_Bytes(body)))
            records = breakup_chunk(chunk, validate_crc=True)
            self.chunk_compressions.add(chunk.compression or "none")
        except Exception as error:  # a CRC mismatch, or whatever damaged bytes make zstd
            # or the record parser raise (McapError, ZstdError, ValueError, struct.error ...)
            raise BagCorruptError(
                self.path, f"chunk at byte {offset} is unreadable: {error}"
            ) from error
        for record in records:
            if isinstance(record, Schema):
                self._schemas[record.id] = record
            elif isinstance(record, Channel):
                self._channels[record.id] = record
            elif isinstance(record, Message) and record.channel_id not in self._channels:
                raise BagCorruptError(
                    self.path, f"chunk at byte {offset}: message of unknown channel"
                )
        return records


class _Bytes:
    """A minimal read()-able view of a bytes object for mcap's ReadDataStream."""

    def __init__(self, data: bytes) -> None:
        self._data = memoryview(data)
        self._position = 0

    def read(self, size: int) -> bytes:
        chunk = self._data[self._position : self._position + size]
        self._position += len(chunk)
        return bytes(chunk)


def _channel_qos(channel: Channel) -> tuple[Qos, ...]:
    text = channel.metadata.get("offered_qos_profiles", "")
    try:
        return tuple(parse_qos(text)) if text else ()
    except ReaderError:
        return ()
