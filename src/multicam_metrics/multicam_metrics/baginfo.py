"""What a bag holds, like ``ros2 bag info``, plus what this project knows (``multicam bag info``).

No rclpy: a bag is read with :class:`multicam_metrics.bags.BagReader`, so a closed bag, a
bag left unclosed by a crash (SIGKILL), a damaged one and a bag from another system are
all described. Readable frames, the run's health (held frames) and the messages that do
not conform are what :func:`bags.read_run` finds (:func:`bags.record_of`: it skips and
counts those messages). Docs: docs/recording.md.
"""

from __future__ import annotations

import datetime
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos

from multicam_common.files import format_bytes
from multicam_common.units import NANOSECONDS_PER_SECOND
from multicam_metrics import bags
from multicam_metrics.health import health_text, summarise_health

_INFINITE_SEC = 0x7FFFFFFF  # rosbag2 writes "infinite" durations as (2^31 - 1) s


@dataclass(frozen=True)
class BagSummary:
    """A bag at a glance (see :func:`describe_bag`).

    Attributes:
        files: (file name, bytes) of every .mcap file.
        layouts: the :class:`bags.McapLayout` of each file.
        complete: the bag was closed (metadata.yaml and the MCAP summary written).
        warnings: what was odd ("bag was not closed: ...", no episode/info, ...).
        start_ns, end_ns: receive time of the first and last message (0: none).
        topics: every topic with its type, count and offered QoS.
        episode: ``/multicam/episode/info`` ({} if absent).
        frames_readable: leading frames with both a tissue cloud and camera poses
            (None if the bag lacks either topic).
        damaged: a CRC failed or a chunk could not be read (``warnings`` say which).
        health: :func:`multicam_metrics.health.summarise_health` of the run (None
            without frames).
    """

    path: Path
    files: tuple[tuple[str, int], ...]
    layouts: tuple[bags.McapLayout, ...]
    complete: bool
    warnings: tuple[str, ...]
    start_ns: int
    end_ns: int
    topics: tuple[bags.TopicInfo, ...]
    episode: dict[str, Any]
    frames_readable: int | None
    damaged: bool = False
    health: dict | None = None

    @property
    def message_count(self) -> int:
        """Messages in the bag (torn: in its complete chunks)."""
        return sum(topic.message_count for topic in self.topics)

    @property
    def duration_s(self) -> float:
        """From the first to the last message, in seconds."""
        return (self.end_ns - self.start_ns) / 1e9

    def to_json(self) -> dict[str, Any]:
        """A JSON-able dict of everything above (``multicam bag info --json``)."""
        return {
            "path": str(self.path),
            "storage": "mcap",
            "files": [{"name": name, "bytes": size} for name, size in self.files],
            "chunks": sum(layout.chunks for layout in self.layouts),
            "compression": sorted({c for layout in self.layouts for c in layout.compressions}),
            "schema_encodings": sorted(
                {e for layout in self.layouts for e in layout.schema_encodings}
            ),
            "indexed": all(layout.indexed for layout in self.layouts),
            "complete": self.complete,
            "warnings": list(self.warnings),
            "start_ns": self.start_ns,
            "end_ns": self.end_ns,
            "duration_s": self.duration_s,
            "message_count": self.message_count,
            "episode": self.episode,
            "frames_readable": self.frames_readable,
            "damaged": self.damaged,
            "health": self.health,
            "topics": [
                {
                    "name": topic.name,
                    "type": topic.type_name,
                    "count": topic.message_count,
                    "qos": [format_qos(qos) for qos in topic.offered_qos],
                }
                for topic in self.topics
            ],
        }


def describe_bag(path: Path | str, progress: Callable[[int], Any] | None = None) -> BagSummary:
    """Describe the bag at ``path`` (a rosbag2 directory), closed or torn.

    Args:
        progress: ``progress(total)`` -> a tqdm-like bar (``update``, ``close``) over the
            messages read to count the frames (the slow part: every chunk is
            decompressed).

    Raises:
        BagNotFoundError, BagCorruptError: see :class:`bags.BagReader`.
    """
    with bags.BagReader(path) as bag:
        episode, warnings = bags.episode_info(bag)
        frames = health = None
        if all(name in bag.topics for name in bags.REQUIRED_TOPICS):
            record = bags.record_of(bag, progress)
            frames, health = record.frames_present, summarise_health(record)
            warnings = [w for w in record.warnings if w not in bag.warnings]
        return BagSummary(
            path=bag.path,
            files=tuple((f.name, f.stat().st_size) for f in bag.mcap_files),
            layouts=tuple(bags.mcap_layout(f) for f in bag.mcap_files),
            complete=bag.complete,
            warnings=(*bag.warnings, *warnings),
            start_ns=bag.start_ns,
            end_ns=bag.end_ns,
            topics=tuple(bag.topics.values()),
            episode=episode,
            frames_readable=frames,
            damaged=bag.damaged,
            health=health,
        )


