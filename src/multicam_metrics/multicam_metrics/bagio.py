"""Bag io: write the graph's rosbag2 / MCAP bag, read a run back for offline evaluation.

No rclpy here: the recorder node hands this module serialised CDR bytes, and offline
evaluation reads a bag without a ROS install. Docs: docs/recording.md.

Writing (:class:`BagWriter`)
    A rosbag2 directory (``metadata.yaml`` + ``<name>.mcap``, rosbag2 format version 9)
    written by rosbags, every topic with its offered QoS profiles. For crash safety the
    open chunk is closed and the file flushed to the operating system whenever the chunk
    holds ``chunk_bytes`` (256 KiB) or is ``flush_interval_s`` (0.5 s) old, and on
    :meth:`BagWriter.flush` (the recorder calls it from a timer). After a SIGKILL the
    ``.mcap`` therefore holds every message up to the last closed chunk: at most half a
    second or 256 KiB is lost.

Reading (:class:`BagReader`, :func:`read_run`)
    A closed bag is read by rosbags through its metadata. A bag left by SIGKILL (no
    ``metadata.yaml``, no MCAP summary) is read record by record up to the last complete
    chunk; it is flagged ``complete=False`` with the warning "bag was not closed".
    Messages are deserialised from CDR with the rosbags type store (ROS 2 Jazzy types).

Errors are :class:`BagError` subclasses whose messages name the bag and what is wrong.
"""

from __future__ import annotations

import functools
import json
import math
import struct
import time
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import breakup_chunk
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError, storage_mcap
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode
from rosbags.rosbag2.metadata import parse_qos
from rosbags.typesys import Stores, get_typestore

from multicam_sim import topics

ROSBAG2_VERSION = 9  # the format ROS 2 Jazzy's ros2 bag writes
CHUNK_BYTES = 256 * 1024
FLUSH_INTERVAL_S = 0.5
COMPRESSIONS = ("none", "zstd")
# zstd's level: -1 (a fast level) compresses a graph frame (~520 kB, mostly the cloud) in
# about 1.0-1.3 ms at a ratio of 2.57, where rosbags' default 3 takes 1.6-2.8 ms for 3.18
# (docs/performance.md); every zstd reader reads any level.
ZSTD_LEVEL = -1
ZSTD_LEVELS = (-7, 22)
MCAP_MAGIC = b"\x89MCAP0\r\n"
RECORD_HEADER_BYTES = 9  # opcode (1) + length (8)
NOT_CLOSED = "bag was not closed"
REWARD_NAMES = ("coverage", "staleness", "tool", "jerk_penalty", "total")
MM_PER_M = 1000.0
_TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


class BagError(Exception):
    """A bag cannot be written or read; the message names the path and the problem."""

    def __init__(self, path: Path | str, problem: str) -> None:
        super().__init__(f"{path}: {problem}")
        self.path = Path(path)
        self.problem = problem


class BagExistsError(BagError):
    """The output directory exists already (a bag is never overwritten)."""


class BagNotFoundError(BagError):
    """There is no bag (directory, metadata.yaml or .mcap) at the path."""


class BagCorruptError(BagError):
    """The bag's files are not a readable rosbag2 / MCAP bag."""


class BagMissingTopicError(BagError):
    """A topic the run needs is not in the bag."""


# --- QoS ------------------------------------------------------------------------------------


def make_qos(
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "keep_last",
    depth: int = 10,
    deadline_ns: int = 0,
    lifespan_ns: int = 0,
    liveliness: str = "automatic",
    liveliness_lease_duration_ns: int = 0,
) -> Qos:
    """A rosbags QoS profile from policy names (``rclpy`` enum names, any case).

    Raises:
        ValueError: an unknown policy name.
    """

    def member(enum: Any, name: str) -> Any:
        try:
            return enum.__members__[name.upper()]
        except KeyError:
            raise ValueError(f"unknown {enum.__name__} {name!r}") from None

    def duration(ns: int) -> QosTime:
        sec, nsec = divmod(int(ns), 1_000_000_000)
        return QosTime(sec=sec, nsec=nsec)

    return Qos(
        history=member(QosHistory, history),
        depth=int(depth),
        reliability=member(QosReliability, reliability),
        durability=member(QosDurability, durability),
        deadline=duration(deadline_ns),
        lifespan=duration(lifespan_ns),
        liveliness=member(QosLiveliness, liveliness),
        liveliness_lease_duration=duration(liveliness_lease_duration_ns),
        avoid_ros_namespace_conventions=False,
    )


