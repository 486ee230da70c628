"""``multicam train``: train a learned algorithm with A3C + ICM (see docs/training.md)."""

from __future__ import annotations

import argparse
import sys

LEARNED = ("q3d", "c1", "c2", "c3", "jerk")


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train q3d, c1, c2, c3 or jerk with A3C + ICM",
        description="Train a learned camera-positioning policy with asynchronous advantage "
        "actor-critic workers and an intrinsic curiosity module, on training sequences only "
        "(never the test seed 1000). Writes OUT/ALGO.pt, OUT/ALGO_log.csv and "
        "OUT/ALGO_curve.png; Ctrl-C stops cleanly and leaves a usable checkpoint.",
    )
    parser.add_argument(
        "algorithm", choices=LEARNED, metavar="ALGO", help="one of " + ", ".join(LEARNED)
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help="worker processes, one core each (default 2)",
    )
    parser.add_argument(
        "--frames",
        type=int,
        default=None,
        metavar="F",
        help="total training frames to reach (default: the algorithm's "
        "default_frames); with --resume, training continues up to F",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=0,
        metavar="S",
        help="run seed: picks the training sequences and random streams",
    )
    parser.add_argument(
        "--out", default="runs/train", metavar="DIR", help="output directory (default runs/train)"
    )
    parser.add_argument(
        "--resume", action="store_true", help="continue from DIR/ALGO.pt and its frame count"
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from multicam_policy.checkpoint import CheckpointError
    from multicam_policy.config import TrainingConfigError
    from multicam_policy.train import TrainingError, train

    try:
        result = train(
            args.algorithm,
            workers=args.workers,
            frames=args.frames,
            seed=args.seed,
            out_dir=args.out,
            resume=args.resume,
            progress=not args.quiet,
        )
    except (TrainingError, CheckpointError, TrainingConfigError) as error:
        print(f"multicam train: {error}", file=sys.stderr)
        return 2
    state = "interrupted at" if result.interrupted else "trained"
    print(f"{state} {result.frames} frames: {result.checkpoint}, {result.log}, {result.curve}")
    return 130 if result.interrupted else 0
