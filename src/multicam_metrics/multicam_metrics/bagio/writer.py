"""Writing the graph's rosbag2 / MCAP bag (docs/recording.md). No rclpy: the recorder node
hands this module serialised CDR bytes.

A rosbag2 directory (``metadata.yaml`` + ``<name>.mcap``, rosbag2 format version 9)
written by rosbags, every topic with its offered QoS profiles. For crash safety the open
chunk is closed whenever it holds ``chunk_bytes`` (256 KiB) or is ``flush_interval_s``
(0.5 s) old. A closed chunk is compressed and written, then the file flushed to the
operating system, on a thread of its own (:class:`~multicam_metrics.bags.chunks.
ChunkWorker`: zstd is off the caller's message loop), at most two closed chunks waiting;
:meth:`BagWriter.flush` (the recorder calls it from a timer) and :meth:`BagWriter.close`
wait until every closed chunk is on disk. After a SIGKILL the ``.mcap`` therefore holds
every message up to the last chunk written: at most half a second or 256 KiB, and the
chunks still waiting (at most two, ~1 MB of a graph bag), is lost
(:mod:`multicam_metrics.bags.torn` reads it back).

Every chunk carries its CRC-32, and a closed bag its data-section and summary CRCs
(:mod:`multicam_metrics.bags.checksums`), so a reader can tell a corrupt bag. A write
that fails (a full disk) raises :class:`BagWriteError`; the ``.mcap`` is then cut back to
its last complete chunk, a clean unclosed bag that reads back like one left by SIGKILL.
"""

from __future__ import annotations

import functools
import math
import os
import time
from collections.abc import Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Self

from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError, storage_mcap
from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

from multicam_common.files import format_bytes, write_failure
from multicam_common.units import NANOSECONDS_PER_SECOND
from multicam_metrics.bags import checksums
from multicam_metrics.bags.chunks import ChunkWorker
from multicam_metrics.bags.errors import BagError, BagExistsError, BagWriteError
from multicam_metrics.bags.types import TYPESTORE

