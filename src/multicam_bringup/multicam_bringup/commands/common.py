"""Argument helpers shared by the ``multicam`` sub-commands."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from multicam_policy.algorithms import ALGORITHMS

TEST_SEED = 1000


def add_episode_arguments(
    parser: argparse.ArgumentParser, default_algorithm: str = "static"
) -> None:
    """--algorithm, --seed, --frames, --checkpoint: what picks one run."""
    parser.add_argument(
        "--algorithm",
        default=default_algorithm,
        choices=ALGORITHMS,
        help="camera-movement algorithm (default: %(default)s)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=TEST_SEED,
        help="surgical sequence; 1000 is the test sequence (default: %(default)s)",
    )
    parser.add_argument(
        "--frames",
        type=int,
        default=None,
        help="frames to run (default: the whole sequence, 1000)",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="policy checkpoint for a learned algorithm (default: the shipped one)",
    )


def write_json(path: str | Path, payload: dict) -> Path:
    """Write ``payload`` as indented JSON, creating parent folders."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(payload, indent=2) + "\n")
    return path


def summary_table(summary: dict) -> str:
    """A short plain-text table of a run summary (visual and motion means)."""
    lines = [
        f"algorithm {summary['algorithm']}  seed {summary['seed']}  frames {summary['frames']}"
    ]
    visual = summary["visual"]
    lines.append("  ".join(f"{name} {visual[name]:.3f}" for name in ("M_V", "M_R", "M_TR", "M_AR")))
    motion = summary.get("motion")
    if motion:
        for metric in ("M_J", "M_S"):
            values = motion[metric]
            cams = ", ".join(f"{values[f'camera{i}']:.3f}" for i in (1, 2, 3))
            lines.append(
                f"{metric} (camera1, camera2, camera3) = ({cams}), all {values['all']:.3f}"
            )
    return "\n".join(lines)
