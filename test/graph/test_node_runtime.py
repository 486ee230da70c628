"""multicam_common.ros.runtime: what every node process sets up before it spins."""

from __future__ import annotations

import subprocess
import sys

# Two 8 MB blocks freed together each round: glibc trims them off the heap by default,
# so every round page-faults them in again (the pattern of a node's cloud buffers).
CHURN = """
import resource, sys
import numpy as np
if sys.argv[1] == "keep":
    from multicam_common.ros.memory import keep_freed_memory
    assert keep_freed_memory()
def churn():
    first, second = np.ones(1 << 20), np.ones(1 << 20)
    del first, second
churn()
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(20):
    churn()
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


def page_faults(mode: str) -> int:
    """Minor page faults of 20 churn rounds in a fresh interpreter (a fresh heap)."""
    result = subprocess.run(
        [sys.executable, "-c", CHURN, mode], capture_output=True, text=True, check=True
    )
    return int(result.stdout)


def test_keep_freed_memory_stops_freed_buffers_from_faulting_in_again() -> None:
    assert page_faults("default") > 20 * 500  # the default: ~1000 a round here
    assert page_faults("keep") < 200
