"""Writing the run's small files safely, and naming the disk they are on (no rclpy import).

:func:`write_text_atomic` writes through a temporary file that is renamed into place, and
removed if the write fails (a full disk leaves neither a half-written nor a 0-byte file).
:func:`describe_disk` names the filesystem holding a path and its free space, for the
one line a write failure is reported in (:func:`write_failure`, :func:`write_json_file`).
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
from pathlib import Path
from typing import Any


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    """Write ``text`` to ``path`` via ``<path>.partial`` + rename; nothing is left on error.

    Raises:
        OSError: the write failed (the temporary file is gone, ``path`` is unchanged).
    """
    path = Path(path)
    temporary = path.with_name(path.name + ".partial")
    try:
        temporary.write_text(text)
        temporary.replace(path)
    except OSError:
        temporary.unlink(missing_ok=True)
        raise
    return path


def mount_point(path: str | os.PathLike) -> Path:
    """The mount point of the filesystem that holds ``path`` (or its nearest existing parent)."""
    current = Path(os.path.abspath(path))
    while not current.exists():
        current = current.parent
    device = current.stat().st_dev
    while current.parent != current and current.parent.stat().st_dev == device:
        current = current.parent
    return current


def format_bytes(size: float) -> str:
    """Bytes as B / KiB / MiB / GiB."""
    for unit in ("B", "KiB", "MiB", "GiB"):
        if size < 1024 or unit == "GiB":
            return f"{size:.0f} {unit}" if unit == "B" else f"{size:.1f} {unit}"
        size /= 1024
    raise AssertionError("unreachable")


def describe_disk(path: str | os.PathLike) -> str:
    """``the filesystem at /mnt/x (15.0 MiB, 0 B free)`` for the disk holding ``path``."""
    mount = mount_point(path)
    stats = os.statvfs(mount)
    total, free = stats.f_blocks * stats.f_frsize, stats.f_bavail * stats.f_frsize
    return f"the filesystem at {mount} ({format_bytes(total)}, {format_bytes(free)} free)"


def write_failure(error: OSError, path: str | os.PathLike) -> str:
    """What a failed write of ``path`` means, in words: ``no space left on device on the
    filesystem at /mnt/x (15.0 MiB, 0 B free)``, ``file too large (the process's file size
    limit)``, or the system's message."""
    if error.errno == errno.ENOSPC:
        return f"no space left on device on {describe_disk(path)}"
    if error.errno == errno.EFBIG:
        return "file too large (the file size limit of the process, ulimit -f)"
    return f"{error.strerror or error} ({describe_disk(path)})"


def write_json_file(path: str | os.PathLike, payload: Any) -> str | None:
    """Write ``payload`` as indented JSON with :func:`write_text_atomic`.

    Returns:
        None, or one line saying why it could not be written (naming the disk).
    """
    try:
        write_text_atomic(path, json.dumps(payload, indent=2) + "\n")
    except OSError as error:
        return f"cannot write {path}: {write_failure(error, path)}"
    return None


def sha256_file(path: str | Path) -> str:
    """The SHA-256 hex digest of a file (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_json(path: str | Path, payload: dict) -> Path:
    """Write ``payload`` as indented JSON, creating parent folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2) + "\n")
    return path
