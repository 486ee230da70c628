"""Where the repository is and what it holds, for the tests that read its files."""

from __future__ import annotations

from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
"""The checkout's top folder (the one with the Makefile)."""

PACKAGES = (
    "multicam_common",
    "multicam_sim",
    "multicam_policy",
    "multicam_metrics",
    "multicam_bringup",
)
"""The five ament_python packages under src/, bottom first."""
