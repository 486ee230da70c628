"""``multicam train``: train a learned algorithm with A3C + ICM (see docs/training.md)."""

from __future__ import annotations

import argparse
from typing import Any

from multicam_bringup.commands.common import (
    add_learned_algorithm_argument,
    input_errors_named,
    parse_overrides,
)
from multicam_bringup.studies.training import command_line
from multicam_common.errors import EXIT_INTERRUPTED, EXIT_OK


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "train",
        help="train q3d, c1, c2, c3 or jerk with A3C + ICM",
        description="Train a learned camera-positioning policy with asynchronous advantage "
        "actor-critic workers and an intrinsic curiosity module, on training sequences only "
        "(never the test seed 1000). Writes OUT/ALGO.pt, OUT/ALGO_log.csv and "
        "OUT/ALGO_curve.png; Ctrl-C stops cleanly and leaves a usable checkpoint.",
    )
    add_learned_algorithm_argument(parser)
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
    parser.add_argument(
        "--init-from",
        default=None,
        metavar="CKPT",
        help="start a new run from this checkpoint's weights (another algorithm's too: "
        "jerk from c3, the new move-history inputs starting at zero weight); fresh Adam, "
        "frames from 0, this run's own --set/--scene configs",
    )
    parser.add_argument(
        "--snapshot-every",
        type=int,
        default=0,
        metavar="F",
        help="also keep a checkpoint every F frames in DIR/ALGO_snapshots/ (default 0: "
        "none); pick one with multicam select",
    )
    parser.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a training hyperparameter (see docs/training.md), e.g. "
        "--set entropy_coef=0.02; repeatable; recorded in the checkpoint",
    )
    parser.add_argument(
        "--scene",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="override a scene/reward parameter, e.g. --scene motion_penalty_scale=0.5 "
        "(the kappa_m sweep); repeatable; recorded in the checkpoint",
    )
    parser.add_argument(
        "--imitate",
        default=None,
        metavar="TEACHER",
        help="behaviour cloning instead of A3C: fit the network to TEACHER's moves (planner) "
        "on --frames frames of its demonstrations (docs/training.md); with --init-from an "
        "earlier clone, that student acts on part of the decisions (DAgger); continue with "
        "A3C through --init-from",
    )
    parser.add_argument(
        "--imitate-set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="with --imitate: a cloning setting (noise, epochs, batch_size, learning_rate, "
        "value_weight); repeatable",
    )
    parser.add_argument(
        "--planner-set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="with --imitate planner: a planner setting (docs/spec.md, 'The planner'); repeatable",
    )
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func=run)


def configs_from_args(args: argparse.Namespace) -> tuple[Any, dict | None]:
    """The training config and scene config dict a ``multicam train`` command line asks for.

    ``(None, None)`` stands for the defaults (and, with ``--resume``, the checkpoint's).

    Raises:
        ValueError, TrainingConfigError, ConfigError: a malformed or invalid override.
    """
    from multicam_policy.config import default_config
    from multicam_sim.config import SceneConfig

    overrides, scene_overrides = parse_overrides(args.set), parse_overrides(args.scene)
    if args.resume and (overrides or scene_overrides):
        raise ValueError("--resume continues with the checkpoint's configs; drop --set/--scene")
    config = default_config(args.algorithm).replace(**overrides) if overrides else None
    scene_config = SceneConfig().replace(**scene_overrides).to_dict() if scene_overrides else None
    return config, scene_config


def imitation_command_line(args: argparse.Namespace) -> str:
    """The ``multicam train --imitate`` command line of a cloning run, as given."""
    words = [f"multicam train {args.algorithm} --imitate {args.imitate} --workers {args.workers}"]
    words.append(f"--frames {args.frames} --seed {args.seed}")
    if args.init_from:
        words.append(f"--init-from {args.init_from}")
    flags = {
        "--set": args.set,
        "--scene": args.scene,
        "--imitate-set": args.imitate_set,
        "--planner-set": args.planner_set,
    }
    for flag, pairs in flags.items():
        words += [f"{flag} {pair}" for pair in pairs]
    return " ".join(words)


def run_imitation(args: argparse.Namespace) -> int:
    from multicam_policy.imitation import ImitationConfig, ImitationError, imitate

    with input_errors_named():  # the imitation, training and planner errors are ValueErrors
        if args.resume or args.snapshot_every:
            raise ImitationError("--imitate makes one checkpoint: no --resume or --snapshot-every")
        if args.frames is None:
            raise ImitationError("--imitate needs --frames (the demonstration frames)")
        config, scene_config = configs_from_args(args)
        settings = ImitationConfig().replace(**parse_overrides(args.imitate_set))
        path = imitate(
            args.algorithm,
            args.imitate,
            frames=args.frames,
            out_dir=args.out,
            seed=args.seed,
            workers=args.workers,
            config=config,
            scene_config=scene_config,
            settings=settings,
            planner_settings=parse_overrides(args.planner_set),
            student=args.init_from,
            command=imitation_command_line(args),
            progress=not args.quiet,
        )
    print(f"cloned {args.imitate} into {path}")
    return 0


def run(args: argparse.Namespace) -> int:
    if args.imitate is not None:
        return run_imitation(args)
    from multicam_policy.train import train

    with input_errors_named():
        config, scene_config = configs_from_args(args)
        result = train(
            args.algorithm,
            workers=args.workers,
            frames=args.frames,
            seed=args.seed,
            out_dir=args.out,
            resume=args.resume,
            config=config,
            scene_config=scene_config,
            progress=not args.quiet,
            init_from=args.init_from,
            snapshot_every=args.snapshot_every,
            command_line=command_line,
        )
    state = "interrupted at" if result.interrupted else "trained"
    print(f"{state} {result.frames} frames: {result.checkpoint}, {result.log}, {result.curve}")
    return EXIT_INTERRUPTED if result.interrupted else EXIT_OK
