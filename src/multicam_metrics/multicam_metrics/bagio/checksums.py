"""MCAP checksums: the CRC-32s the writer fills in and every reader checks (docs/recording.md).

rosbags' MCAP writer leaves every CRC at 0 ("not computed"), so nothing could tell a
corrupt bag from a good one. The bag writer (:mod:`multicam_metrics.bags.writer`) fills,
as the MCAP specification defines them:

- each Chunk's ``uncompressed_crc``: the CRC-32 of its records before compression
  (:func:`close_chunk`, which replaces rosbags' own chunk writer);
- DataEnd's ``data_section_crc``: every byte from the leading magic up to the DataEnd
  record, and the Footer's ``summary_crc``: every byte from the start of the summary up
  to the footer's ``summary_crc`` field (:func:`seal`, once the summary is written).

Readers check the chunk CRC as they decompress a chunk (rosbags and the record walker
of :mod:`~multicam_metrics.bags.torn` both do), and :func:`verify` checks the other two
of a closed bag. A CRC of 0 means "not recorded" (a bag from before, or another writer).
No rclpy import.
"""

from __future__ import annotations

import struct
import zlib
from collections import defaultdict
from dataclasses import dataclass
from io import BytesIO
from pathlib import Path
from typing import Any, BinaryIO

from rosbags.rosbag2.storage_mcap import (
    PendingChunk,
    write_record,
    write_string,
    write_uint16,
    write_uint32,
    write_uint64,
)

MAGIC_BYTES = 8
FOOTER_BYTES = 1 + 8 + 20  # opcode, length, summary_start, summary_offset_start, summary_crc
DATA_END_BYTES = 1 + 8 + 4  # opcode, length, data_section_crc
OPCODE_FOOTER, OPCODE_DATA_END, OPCODE_CHUNK = 0x02, 0x0F, 0x06
BLOCK_BYTES = 1 << 20


class CrcFile:
    """A write-only file that keeps the CRC-32 of everything written through it."""

    def __init__(self, raw: BinaryIO, crc: int = 0) -> None:
        self.raw = raw
        self.crc = crc

    def write(self, data: Any) -> int:
        self.crc = zlib.crc32(data, self.crc)
        return self.raw.write(data)

    def tell(self) -> int:
        return self.raw.tell()

    def flush(self) -> None:
        self.raw.flush()

    def close(self) -> None:
        self.raw.close()

    def fileno(self) -> int:
        return self.raw.fileno()


def file_crc(path: Path, start: int, end: int, crc: int = 0) -> int:
    """The CRC-32 of ``path``'s bytes ``[start, end)``, continuing from ``crc``."""
    with path.open("rb") as stream:
        stream.seek(start)
        remaining = end - start
        while remaining > 0:
            block = stream.read(min(BLOCK_BYTES, remaining))
            if not block:
                break
            crc = zlib.crc32(block, crc)
            remaining -= len(block)
    return crc


def close_chunk(storage: Any) -> None:
    """rosbags' ``McapWriter.close_chunk`` with the chunk's ``uncompressed_crc`` filled in.

    The same records in the same order (chunk, message indexes, and the chunk index kept
    for the summary); only the CRC field differs from rosbags' 0.
    """
    chunk, storage.chunk = storage.chunk, empty_chunk()
    write_chunk(storage, chunk)


def empty_chunk() -> Any:
    """A new open chunk for rosbags' MCAP storage (as rosbags makes one)."""
    return PendingChunk(2**63 - 1, 0, BytesIO(), defaultdict(list))