def format_qos(qos: Qos) -> str:
    """``reliable, keep_all, volatile`` / ``reliable, keep_last 1, transient_local``."""
    history = qos.history.name.lower()
    if history == "keep_last":
        history += f" {qos.depth}"
    parts = [qos.reliability.name.lower(), history, qos.durability.name.lower()]
    for name in ("deadline", "lifespan"):
        value = getattr(qos, name)
        if (value.sec, value.nsec) != (0, 0) and value.sec < _INFINITE_SEC:
            parts.append(f"{name} {value.sec + value.nsec / 1e9:g} s")
    return ", ".join(parts)


def format_time(nanoseconds: int) -> str:
    """``2026-12-16 17:26:09.930305137 UTC (1797441969.930305137)``."""
    seconds, rest = divmod(nanoseconds, NANOSECONDS_PER_SECOND)
    when = datetime.datetime.fromtimestamp(seconds, datetime.UTC).strftime("%Y-%m-%d %H:%M:%S")
    return f"{when}.{rest:09d} UTC ({seconds}.{rest:09d})"


def format_summary(summary: BagSummary) -> str:
    """The ``multicam bag info`` text."""
    layouts = summary.layouts
    storage = [
        f"{sum(layout.chunks for layout in layouts)} chunks",
        "/".join(sorted({c for layout in layouts for c in layout.compressions})) or "no chunks",
        "ros2msg schemas"
        if layouts and all(layout.schema_encodings == ("ros2msg",) for layout in layouts)
        else "schemas: " + ", ".join(sorted({e for lo in layouts for e in lo.schema_encodings})),
        "summary with chunk indexes"
        if layouts and all(layout.indexed for layout in layouts)
        else "no summary",
    ]
    if summary.damaged:
        closed = "NO: damaged (a CRC failed); read the chunks that pass their CRC"
    elif summary.complete:
        closed = "yes"
    else:
        closed = "NO: not closed (left by a crash or SIGKILL); read up to its last complete chunk"
    lines = [
        ("Bag", str(summary.path)),
        ("Files", ", ".join(f"{name} ({format_bytes(size)})" for name, size in summary.files)),
        ("Storage", f"mcap ({'; '.join(storage)})"),
        ("Closed", closed),
        ("Duration", f"{summary.duration_s:.3f} s"),
        ("Start", format_time(summary.start_ns) if summary.message_count else "-"),
        ("End", format_time(summary.end_ns) if summary.message_count else "-"),
        ("Messages", str(summary.message_count)),
        ("Episode", _episode_text(summary.episode)),
        ("Frames", _frames_text(summary)),
        ("Health", health_text(summary.health) if summary.health else "-"),
    ]
    text = [f"{label + ':':<11}{value}" for label, value in lines]
    text.append("Topics:")
    rows = [
        (
            t.name,
            t.type_name,
            str(t.message_count),
            "; ".join(map(format_qos, t.offered_qos)) or "-",
        )
        for t in summary.topics
    ]
    widths = [max([len(h)] + [len(r[i]) for r in rows]) for i, h in enumerate(_TOPIC_HEADER)]
    for row in (_TOPIC_HEADER, *rows):
        cells = [
            cell.rjust(width) if i == 2 else cell.ljust(width)
            for i, (cell, width) in enumerate(zip(row, widths, strict=True))
        ]
        text.append("  " + "  ".join(cells).rstrip())
    text += [f"warning: {warning}" for warning in summary.warnings]
    return "\n".join(text)


_TOPIC_HEADER = ("topic", "type", "count", "offered QoS")


def _episode_text(episode: dict[str, Any]) -> str:
    if not episode:
        return "unknown (no /multicam/episode/info)"
    keys = ("algorithm", "seed", "frames", "mode", "fps")
    return ", ".join(f"{key} {episode[key]}" for key in keys if key in episode)


def _frames_text(summary: BagSummary) -> str:
    if summary.frames_readable is None:
        return "none readable (no tissue cloud or camera poses)"
    expected = summary.episode.get("frames")
    of = f" of {expected}" if expected else ""
    return f"{summary.frames_readable}{of} readable (tissue cloud and camera poses)"
