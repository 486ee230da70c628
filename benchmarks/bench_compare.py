"""``multicam compare`` through one started graph against a graph per run, in one run.

The same comparison (``--algorithms static random c3 --seeds 1000 1001``, 1000 frames:
six lockstep runs) is made alternately with the default study graph and with
``--fresh-graph`` (a new graph per run, as before issue 24), each into a fresh folder, and
the wall time of each whole command is printed with its seconds per run, their ratio and
the tables' equality (the two must give the same Table I to the last digit).

    .venv/bin/python benchmarks/bench_compare.py [--pairs 1] [--frames 1000]

77 runs (7 algorithms x seeds 1000..1010) take about 77 / 6 times the per-run figure plus
the evaluation; docs/performance.md has a measured whole comparison.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from current import record

ALGORITHMS = ("static", "random", "c3")
SEEDS = ("1000", "1001")


def compare(out: Path, frames: int, fresh: bool) -> float:
    """Seconds of one ``multicam compare`` (its table in ``out``)."""
    command = [
        sys.executable,
        "-m",
        "multicam_bringup.cli",
        "compare",
        "--algorithms",
        *ALGORITHMS,
        "--seeds",
        *SEEDS,
        "--frames",
        str(frames),
        "--no-figures",
        "--out",
        str(out),
        *(["--fresh-graph"] if fresh else []),
    ]
    started = time.monotonic()
    done = subprocess.run(command, capture_output=True, text=True)
    seconds = time.monotonic() - started
    if done.returncode != 0:
        raise SystemExit(f"compare failed:\n{done.stderr[-3000:]}")
    return seconds


def table_of(out: Path) -> dict:
    document = json.loads((out / "table.json").read_text())
    document.pop("runs", None)  # (their sources name the folder)
    return document


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=1)
    parser.add_argument("--frames", type=int, default=1000)
    args = parser.parse_args()
    runs = len(ALGORITHMS) * len(SEEDS)
    print(
        f"machine: {platform.machine()} {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load {os.getloadavg()[0]:.2f}"
    )
    print(
        f"== compare {' '.join(ALGORITHMS)} x seeds {' '.join(SEEDS)}, {args.frames} frames "
        f"({runs} runs)"
    )
    with tempfile.TemporaryDirectory(prefix="bench_compare_") as scratch:
        for pair in range(args.pairs):
            seconds = {}
            for label, fresh in (("study graph", False), ("fresh graphs", True)):
                out = Path(scratch) / f"{pair}-{'fresh' if fresh else 'study'}"
                seconds[label] = compare(out, args.frames, fresh)
                print(
                    f"  {label:<12} {seconds[label]:7.1f} s = {seconds[label] / runs:5.1f} s "
                    f"per run (load {os.getloadavg()[0]:.2f})"
                )
            same = table_of(Path(scratch) / f"{pair}-study") == table_of(
                Path(scratch) / f"{pair}-fresh"
            )
            ratio = seconds["study graph"] / seconds["fresh graphs"]
            print(f"  study / fresh: {ratio:.2f}x the time; the same Table I: {same}")
            record(
                "compare.seconds_per_run",
                f"`multicam compare`, {runs} lockstep runs of {args.frames} frames: one study "
                "graph, and a graph per run",
                seconds["study graph"] / runs,
                f"{seconds['study graph'] / runs:.1f} s a run; a graph per run "
                f"{seconds['fresh graphs'] / runs:.1f} s ({ratio:.2f}x); same Table I: {same}",
            )


if __name__ == "__main__":
    main()