def write_chunk(storage: Any, chunk: Any) -> None:
    """Write one closed chunk (a rosbags ``PendingChunk``) to ``storage``'s file, as
    :func:`close_chunk` does: the chunk with its CRC, its message indexes, and its entry
    in the summary's chunk index."""
    uncompressed = chunk.bio.getvalue()
    record = BytesIO()
    write_uint64(record, chunk.message_start_time)
    write_uint64(record, chunk.message_end_time)
    write_uint64(record, len(uncompressed))
    write_uint32(record, zlib.crc32(uncompressed))
    compressed = storage.compressor(uncompressed)
    write_string(record, storage.compression)
    write_uint64(record, len(compressed))
    record.write(compressed)
    chunk_start = storage.bio.tell()
    write_record(storage.bio, OPCODE_CHUNK, record)
    chunk_end = storage.bio.tell()
    offsets = []
    for channel_id, messages in chunk.msgs.items():
        offsets.append((channel_id, storage.bio.tell()))
        index = BytesIO()
        write_uint16(index, channel_id)
        write_uint32(index, len(messages) * 16)
        for timestamp, offset in messages:
            write_uint64(index, timestamp)
            write_uint64(index, offset)
        write_record(storage.bio, 0x07, index)
    summary = BytesIO()
    write_uint64(summary, chunk.message_start_time)
    write_uint64(summary, chunk.message_end_time)
    write_uint64(summary, chunk_start)
    write_uint64(summary, chunk_end - chunk_start)
    write_uint32(summary, len(offsets) * 10)
    for channel_id, offset in offsets:
        write_uint16(summary, channel_id)
        write_uint64(summary, offset)
    write_uint64(summary, storage.bio.tell() - chunk_end)
    write_string(summary, storage.compression)
    write_uint64(summary, len(compressed))
    write_uint64(summary, chunk.bio.tell())
    storage.chunks.append(summary)


@dataclass(frozen=True)
class McapEnd:
    """Where a closed MCAP file's DataEnd and Footer are, and the CRCs they hold."""

    data_end: int  # offset of the DataEnd record (the data section ends there)
    data_crc: int
    summary_start: int
    footer: int  # offset of the Footer record
    summary_crc: int


def read_end(path: Path) -> McapEnd | None:
    """The :class:`McapEnd` of a closed MCAP file; None if it does not end in a footer
    whose summary is preceded by a DataEnd record (torn, or another layout)."""
    size = path.stat().st_size
    footer = size - MAGIC_BYTES - FOOTER_BYTES
    if footer <= MAGIC_BYTES:
        return None
    with path.open("rb") as stream:
        stream.seek(footer)
        tail = stream.read(FOOTER_BYTES)
        opcode, length, summary_start, _, summary_crc = struct.unpack("<BQQQI", tail)
        if opcode != OPCODE_FOOTER or length != 20 or not 0 < summary_start <= footer:
            return None
        data_end = summary_start - DATA_END_BYTES
        stream.seek(data_end)
        opcode, length, data_crc = struct.unpack("<BQI", stream.read(DATA_END_BYTES))
    if opcode != OPCODE_DATA_END or length != 4:
        return None
    return McapEnd(data_end, data_crc, summary_start, footer, summary_crc)


def seal(path: Path, data_offset: int, data_crc: int) -> None:
    """Fill the DataEnd and Footer CRCs of the closed file at ``path``.

    Args:
        data_offset, data_crc: the file's size and CRC-32 so far when rosbags began to
            write the summary (the metadata record and DataEnd follow).

    Raises:
        OSError: the file cannot be read or patched; ValueError: it has no footer.
    """
    end = read_end(path)
    if end is None:
        raise ValueError(f"{path} does not end in an MCAP footer")
    data_crc = file_crc(path, data_offset, end.data_end, data_crc)
    summary_crc = file_crc(path, end.summary_start, end.footer + FOOTER_BYTES - 4)
    with path.open("r+b") as stream:
        stream.seek(end.data_end + DATA_END_BYTES - 4)
        stream.write(struct.pack("<I", data_crc))
        stream.seek(end.footer + FOOTER_BYTES - 4)
        stream.write(struct.pack("<I", summary_crc))


@dataclass(frozen=True)
class Verification:
    """What :func:`verify` found: None = the file records no such CRC (or no footer)."""

    data_ok: bool | None
    summary_ok: bool | None

    def problems(self) -> list[str]:
        """One phrase per CRC that failed."""
        return [
            what
            for what, ok in (
                ("the data section fails its CRC (DataEnd)", self.data_ok),
                ("the summary fails its CRC (Footer)", self.summary_ok),
            )
            if ok is False
        ]


def verify(path: Path) -> Verification:
    """Check the data-section and summary CRCs of the MCAP file at ``path``."""
    end = read_end(path)
    if end is None:
        return Verification(None, None)
    data_ok = summary_ok = None
    if end.data_crc:
        data_ok = file_crc(path, 0, end.data_end) == end.data_crc
    if end.summary_crc:
        summary_ok = file_crc(path, end.summary_start, end.footer + FOOTER_BYTES - 4) == (
            end.summary_crc
        )
    return Verification(data_ok, summary_ok)
