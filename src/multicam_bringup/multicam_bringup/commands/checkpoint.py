"""``multicam checkpoint export|info``: the inference checkpoints that ship, and what a file holds.

``export TRAINING_CKPT OUT`` writes the inference checkpoint of a training-run checkpoint
(what ``multicam train`` writes): the same weights bit for bit, the configs, frames and
run record, without the Adam moments, and with ``run.exported_from`` (the source's path
and SHA-256). ``info CKPT`` prints a checkpoint's kind, algorithm, frames, size and the
commands it was trained with. A bad file is one line on stderr and exit code 2
(docs/training.md, "Checkpoints").
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``checkpoint`` with its ``export`` and ``info`` sub-commands."""
    parser = subparsers.add_parser(
        "checkpoint",
        help="export a training-run checkpoint for inference (export), describe one (info)",
        description=__doc__.split("\n\n")[0],
    )
    commands = parser.add_subparsers(dest="checkpoint_command", metavar="SUBCOMMAND", required=True)
    export = commands.add_parser(
        "export",
        help="write the inference checkpoint (weights and configs, no optimizer state)",
        description="Write the inference checkpoint of a training-run checkpoint: the same "
        "weights bit for bit, configs, frames and run record, no Adam moments. It "
        "evaluates, selects and warm-starts (--init-from) like the training-run one; "
        "--resume needs the training-run one.",
    )
    export.add_argument("source", type=Path, metavar="TRAINING_CKPT", help="from multicam train")
    export.add_argument("out", type=Path, metavar="OUT", help="the inference checkpoint to write")
    export.set_defaults(func=run_export)
    info = commands.add_parser("info", help="a checkpoint's kind, algorithm, frames, commands")
    info.add_argument("checkpoint", type=Path, metavar="CKPT", help="a .pt checkpoint")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.set_defaults(func=run_info)


def run_export(args: argparse.Namespace) -> int:
    from multicam_policy.checkpoint import export_inference_checkpoint

    size_before = args.source.stat().st_size if args.source.is_file() else 0
    path = export_inference_checkpoint(args.source, args.out)
    size = path.stat().st_size
    print(f"{path}: {size / 2**20:.2f} MB (from {args.source}, {size_before / 2**20:.2f} MB)")
    return 0


def describe(path: Path) -> dict:
    """What ``info`` prints: kind, algorithm, frames, bytes and the run record.

    Raises:
        CheckpointError: ``path`` is missing or not a multicam checkpoint.
    """
    from multicam_policy.checkpoint import load_checkpoint

    checkpoint = load_checkpoint(path)
    return {
        "path": str(path),
        "kind": "inference" if checkpoint.inference_only else "training-run",
        "algorithm": checkpoint.algorithm,
        "frames": checkpoint.frames,
        "bytes": path.stat().st_size,
        "run": checkpoint.run,
    }


def run_info(args: argparse.Namespace) -> int:
    description = describe(args.checkpoint)
    if args.json:
        print(json.dumps(description, indent=2))
        return 0
    run = description["run"]
    lines = [
        f"{description['path']}: {description['kind']} checkpoint of {description['algorithm']}, "
        f"{description['frames']} frames, {description['bytes'] / 2**20:.2f} MB",
        *(f"  trained by: {command}" for command in run.get("previous_commands", [])),
    ]
    if run.get("command"):
        lines.append(f"  trained by: {run['command']}")
    if "init_from" in run:
        lines.append(f"  warm-started from: {run['init_from']['path']}")
    if "exported_from" in run:
        source = run["exported_from"]
        lines.append(f"  exported from: {source['path']} (sha256 {source['sha256']})")
    print("\n".join(lines))
    return 0