# --- writing --------------------------------------------------------------------------------


class BagWriter:
    """Write a rosbag2 MCAP bag of serialised messages; use as a context manager.

    Args:
        path: the bag directory to create (must not exist).
        compression: ``none`` or ``zstd`` (per chunk; ``ros2 bag`` and Foxglove read both).
        compression_level: zstd's level, :data:`ZSTD_LEVELS` (higher: smaller, slower).
        chunk_bytes: close the open chunk once it holds this many bytes.
        flush_interval_s: close the open chunk once it is this old (wall time).

    Raises:
        BagExistsError: ``path`` exists.
        BagError: a bad argument, or the rosbags MCAP writer lacks the chunk interface
            the flush policy uses (pinned rosbags version changed).
    """

    def __init__(
        self,
        path: Path | str,
        *,
        compression: str = "none",
        compression_level: int = ZSTD_LEVEL,
        chunk_bytes: int = CHUNK_BYTES,
        flush_interval_s: float = FLUSH_INTERVAL_S,
    ) -> None:
        self.path = Path(path)
        if compression not in COMPRESSIONS:
            raise BagError(
                self.path, f"compression must be one of {COMPRESSIONS}, got {compression!r}"
            )
        low, high = ZSTD_LEVELS
        if not low <= compression_level <= high:
            raise BagError(
                self.path, f"compression level must be in [{low}, {high}], got {compression_level}"
            )
        if chunk_bytes < 1 or not math.isfinite(flush_interval_s) or flush_interval_s <= 0:
            raise BagError(self.path, "chunk_bytes must be >= 1 and flush_interval_s > 0")
        if self.path.exists():
            raise BagExistsError(self.path, "exists already; a bag is never overwritten")
        self.compression = compression
        self.compression_level = compression_level
        self.chunk_bytes = chunk_bytes
        self.flush_interval_s = flush_interval_s
        self.counts: dict[str, int] = {}
        self.chunks_flushed = 0
        self._writer = Writer(self.path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._connections: dict[str, Any] = {}
        self._chunk_opened_s: float | None = None
        self._open = False

    def open(self) -> BagWriter:
        """Create the directory and the .mcap file."""
        try:
            self._writer.open()
        except WriterError as error:
            raise BagExistsError(self.path, str(error)) from error
        storage = self._writer.storage
        interface = ("chunk", "close_chunk", "bio", "compressor")
        if not all(hasattr(storage, name) for name in interface):
            self._writer.abort()
            raise BagError(
                self.path, "the rosbags MCAP writer has no chunk interface (rosbags version?)"
            )
        if self.compression == "zstd":  # rosbags compresses at zstd's default level, 3
            storage.compressor = functools.partial(
                storage_mcap.zstd.compress, level=self.compression_level
            )
        storage.bio.flush()  # the MCAP magic and header reach the disk at once
        self._open = True
        return self

    def __enter__(self) -> Self:
        return self.open()

    @property
    def is_open(self) -> bool:
        """True between :meth:`open` and :meth:`close`."""
        return self._open

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def add_topic(self, topic: str, type_name: str, qos: Sequence[Qos] = ()) -> None:
        """Declare ``topic`` of ROS type ``type_name`` (``pkg/msg/Name``) with its offered QoS.

        Raises:
            BagError: the bag is not open, the topic was added already or the type is unknown.
        """
        self._require_open()
        if topic in self._connections:
            raise BagError(self.path, f"topic {topic} was added already")
        if type_name not in _TYPESTORE.types:
            raise BagError(self.path, f"topic {topic}: unknown message type {type_name!r}")
        self._connections[topic] = self._writer.add_connection(
            topic, type_name, typestore=_TYPESTORE, offered_qos_profiles=list(qos)
        )
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialised (CDR) message of ``topic``, received at ``timestamp_ns``."""
        self._require_open()
        connection = self._connections.get(topic)
        if connection is None:
            raise BagError(self.path, f"topic {topic} was never added")
        self._writer.write(connection, int(timestamp_ns), data)
        self.counts[topic] += 1
        now = time.monotonic()
        if self._chunk_opened_s is None:
            self._chunk_opened_s = now
        storage = self._writer.storage
        if (
            storage.chunk.bio.tell() >= self.chunk_bytes
            or now - self._chunk_opened_s >= self.flush_interval_s
        ):
            self.flush()

    def flush(self) -> None:
        """Close the open chunk (if it holds anything) and push the file to the OS."""
        self._require_open()
        storage = self._writer.storage
        if storage.chunk.msgs:
            storage.close_chunk()
            self.chunks_flushed += 1
        storage.bio.flush()
        self._chunk_opened_s = None

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml (idempotent)."""
        if not self._open:
            return
        self._open = False
        try:
            self._writer.close()
        except (WriterError, OSError) as error:
            raise BagError(self.path, f"could not close the bag: {error}") from error

    def _require_open(self) -> None:
        if not self._open:
            raise BagError(self.path, "the bag is not open")


# --- reading --------------------------------------------------------------------------------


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
        self._partial: _PartialMcap | None = None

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
            yield self._decode(topic, type_name, timestamp, raw)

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
        self._partial = _PartialMcap(files[0])
        self.topics = self._partial.scan()
        self.complete = False
        self.mcap_files = files
        self.start_ns, self.end_ns = self._partial.first_log_ns, self._partial.last_log_ns
        self.warnings.append(
            f"{NOT_CLOSED}: {self.path} has no metadata.yaml; read {self._partial.message_count} "
            f"messages in {self._partial.chunk_count} complete chunks, "
            f"{self._partial.trailing_bytes} trailing bytes ignored"
        )

    def _decode(
        self, topic: str, type_name: str, timestamp: int, raw: bytes | memoryview
    ) -> BagMessage:
        try:
            message = _TYPESTORE.deserialize_cdr(raw, type_name)
        except Exception as error:  # rosbags raises several kinds on bad CDR
            raise BagCorruptError(
                self.path, f"topic {topic}: cannot deserialise {type_name}: {error}"
            ) from error
        return BagMessage(topic, type_name, int(timestamp), message)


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
    partial = _PartialMcap(path)
    partial.scan()
    return McapLayout(
        chunks=partial.chunk_count,
        compressions=tuple(sorted(partial.chunk_compressions)),
        schema_encodings=tuple(sorted({s.encoding for s in partial.schemas.values()})),
        indexed=False,
    )


class _PartialMcap:
    """An MCAP file without summary: read record by record, complete chunks only."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.message_count = 0
        self.chunk_count = 0
        self.trailing_bytes = 0
        self.first_log_ns = 0
        self.last_log_ns = 0
        self.chunk_compressions: set[str] = set()
        self._chunk_offsets: list[tuple[int, int]] = []
        self._schemas: dict[int, Schema] = {}
        self._channels: dict[int, Channel] = {}

    def scan(self) -> dict[str, TopicInfo]:
        """Find the complete chunks, channels and message counts."""
        counts: dict[int, int] = {}
        with self.path.open("rb") as stream:
            magic = stream.read(len(MCAP_MAGIC))
            if magic != MCAP_MAGIC[: len(magic)]:  # a shorter file is just torn early
                raise BagCorruptError(self.path, "not an MCAP file (bad magic)")
            size = self.path.stat().st_size
            offset = len(MCAP_MAGIC)
            while offset + RECORD_HEADER_BYTES <= size:
                stream.seek(offset)
                header = stream.read(RECORD_HEADER_BYTES)
                opcode, length = header[0], int.from_bytes(header[1:], "little")
                end = offset + RECORD_HEADER_BYTES + length
                if end > size or opcode == Opcode.DATA_END:
                    break
                if opcode == Opcode.CHUNK:
                    for record in self._chunk_records(stream.read(length), offset):
                        if isinstance(record, Message):
                            counts[record.channel_id] = counts.get(record.channel_id, 0) + 1
                            self.message_count += 1
                            self._note_log_time(record.log_time)
                    self._chunk_offsets.append((offset + RECORD_HEADER_BYTES, length))
                    self.chunk_count += 1
                offset = end
            self.trailing_bytes = size - offset
        topics: dict[str, TopicInfo] = {}
        for channel_id, channel in self._channels.items():
            schema = self._schemas.get(channel.schema_id)
            type_name = schema.name if schema else channel.topic
            topics[channel.topic] = TopicInfo(
                channel.topic, type_name, counts.get(channel_id, 0), _channel_qos(channel)
            )
        return topics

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
        except (McapError, ValueError, EOFError, IndexError) as error:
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


# --- the run record -------------------------------------------------------------------------


@dataclass
class RunRecord:
    """A recorded run, frame by frame (the same arrays as ``episode.EpisodeRecord``).

    Attributes:
        n_views: (T, 120, 160) uint8, cameras seeing each tissue point.
        tool_weight: (T, 120, 160) uint8, round(255 w) of the cloud's tool_weight w in
            [0, 1] (lossless: the sim publishes B / 255 as float32).
        camera_wall_mm: (T, 3, 2) wall coordinates in mm (from cameras/poses).
        actions: (T, 6) mm steps (dx1, dy1, ..., dy3) commanded *from* frame t (last row 0).
        reward: (T, 5) ``coverage, staleness, tool, jerk_penalty, total`` of frame t.
        tool_tip_mm: (T, 3).
        metrics_online: per frame the ``/multicam/metrics`` values (empty if not recorded).
        algorithm, seed, frames, config: from ``/multicam/episode/info``.
        dt_s: frame period (1 / fps).
        complete: the bag was closed properly.
        warnings: everything odd found while reading (missing frames, not closed, ...).
        topics: name -> :class:`TopicInfo` of every topic in the bag.
    """

    path: Path
    n_views: np.ndarray
    tool_weight: np.ndarray
    camera_wall_mm: np.ndarray
    actions: np.ndarray
    reward: np.ndarray
    tool_tip_mm: np.ndarray
    metrics_online: list[dict[str, float]]
    algorithm: str
    seed: int
    frames: int
    dt_s: float
    config: dict[str, Any]
    complete: bool
    warnings: list[str] = field(default_factory=list)
    topics: dict[str, TopicInfo] = field(default_factory=dict)

    @property
    def n_frames(self) -> int:
        """T, the number of frames read."""
        return int(self.n_views.shape[0])


REQUIRED_TOPICS = (topics.TISSUE_POINTS, topics.CAMERA_POSES)


def read_run(bag_dir: Path | str) -> RunRecord:
    """Read a run's per-frame arrays from a bag (closed, or partial after a crash).

    Frames are indexed by header stamp (frame = stamp * fps). T is the number of leading
    frames for which the tissue cloud and the camera poses are both present; anything
    missing after that is reported in ``warnings``.

    Raises:
        BagNotFoundError, BagCorruptError: see :class:`BagReader`.
        BagMissingTopicError: the tissue cloud or camera poses are not in the bag.
    """
    with BagReader(bag_dir) as bag:
        missing = [name for name in REQUIRED_TOPICS if bag.topics.get(name, None) is None]
        if missing:
            raise BagMissingTopicError(
                bag.path, f"no {', '.join(missing)} (topics: {sorted(bag.topics)})"
            )
        info, warnings = episode_info(bag)
        fps = float(info.get("fps") or info.get("config", {}).get("fps") or 30.0)
        frames = _FrameTables(fps)
        for item in bag.messages([name for name in _RUN_TOPICS if name in bag.topics]):
            frames.add(item.topic, item.message)
        record = frames.build(bag.path, info, fps, bag.complete, [*bag.warnings, *warnings])
        record.topics = dict(bag.topics)
        return record


_CMD_TOPICS = {topics.camera_cmd(i): i for i in topics.CAMERA_IDS}
_RUN_TOPICS = (
    topics.TISSUE_POINTS,
    topics.CAMERA_POSES,
    topics.TOOL_POSE,
    topics.REWARD,
    topics.METRICS,
    *_CMD_TOPICS,
)


def episode_info(bag: BagReader) -> tuple[dict[str, Any], list[str]]:
    """The bag's ``/multicam/episode/info`` JSON ({} and a warning if absent).

    Raises:
        BagCorruptError: the message is not a JSON object.
    """
    if topics.EPISODE_INFO not in bag.topics:
        return {}, [f"no {topics.EPISODE_INFO} in the bag: algorithm and seed unknown"]
    for item in bag.messages([topics.EPISODE_INFO]):
        try:
            info = json.loads(item.message.data)
        except json.JSONDecodeError as error:
            raise BagCorruptError(
                bag.path, f"{topics.EPISODE_INFO} is not JSON: {error}"
            ) from error
        if not isinstance(info, dict):
            raise BagCorruptError(bag.path, f"{topics.EPISODE_INFO} is not a JSON object")
        return info, []
    return {}, [f"{topics.EPISODE_INFO} holds no message: algorithm and seed unknown"]


def _stamp_frame(header: Any, fps: float) -> int:
    nanoseconds = int(header.stamp.sec) * 1_000_000_000 + int(header.stamp.nanosec)
    return stamp_frame(nanoseconds, fps)


def stamp_frame(stamp_ns: int, fps: float) -> int:
    """The frame whose header stamp (sim time, ns) is ``stamp_ns``: frame = stamp x fps."""
    return round(stamp_ns * fps / 1_000_000_000)


def header_stamp_ns(topic: str, raw: bytes) -> int:
    """The header stamp (ns) of a serialised message that starts with a std_msgs/Header.

    Read from the CDR bytes (4 bytes encapsulation, then int32 sec, uint32 nanosec), so
    a 460 kB cloud need not be decoded to learn its frame.

    Raises:
        ValueError: too short, or not CDR (the message names the topic).
    """
    if len(raw) < 12 or raw[0] != 0 or raw[1] not in (0, 1):
        raise ValueError(f"{topic}: not a CDR message with a header ({len(raw)} bytes)")
    sec, nanosec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
    return sec * 1_000_000_000 + nanosec


def _cloud_fields(message: Any) -> np.ndarray:
    """The cloud's (H, W) structured array, from its own field list (float32 fields)."""
    names = [f.name for f in message.fields]
    offsets = [int(f.offset) for f in message.fields]
    if any(int(f.datatype) != 7 for f in message.fields):  # PointField.FLOAT32
        raise ValueError("tissue cloud fields must be float32")
    layout = {"names": names, "formats": ["<f4"] * len(names), "offsets": offsets}
    dtype = np.dtype({**layout, "itemsize": int(message.point_step)})
    data = np.asarray(message.data, dtype=np.uint8)
    return np.frombuffer(data.tobytes(), dtype=dtype).reshape(
        int(message.height), int(message.width)
    )


class _FrameTables:
    """Per-topic frame -> value tables, assembled into a :class:`RunRecord`."""

    def __init__(self, fps: float) -> None:
        self.fps = fps
        self.n_views: dict[int, np.ndarray] = {}
        self.tool_weight: dict[int, np.ndarray] = {}
        self.wall_mm: dict[int, np.ndarray] = {}
        self.tool_tip_mm: dict[int, np.ndarray] = {}
        self.reward: dict[int, np.ndarray] = {}
        self.metrics: dict[int, dict[str, float]] = {}
        self.actions: dict[int, np.ndarray] = {}
        self.problems: list[str] = []

    def add(self, topic: str, message: Any) -> None:
        frame = _stamp_frame(message.header, self.fps)
        if topic == topics.TISSUE_POINTS:
            cloud = _cloud_fields(message)
            self.n_views[frame] = np.rint(cloud["n_views"]).astype(np.uint8)
            self.tool_weight[frame] = np.rint(
                255.0 * np.clip(cloud["tool_weight"], 0.0, 1.0)
            ).astype(np.uint8)
        elif topic == topics.CAMERA_POSES:
            wall = [[p.position.x, p.position.y] for p in message.poses]
            self.wall_mm[frame] = np.round(np.asarray(wall, dtype=np.float64) * MM_PER_M, 6) + 0.0
        elif topic == topics.TOOL_POSE:
            p = message.pose.position
            self.tool_tip_mm[frame] = np.round(np.array([p.x, p.y, p.z]) * MM_PER_M, 6) + 0.0
        elif topic == topics.REWARD:
            values = dict(zip(message.name, message.position, strict=False))
            missing = [name for name in REWARD_NAMES if name not in values]
            if missing:
                self.problems.append(f"reward of frame {frame} lacks {missing}")
            self.reward[frame] = np.array([values.get(name, np.nan) for name in REWARD_NAMES])
        elif topic == topics.METRICS:
            self.metrics[frame] = {
                str(n): float(v) for n, v in zip(message.name, message.position, strict=False)
            }
        elif topic in _CMD_TOPICS:
            row = self.actions.setdefault(frame, np.zeros(6))
            camera = _CMD_TOPICS[topic]
            v = message.vector
            row[2 * camera - 2 : 2 * camera] = np.round(np.array([v.x, v.y]) * MM_PER_M, 6) + 0.0

    def build(
        self, path: Path, info: Mapping[str, Any], fps: float, complete: bool, warnings: list[str]
    ) -> RunRecord:
        count = 0
        while count in self.n_views and count in self.wall_mm:
            count += 1
        for name, table in (("tissue cloud", self.n_views), ("camera poses", self.wall_mm)):
            extra = sorted(t for t in table if t >= count)
            if extra:
                warnings.append(
                    f"{name}: frames {extra[0]}..{extra[-1]} dropped (after the {count} "
                    "complete ones)"
                )
        requested = int(info.get("frames") or 0)
        if requested and count != requested:
            warnings.append(f"the bag holds {count} of the episode's {requested} frames")
        frames = range(count)
        shape = next(iter(self.n_views.values())).shape if self.n_views else (0, 0)

        def stack(
            table: dict[int, np.ndarray], fill: np.ndarray, what: str, due: int = count
        ) -> np.ndarray:
            absent = [t for t in range(due) if t not in table]
            if table and absent:
                warnings.append(f"{what}: {len(absent)} of {count} frames missing (filled)")
            elif not table and count:
                warnings.append(f"{what}: not recorded (filled)")
            return np.stack([table.get(t, fill) for t in frames]) if count else fill[np.newaxis][:0]

        # No command is sent from the last frame: only the frames before it are due.
        actions = stack(self.actions, np.zeros(6), "actions", due=max(count - 1, 0))
        if count:
            actions[-1] = 0.0  # no action is taken from the last frame (EpisodeRecord's rule)
        return RunRecord(
            path=path,
            n_views=stack(self.n_views, np.zeros(shape, np.uint8), "n_views"),
            tool_weight=stack(self.tool_weight, np.zeros(shape, np.uint8), "tool_weight"),
            camera_wall_mm=stack(self.wall_mm, np.zeros((3, 2)), "camera poses"),
            actions=actions,
            reward=stack(self.reward, np.full(len(REWARD_NAMES), np.nan), "reward"),
            tool_tip_mm=stack(self.tool_tip_mm, np.full(3, np.nan), "tool pose"),
            metrics_online=[self.metrics.get(t, {}) for t in frames] if self.metrics else [],
            algorithm=str(info.get("algorithm", "unknown")),
            seed=int(info.get("seed", -1)),
            frames=requested or count,
            dt_s=1.0 / fps,
            config=dict(info.get("config", {})),
            complete=complete,
            warnings=warnings + self.problems,
        )
