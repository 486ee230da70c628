"""The ``multicam`` command: one sub-command per module in :mod:`multicam_bringup.commands`.

Each command module defines ``register(subparsers)`` which adds its parser and sets
``func`` (a callable taking the parsed arguments and returning an exit code).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from multicam_common.errors import EXIT_ERROR, EXIT_INTERRUPTED, MulticamError

COMMANDS = (
    "episode",
    "run",
    "evaluate",
    "bag",
    "train",
    "select",
    "compare",
    "sweep",
    "train-sweep",
    "checkpoint",
    "lifecycle",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="multicam",
        description="Curiosity-driven, smoothness-constrained multicamera positioning.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        module_name = f"multicam_bringup.commands.{name.replace('-', '_')}"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as error:
            if error.name == module_name:
                continue  # not built yet
            raise
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except MulticamError as error:  # a named error the command did not turn into a line
        print(f"multicam {args.command}: error: {error}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
