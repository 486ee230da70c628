"""Bag io: the graph's rosbag2 / MCAP bags, written and read without rclpy (docs/recording.md).

One concern per module, as rosbags' own ``rosbag2`` package:

===========  ===========================================================================
``writer``   :class:`BagWriter`, :func:`make_qos`: the recorder's crash-safe writer
``chunks``   the writer's worker thread: closed chunks compressed and written in order
``reader``   :class:`BagReader`: a closed bag through rosbags, a torn one through ``torn``
``torn``     reading an MCAP file a crash left without its summary; :func:`mcap_layout`
``checksums``  the chunk, data-section and summary CRCs (written, and verified)
``run``      :func:`read_run`: a bag's per-frame arrays as a ``RunRecord``
``errors``   :class:`BagError` and its kinds, each naming the bag and the problem
``types``    :class:`TopicInfo`, :class:`BagMessage`, the type store
===========  ===========================================================================

The names below are the package's API (``from multicam_metrics import bagio``).
"""

from __future__ import annotations

from multicam_metrics.bags import checksums
from multicam_metrics.bags.errors import (
    BagCorruptError,
    BagError,
    BagExistsError,
    BagMissingTopicError,
    BagNotFoundError,
    BagWriteError,
)
from multicam_metrics.bags.reader import DAMAGED, NOT_CLOSED, BagReader
from multicam_metrics.bags.run import (
    REQUIRED_TOPICS,
    episode_info,
    header_stamp_ns,
    read_run,
    record_of,
)
from multicam_metrics.bags.torn import McapLayout, mcap_layout
from multicam_metrics.bags.types import BagMessage, TopicInfo
from multicam_metrics.bags.writer import (
    COMPRESSIONS,
    ZSTD_LEVEL,
    ZSTD_LEVELS,
    BagWriter,
    make_qos,
)

__all__ = [
    "COMPRESSIONS",
    "DAMAGED",
    "NOT_CLOSED",
    "REQUIRED_TOPICS",
    "BagCorruptError",
    "BagError",
    "BagExistsError",
    "BagMessage",
    "BagMissingTopicError",
    "BagNotFoundError",
    "BagReader",
    "BagWriteError",
    "BagWriter",
    "McapLayout",
    "TopicInfo",
    "ZSTD_LEVEL",
    "ZSTD_LEVELS",
    "checksums",
    "episode_info",
    "header_stamp_ns",
    "make_qos",
    "mcap_layout",
    "read_run",
    "record_of",
]
