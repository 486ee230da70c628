"""The bag errors: each names the bag's path and what is wrong (rosbags' ``WriterError`` style)."""

from __future__ import annotations

from pathlib import Path

from multicam_metrics.errors import MulticamMetricsError


class BagError(MulticamMetricsError):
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


class BagWriteError(BagError):
    """A write to the bag failed (a full disk, a file size limit, an I/O error).

    Attributes:
        error: the OSError.
        reason: what it means, naming the disk (``no space left on device on ...``).
        kept: messages per topic on disk, up to the bag's last complete chunk.
        kept_bytes: the size of the .mcap file, cut back to that chunk.
    """

    def __init__(
        self,
        path: Path | str,
        problem: str,
        error: OSError,
        reason: str,
        kept: dict[str, int],
        kept_bytes: int,
    ) -> None:
        super().__init__(path, problem)
        self.error = error
        self.reason = reason
        self.kept = kept
        self.kept_bytes = kept_bytes
