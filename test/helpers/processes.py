"""Finding a test's processes and waiting for a run to get going (test/graph imports it)."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

import psutil


def processes_naming(text: str) -> list[psutil.Process]:
    """Every live process whose command line contains ``text`` (e.g. a run's folder)."""
    found = []
    for process in psutil.process_iter():
        try:
            if text in " ".join(process.cmdline()):
                found.append(process)
        except psutil.Error:
            continue
    return found


def file_size(path: Path) -> int:
    """``path``'s size in bytes, 0 while it does not exist."""
    try:
        return path.stat().st_size
    except OSError:
        return 0


def wait_until_recorded(
    mcap: Path, proc: subprocess.Popen, size: int = 2_000_000, timeout_s: float = 120.0
) -> None:
    """Until the bag file ``mcap`` holds ``size`` bytes (a few frames of a run), while the
    command ``proc`` lives; fails with its stderr if it ends first."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and file_size(mcap) < size:
        assert proc.poll() is None, proc.stderr.read().decode()[-3000:]
        time.sleep(0.2)
