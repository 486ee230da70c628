"""The lockstep graph and its messaging floor, this checkout against another, in one run.

``bench_graph_floor.py`` and ``bench_graph.py --modes lockstep`` of both checkouts run
alternately in fresh processes (old floor, new floor, old graph, new graph, and again),
each checkout with its own benchmark scripts and packages (``PYTHONPATH``), so that a
machine whose load drifts slows both alike. Printed: each run's frames/s (a process per
node and composed), the ratio new / old of each pair, the graph / floor ratio of each
checkout, and their medians.

    git worktree add /tmp/old <commit>
    .venv/bin/python benchmarks/ab_graph.py --baseline /tmp/old [--pairs 3]

(Not a ``bench_*`` script: ``make bench`` does not run it, it needs a second checkout.)

The machine is usually shared: read the ratios of pairs, never one absolute figure.
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
PACKAGES = (
    "multicam_common",
    "multicam_sim",
    "multicam_policy",
    "multicam_metrics",
    "multicam_bringup",
)
LAYOUTS = ("processes", "composed")
# "== skeleton, a process per node, ..." / "== lockstep graph (sim + drivers + policy in one ..."
HEADINGS = ("== skeleton", "== lockstep graph")
THROUGHPUT = re.compile(r"lockstep throughput: ([\d.]+) frames/s")


def checkout_env(checkout: Path) -> dict[str, str]:
    """The environment of a process that runs ``checkout``'s packages."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(str(checkout / "src" / package) for package in PACKAGES)
    return env


def throughputs(output: str) -> dict[str, float]:
    """frames/s by layout (``processes``, ``composed``) from a benchmark's output."""
    found, layout = {}, None
    for line in output.splitlines():
        if line.startswith(HEADINGS):
            layout = LAYOUTS[1] if "in one process" in line else LAYOUTS[0]
        elif (match := THROUGHPUT.search(line)) and layout:
            found[layout] = float(match.group(1))
    return found


def bench(checkout: Path, script: str, frames: int) -> dict[str, float]:
    """One benchmark run of ``checkout``: frames/s by layout."""
    arguments = ["--frames", str(frames), "--compose", "both"]
    if script == "bench_graph.py":
        arguments += ["--modes", "lockstep"]
    command = [sys.executable, str(checkout / "benchmarks" / script), *arguments]
    done = subprocess.run(command, env=checkout_env(checkout), capture_output=True, text=True)
    if done.returncode != 0:
        raise SystemExit(f"{script} of {checkout} failed:\n{done.stderr[-3000:]}")
    found = throughputs(done.stdout)
    if set(found) != set(LAYOUTS):
        raise SystemExit(f"{script} of {checkout} printed no throughput:\n{done.stdout[-3000:]}")
    return found


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", type=Path, required=True, help="the checkout to compare")
    parser.add_argument("--pairs", type=int, default=3)
    parser.add_argument("--floor-frames", type=int, default=1000)
    parser.add_argument("--graph-frames", type=int, default=1000)
    args = parser.parse_args()
    old, new = args.baseline.resolve(), REPO
    print(
        f"machine: {platform.machine()} {os.cpu_count()} cores, Python "
        f"{platform.python_version()}, load {os.getloadavg()[0]:.2f}; old {old}, new {new}"
    )
    rows = []  # per pair: {(checkout, kind, layout): frames/s}
    for pair in range(args.pairs):
        row = {}
        for kind, script, frames in (
            ("floor", "bench_graph_floor.py", args.floor_frames),
            ("graph", "bench_graph.py", args.graph_frames),
        ):
            for name, checkout in (("old", old), ("new", new)):
                for layout, fps in bench(checkout, script, frames).items():
                    row[(name, kind, layout)] = fps
        rows.append(row)
        print(f"pair {pair + 1} (load {os.getloadavg()[0]:.2f}):")
        for kind in ("floor", "graph"):
            for layout in LAYOUTS:
                o, n = row[("old", kind, layout)], row[("new", kind, layout)]
                print(
                    f"  {kind} {layout:<9} old {o:7.1f}  new {n:7.1f} frames/s  new/old {n / o:.2f}"
                )
        for name in ("old", "new"):
            ratios = [row[(name, "graph", lay)] / row[(name, "floor", lay)] for lay in LAYOUTS]
            print(
                f"  {name} graph / floor: {ratios[0]:.2f} (processes), {ratios[1]:.2f} (composed)"
            )
    print("medians over the pairs:")
    for kind in ("floor", "graph"):
        for layout in LAYOUTS:
            ratio = [r[("new", kind, layout)] / r[("old", kind, layout)] for r in rows]
            olds = [r[("old", kind, layout)] for r in rows]
            news = [r[("new", kind, layout)] for r in rows]
            print(
                f"  {kind} {layout:<9} old {np.median(olds):7.1f}  new {np.median(news):7.1f}"
                f"  new/old {np.median(ratio):.2f} (pairs {min(ratio):.2f}-{max(ratio):.2f})"
            )
    for name in ("old", "new"):
        for layout in LAYOUTS:
            ratio = [r[(name, "graph", layout)] / r[(name, "floor", layout)] for r in rows]
            print(
                f"  {name} graph / floor, {layout:<9} {np.median(ratio):.2f} "
                f"(pairs {min(ratio):.2f}-{max(ratio):.2f})"
            )


if __name__ == "__main__":
    main()
