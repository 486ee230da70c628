"""``multicam evaluate BAG [BAG ...] --out DIR``: Table I and the paper's figures from bags.

Reads each bag with :func:`multicam_metrics.bags.read_run`, recomputes every metric from
the recorded clouds and positions, and writes ``DIR/table.md``, ``table.csv``,
``table.json``, ``DIR/figures/*.png`` and, with ``--per-frame``, every metric frame by
frame in ``DIR/per_frame/*.csv``. A bad bag, threshold or output directory is
reported in one line on stderr with exit code 2, never a traceback. A run cut short is
PARTIAL, one whose health is flagged (held frames, skipped messages) HELD / REJECTED, in
the table and on stderr.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from tqdm import tqdm

from multicam_bringup.commands.common import parse_threshold


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``evaluate`` sub-command."""
    parser = subparsers.add_parser(
        "evaluate",
        help="recompute the paper's metrics from bags: Table I and figures",
        description=__doc__.split("\n\n")[0],
    )
    parser.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="rosbag2 directories")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR", help="output directory")
    parser.add_argument(
        "--comfort-threshold",
        type=parse_threshold,
        default=None,
        metavar="X",
        help="comfort threshold for M_J and M_S (one number, or M_J=X,M_S=Y); "
        "default: the q3d run's mean when one is given, else each run's own mean",
    )
    parser.add_argument("--no-figures", action="store_true", help="write the tables only")
    parser.add_argument(
        "--per-frame",
        action="store_true",
        help="also write DIR/per_frame/<algorithm>_<seed>.csv: every metric, frame by frame",
    )
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Evaluate the bags; returns the exit code.

    Raises:
        BagError, MetricsError, OSError: a bag, threshold or the output folder is bad.
    """
    from multicam_metrics import bags
    from multicam_metrics.health import health_text, summarise_health
    from multicam_metrics.reports import figures, table

    records = []
    for bag in tqdm(args.bags, desc="reading bags", unit="bag", file=sys.stderr):
        record = bags.read_run(bag)
        for warning in record.warnings:
            tqdm.write(f"multicam evaluate: warning: {bag}: {warning}", file=sys.stderr)
        if record.cut_short:
            tqdm.write(
                f"multicam evaluate: {bag} is PARTIAL (flagged in the table)", file=sys.stderr
            )
        health = summarise_health(record)
        if health["flagged"]:
            tqdm.write(
                f"multicam evaluate: {bag}: health {health_text(health)} (flagged in the table)",
                file=sys.stderr,
            )
        records.append(record)
    evaluation = table.evaluate_records(
        records, comfort_threshold=args.comfort_threshold, sources=[str(b) for b in args.bags]
    )
    written = table.write_tables(evaluation, args.out)
    if args.per_frame:
        written += table.write_per_frame(evaluation, args.out)
    if not args.no_figures:
        written += figures.write_figure_sets([(evaluation, args.out / "figures")])
    print(table.markdown_table(evaluation), end="")
    print(f"wrote {len(written)} files under {args.out}", file=sys.stderr)
    return 0
