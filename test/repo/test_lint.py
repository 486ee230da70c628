"""The code we want to live in: ruff clean (ruff.toml) and ruff-formatted across src, test
and benchmarks, with at most five ``# fmt: skip`` / ``# fmt: off`` markers in all."""

from __future__ import annotations

import re
import subprocess
import sys

from helpers.repo import ROOT

FOLDERS = ("src", "test", "benchmarks")
MAX_FORMAT_MARKERS = 5


def test_ruff_reports_nothing():
    result = subprocess.run(
        [sys.executable, "-m", "ruff", "check", *FOLDERS],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_the_code_is_as_ruff_formats_it():
    result = subprocess.run(
        [sys.executable, "-m", "ruff", "format", "--check", *FOLDERS],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_hand_formatting_is_the_exception():
    marker = re.compile(r"#\s*fmt:\s*(skip|off)\s*$")
    found = [
        f"{path.relative_to(ROOT)}:{number}"
        for folder in FOLDERS
        for path in sorted((ROOT / folder).rglob("*.py"))
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if marker.search(line)
    ]
    assert len(found) <= MAX_FORMAT_MARKERS, found
