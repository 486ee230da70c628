"""The current performance table: what ``make bench`` measured, written to the top of
docs/performance.md.

Each benchmark prints its figures and, when ``MULTICAM_BENCH_FIGURES`` names a file, also
appends them there as JSON lines through :func:`record`. ``make bench`` runs every
``bench_*.py`` with that variable set, then::

    .venv/bin/python benchmarks/current.py FIGURES docs/performance.md

replaces the part of the doc between the two ``make bench`` markers with one table: the
machine, then a row per figure, and the ratios that only mean something when both sides
were measured in the same ``make bench`` (the graph against its messaging floor).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
from pathlib import Path

FIGURES_VARIABLE = "MULTICAM_BENCH_FIGURES"
BEGIN = "<!-- make bench: current table (benchmarks/current.py writes it) -->"
END = "<!-- make bench: end of the current table -->"


def record(key: str, what: str, value: float, shown: str, goal: str = "") -> None:
    """Keep one figure for the current table (a no-op outside ``make bench``).

    Args:
        key: a stable id, e.g. ``graph.lockstep_fps.processes`` (ratios are built on it).
        what: the row's first column.
        value: the number itself.
        shown: how the table shows it, e.g. ``"139.1 frames/s"``.
        goal: the goal it is held against, if any.
    """
    path = os.environ.get(FIGURES_VARIABLE)
    if not path:
        return
    row = {
        "key": key,
        "what": what,
        "value": value,
        "shown": shown,
        "goal": goal,
        "script": Path(sys.argv[0]).name,
        "load": round(os.getloadavg()[0], 2),
    }
    with open(path, "a", encoding="utf-8") as stream:
        stream.write(json.dumps(row) + "\n")


def machine() -> str:
    """One line: CPU model, cores, memory, OS and Python."""
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
        pages = os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
        memory = f", {pages / 2**30:.0f} GiB"
    except (OSError, ValueError):
        memory = ""
    return (
        f"{model}, {os.cpu_count()} cores{memory}, {platform.system()} {platform.release()}, "
        f"Python {platform.python_version()}"
    )


RATIOS = (
    (
        "lockstep graph / its messaging floor, a process per node",
        "graph.lockstep_fps.processes",
        "floor.lockstep_fps.processes",
        ">= 0.5x",
    ),
    (
        "lockstep graph / its messaging floor, composed",
        "graph.lockstep_fps.composed",
        "floor.lockstep_fps.composed",
        ">= 0.5x",
    ),
)


def table(rows: list[dict]) -> str:
    """The Markdown of the current table."""
    values = {row["key"]: row["value"] for row in rows}
    lines = [
        f"Measured by `make bench` on {datetime.date.today().isoformat()}: {machine()}. "
        "Load is the 1-minute load average when the figure was printed; the benchmark's own "
        "processes count in it (a graph run alone gives 2-4 on two cores).",
        "",
        "| what | measured | goal | script | load |",
        "|---|---|---|---|---|",
    ]
    for row in rows:
        lines.append(
            f"| {row['what']} | {row['shown']} | {row['goal']} | `{row['script']}` | "
            f"{row['load']:.2f} |"
        )
    for what, numerator, denominator, goal in RATIOS:
        if numerator in values and denominator in values:
            ratio = values[numerator] / values[denominator]
            lines.append(f"| {what} | {ratio:.2f}x | {goal} | (the two rows above) | |")
    return "\n".join(lines) + "\n"


def write(figures: Path, doc: Path) -> None:
    """Replace the current table of ``doc`` with the one ``figures`` holds."""
    rows = [json.loads(line) for line in figures.read_text().splitlines() if line.strip()]
    if not rows:
        raise SystemExit(f"{figures}: no figures were recorded")
    text = doc.read_text()
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{doc}: the markers of the current table are missing")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    doc.write_text(f"{head}{BEGIN}\n{table(rows)}{END}{tail}")
    print(f"{doc}: the current table now holds {len(rows)} figures")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("figures", type=Path, help="the JSON lines the benchmarks appended")
    parser.add_argument("doc", type=Path, help="docs/performance.md")
    args = parser.parse_args()
    write(args.figures, args.doc)


if __name__ == "__main__":
    main()
