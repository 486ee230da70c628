"""The memory of a node process: freed blocks kept for re-use (glibc ``mallopt``).

A node allocates and frees the same large buffers every frame (clouds, images); with
glibc's defaults each of them is an ``mmap`` and ``munmap`` and the freed top of the heap
is given back at once. :func:`keep_freed_memory` raises both thresholds, so those blocks
stay in the heap and are re-used (docs/performance.md).
"""

from __future__ import annotations

import ctypes

# glibc mallopt(3) parameters: every block below the mmap threshold comes from the heap,
# and up to the trim threshold of free memory at its top stays mapped.
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
MMAP_THRESHOLD_BYTES = 16 * 1024 * 1024
TRIM_THRESHOLD_BYTES = 128 * 1024 * 1024


def keep_freed_memory() -> bool:
    """Let glibc reuse freed blocks instead of handing them back to the OS.

    A node handles ~0.5 MB buffers every frame (a tissue cloud, its bytes, its CDR). By
    default glibc maps such blocks fresh or trims them off the heap once freed, so each
    frame page-faults them in again: ~150 faults a frame in the metrics node, and the
    sim's packing and serialising of a frame took 0.6-0.9 ms instead of 0.26
    (docs/performance.md). Returns False where the C library has no ``mallopt`` (not
    glibc): nothing changes there.
    """
    mallopt = getattr(ctypes.CDLL(None), "mallopt", None)
    if mallopt is None:
        return False
    return bool(
        mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)
        and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES)
    )
