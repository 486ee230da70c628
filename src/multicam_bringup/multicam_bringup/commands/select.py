"""``multicam select``: pick among checkpoints by the reward they earn off the Table I seeds.

Training keeps only its latest checkpoint unless ``--snapshot-every`` is given; a run can
pass through a better state than the one it ends in. ``select`` runs each candidate
in-process on selection sequences and ranks them by r_e per frame, the quantity training
maximises (for jerk with its motion penalty). The default sequences are the check seeds
of docs/training.md: 2003 and 2004 (early training episodes of worker 0, each seen once
among hundreds) and 902 (never trained on). The Table I seeds 1000-1010 are refused. M_V
and M_R are printed alongside but do not decide. ``--copy-best`` copies the winner.

``--rule settle`` is A_J's shipping rule (docs/training.md): the highest M_V + 1.5 M_R
(the planner's score) among the candidates whose every camera reverses at most 0.5 times a
second, moves with a path efficiency of at least 0.5 and whose M_J keeps the limit below.
``--rule smooth`` was the round-5 rule: the highest M_R among the
candidates whose M_J is at most ``--max-jerk-fraction`` (0.4) of a reference's M_J on the
same seeds (``--jerk-reference``, default the shipped c3) and whose path is at least
``--min-path-mm`` (20) for every camera, 10 of them after frame 200
(``--min-late-path-mm``: it still moves). It ranks by penalty-free metrics, so candidates
trained with different kappa_m compete; their scenes may differ in kappa_m only.

The selection core (the episodes, the rules, the report) is
:mod:`multicam_bringup.studies.selection`, which ``train-sweep`` uses for each grid point;
``--ray ADDRESS`` runs each (candidate, seed) episode as one Ray task (docs/scaling.md).
"""

from __future__ import annotations

import argparse

from multicam_bringup.commands.common import add_learned_algorithm_argument, input_errors_named
from multicam_bringup.studies.ray_executor import add_ray_argument, executor_for
from multicam_bringup.studies.selection import (
    SELECTION_SEEDS,
    Rule,
    add_rule_arguments,
    candidates,
    check_selection,
    report_selection,
    select,
)
from multicam_common.errors import EXIT_FAILED


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "select",
        help="rank checkpoints (training snapshots) by r_e on selection sequences",
        description="Run each checkpoint of ALGO in-process on selection sequences outside "
        "Table I and rank them by extrinsic reward per frame (what training maximises). "
        "Give the shipped checkpoint as a candidate to compare against it.",
    )
    add_learned_algorithm_argument(parser)
    parser.add_argument(
        "checkpoints",
        nargs="+",
        metavar="CKPT",
        help="checkpoint files, or folders of them (e.g. runs/train/c3_snapshots)",
    )
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=int,
        default=list(SELECTION_SEEDS),
        metavar="SEED",
        help="selection sequences (default: %(default)s); 1000-1010 (Table I) are refused",
    )
    parser.add_argument(
        "--frames", type=int, default=None, help="frames per sequence (default: all 1000)"
    )
    parser.add_argument("--copy-best", default=None, metavar="PATH", help="copy the winner here")
    parser.add_argument("--json", default=None, metavar="FILE", help="write the ranking here")
    parser.add_argument(
        "--plot",
        default=None,
        metavar="PNG",
        help="plot r_e and M_R of every candidate against its training frames",
    )
    add_rule_arguments(parser)
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    add_ray_argument(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """The ``select`` command; returns the exit code (1: no candidate within the limits)."""
    from pathlib import Path

    rule = Rule.from_args(args, args.rule)
    with input_errors_named():
        check_selection(args.seeds, rule)
        paths = candidates(args.checkpoints)
        logs = Path(args.json).parent / "select_logs" if args.json else None
        with executor_for(args.ray, args.quiet) as executor:
            selection = select(executor, args.algorithm, paths, args.seeds, args.frames, rule, logs)
    eligible = report_selection(selection, args.copy_best, args.json, args.plot)
    return 0 if eligible else EXIT_FAILED