ROSBAG2_VERSION = 9  # the format ROS 2 Jazzy's ros2 bag writes
CHUNK_BYTES = 256 * 1024
FLUSH_INTERVAL_S = 0.5
COMPRESSIONS = ("none", "zstd")
# zstd's level: -1 (a fast level) compresses a graph frame (~520 kB, mostly the cloud) in
# about 1.0-1.3 ms at a ratio of 2.57, where rosbags' default 3 takes 1.6-2.8 ms for 3.18
# (docs/performance.md); every zstd reader reads any level.
ZSTD_LEVEL = -1
ZSTD_LEVELS = (-7, 22)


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
        sec, nsec = divmod(int(ns), NANOSECONDS_PER_SECOND)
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
        BagWriteError: from :meth:`write`, :meth:`flush` and :meth:`close`, a write
            failed; the bag is then closed, cut back to its last complete chunk.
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
        self.kept: dict[str, int] = {}  # counts as of the last complete chunk on disk
        self.kept_bytes = 0  # the .mcap's size then
        self.chunks_flushed = 0
        self._writer = Writer(self.path, version=ROSBAG2_VERSION, storage_plugin=StoragePlugin.MCAP)
        if compression == "zstd":
            self._writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        self._connections: dict[str, Any] = {}
        self._chunk_opened_s: float | None = None
        self._chunks: ChunkWorker | None = None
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
        try:
            storage.bio.flush()  # the MCAP magic and header reach the disk at once
            self.kept_bytes = storage.bio.tell()
            crc = checksums.file_crc(storage.path, 0, self.kept_bytes)
        except OSError as error:
            self._writer.abort()
            raise BagError(self.path, f"cannot write {storage.path}: {error.strerror}") from error
        # Every byte of the file goes through the CRC from here on; chunks carry theirs.
        storage.bio = checksums.CrcFile(storage.bio, crc)
        self._chunks = ChunkWorker(storage, self.kept, self.kept_bytes)
        storage.close_chunk = self._submit_chunk  # (rosbags also calls it when a chunk is full)
        storage.close = functools.partial(self._close_storage, storage, storage.close)
        self._open = True
        return self

    def _submit_chunk(self) -> None:
        """Hand the open chunk to the chunk worker and open the next one.

        Raises:
            OSError: an earlier chunk could not be written.
        """
        storage = self._writer.storage
        chunk, storage.chunk = storage.chunk, checksums.empty_chunk()
        self._chunks.submit(chunk, self.counts)

    def _close_storage(self, storage: Any, close: Any, version: int, metadata: str) -> None:
        """The last chunk and every waiting one written, then rosbags' storage close (the
        summary), then the data-section and summary CRCs."""
        if storage.chunk.bio.tell():
            storage.close_chunk()
        self._chunks.drain()
        offset, crc = storage.bio.tell(), storage.bio.crc
        close(version, metadata)
        checksums.seal(storage.path, offset, crc)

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
        if type_name not in TYPESTORE.types:
            raise BagError(self.path, f"topic {topic}: unknown message type {type_name!r}")
        self._connections[topic] = self._writer.add_connection(
            topic, type_name, typestore=TYPESTORE, offered_qos_profiles=list(qos)
        )
        self.counts[topic] = 0

    def write(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> None:
        """Append one serialised (CDR) message of ``topic``, received at ``timestamp_ns``."""
        self._require_open()
        connection = self._connections.get(topic)
        if connection is None:
            raise BagError(self.path, f"topic {topic} was never added")
        try:
            self._writer.write(connection, int(timestamp_ns), data)
        except OSError as error:  # a full chunk was closed on the way, and could not be
            raise self._write_failed(error) from error
        self.counts[topic] += 1
        now = time.monotonic()
        if self._chunk_opened_s is None:
            self._chunk_opened_s = now
        storage = self._writer.storage
        if (
            storage.chunk.bio.tell() >= self.chunk_bytes
            or now - self._chunk_opened_s >= self.flush_interval_s
        ):
            self._close_chunk()

    def flush(self) -> None:
        """Close the open chunk (if it holds anything) and wait until every closed chunk
        is written and the file pushed to the OS."""
        self._require_open()
        self._close_chunk()
        try:
            self._chunks.drain()
        except OSError as error:
            raise self._write_failed(error) from error

    def _close_chunk(self) -> None:
        """Hand the open chunk (if it holds anything) to the chunk worker."""
        storage = self._writer.storage
        try:
            if storage.chunk.msgs:
                storage.close_chunk()
                self.chunks_flushed += 1
        except OSError as error:
            raise self._write_failed(error) from error
        self._chunk_opened_s = None

    def close(self) -> None:
        """Write the MCAP summary and metadata.yaml (idempotent)."""
        if not self._open:
            return
        self._open = False
        try:
            self._writer.close()
        except OSError as error:
            self._open = True
            raise self._write_failed(error) from error
        except (WriterError, ValueError) as error:
            raise BagError(self.path, f"could not close the bag: {error}") from error
        finally:
            self._chunks.stop()

    def _write_failed(self, error: OSError) -> BagWriteError:
        """Close the file without a summary and cut it back to its last complete chunk."""
        storage = self._writer.storage
        path = storage.path if storage is not None else self.path
        self._open = False
        if self._chunks is not None:  # what the file holds up to its last complete chunk
            self._chunks.stop()
            self.kept, self.kept_bytes = self._chunks.kept, self._chunks.kept_bytes
        if storage is not None:
            try:
                storage.bio.close()  # (its buffer cannot be written either)
            except OSError:
                pass
            self._writer.storage = None
        try:
            os.truncate(path, self.kept_bytes)
        except OSError:
            pass
        reason = write_failure(error, path)
        problem = (
            f"{reason}: cannot write {path.name}; it keeps {format_bytes(self.kept_bytes)} "
            f"({sum(self.kept.values())} messages) up to its last complete chunk, not closed"
        )
        return BagWriteError(self.path, problem, error, reason, dict(self.kept), self.kept_bytes)

    def _require_open(self) -> None:
        if not self._open:
            raise BagError(self.path, "the bag is not open")
