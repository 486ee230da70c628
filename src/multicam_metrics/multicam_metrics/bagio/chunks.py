"""A bag's closed chunks, compressed and written on a thread of their own (docs/recording.md).

:class:`ChunkWorker` takes each chunk the writer closes off the caller's thread and writes
it in order (:func:`~multicam_metrics.bags.checksums.write_chunk`: the CRC, zstd, the
chunk and its message indexes), then pushes the file to the operating system. zstd and
the CRC release the GIL, so the recorder's callbacks go on taking messages while the last
chunk is compressed: zstd (~1.4 ms a graph frame at level -1) is off the message loop. At
most ``depth`` closed chunks wait; a caller that closes chunks faster than they are
written waits for the oldest. A write that fails (a full disk) stops the worker; the
``OSError`` is raised to the caller by the next :meth:`submit` or :meth:`drain`, and
:attr:`kept` / :attr:`kept_bytes` say what the file holds up to its last complete chunk.
No rclpy import.
"""

from __future__ import annotations

import queue
import threading
from typing import Any

from multicam_metrics.bags.checksums import write_chunk

DEPTH = 2  # closed chunks (~520 kB each in a graph bag) waiting for the worker at most


class ChunkWorker:
    """Writes the closed chunks of one MCAP ``storage`` (rosbags' writer) in order.

    Args:
        storage: rosbags' MCAP storage; only this worker writes to its file until
            :meth:`drain` returns.
        kept: the message counts the file holds when it is opened.
        kept_bytes: the file's size then.
        depth: closed chunks that may wait.
    """

    def __init__(
        self, storage: Any, kept: dict[str, int], kept_bytes: int, depth: int = DEPTH
    ) -> None:
        self.storage = storage
        self.kept, self.kept_bytes = dict(kept), kept_bytes
        self.error: OSError | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=depth)
        self._thread = threading.Thread(target=self._run, name="bag_chunks", daemon=True)
        self._thread.start()

    def submit(self, chunk: Any, counts: dict[str, int]) -> None:
        """Queue a closed chunk (``counts``: the messages written with it in).

        Raises:
            OSError: an earlier chunk could not be written.
        """
        self._raise()
        self._queue.put((chunk, dict(counts)))

    def drain(self) -> None:
        """Wait until every queued chunk is written.

        Raises:
            OSError: a chunk could not be written.
        """
        self._queue.join()
        self._raise()

    def stop(self) -> None:
        """End the thread once the queue is written (or abandoned after an error)."""
        if self._thread.is_alive():
            self._queue.put(None)
            self._thread.join()

    def _raise(self) -> None:
        if self.error is not None:
            raise self.error

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            try:
                if item is None:
                    return
                if self.error is None:
                    chunk, counts = item
                    try:
                        write_chunk(self.storage, chunk)
                        self.storage.bio.flush()
                        self.kept, self.kept_bytes = counts, self.storage.bio.tell()
                    except OSError as error:
                        self.error = error
            finally:
                self._queue.task_done()
