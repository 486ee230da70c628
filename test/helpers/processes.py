"""Finding a test's processes and waiting for a run to get going or to be gone."""

from __future__ import annotations

import os
import subprocess
import time
from collections.abc import Callable, Iterable
from pathlib import Path

import psutil

from multicam_common import topics
from multicam_metrics.bags import BagReader


def _matching(
    processes: Iterable[psutil.Process], test: Callable[[psutil.Process], bool]
) -> list[psutil.Process]:
    """The ``processes`` that pass ``test``; one that ends or cannot be read meanwhile is
    passed over."""
    found = []
    for process in processes:
        try:
            if test(process):
                found.append(process)
        except (OSError, psutil.Error):
            continue
    return found


def processes_naming(text: str) -> list[psutil.Process]:
    """Every live process whose command line contains ``text`` (e.g. a run's folder)."""
    return _matching(psutil.process_iter(), lambda p: text in " ".join(p.cmdline()))


def processes_in_session(session_id: int) -> list[psutil.Process]:
    """Every live process of the session ``session_id`` (``start_new_session=True``)."""
    return _matching(psutil.process_iter(), lambda p: os.getsid(p.pid) == session_id)


def child_naming(parent_pid: int, text: str) -> psutil.Process | None:
    """The first descendant of ``parent_pid`` whose command line contains ``text``."""
    children = psutil.Process(parent_pid).children(recursive=True)
    found = _matching(children, lambda p: text in " ".join(p.cmdline()))
    return found[0] if found else None


def node_process_of(run: subprocess.Popen, module: str, timeout_s: float = 120.0):
    """The psutil process of the run's node started from ``module``, once it is there."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and run.poll() is None:
        child = child_naming(run.pid, module)
        if child is not None:
            return child
        time.sleep(0.2)
    raise AssertionError(f"no {module} process in the run")


def wait_until_gone(text: str, timeout_s: float = 30.0) -> list[psutil.Process]:
    """Until no process names ``text`` or ``timeout_s`` has passed: those still alive."""
    deadline = time.monotonic() + timeout_s
    while processes_naming(text) and time.monotonic() < deadline:
        time.sleep(0.5)
    return processes_naming(text)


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


def wait_for_frames(
    bag: Path,
    frames: int,
    run: subprocess.Popen,
    timeout_s: float = 240.0,
    log: Path | None = None,
) -> None:
    """Wait until the run's bag holds ``frames`` tissue clouds (read as it is written);
    fails if the run ends or the time is up first, with the tail of ``log`` if given."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and run.poll() is None:
        if any(bag.glob("*.mcap")):
            with BagReader(bag) as reader:
                cloud = reader.topics.get(topics.TISSUE_POINTS)
                if cloud is not None and cloud.message_count >= frames:
                    return
        time.sleep(0.3)
    said = log.read_text()[-2000:] if log is not None else ""
    raise AssertionError(f"{bag} never held {frames} clouds (run exit {run.poll()}) {said}")
