"""Calibration (SPEC 1): static cameras on the test sequence match the paper's static row."""

from __future__ import annotations

import json
import subprocess

import pytest

from helpers.commands import MULTICAM

PAPER_STATIC = {"M_V": 0.640, "M_R": 0.392}


def test_static_cameras_on_the_test_sequence_match_the_paper_within_0_08(tmp_path):
    out = tmp_path / "static.json"
    episode = ["episode", "--algorithm", "static", "--seed", "1000", "--json", str(out), "--quiet"]
    subprocess.run([*MULTICAM, *episode], check=True, capture_output=True, text=True)
    summary = json.loads(out.read_text())
    assert summary["frames"] == 1000 and summary["seed"] == 1000
    for name, paper in PAPER_STATIC.items():
        assert summary["visual"][name] == pytest.approx(paper, abs=0.08), name
    assert summary["motion"]["M_J"]["all"] == 0.0  # static: no actuated motion


def test_episode_command_reports_a_clear_error_for_a_bad_frame_count(tmp_path):
    result = subprocess.run(
        [*MULTICAM, "episode", "--frames", "0", "--quiet"],
        capture_output=True,
        text=True,
    )
    assert result.returncode == 2
    assert "frames must be >= 1" in result.stderr and "Traceback" not in result.stderr
