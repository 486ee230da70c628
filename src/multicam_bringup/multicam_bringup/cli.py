"""The ``multicam`` command: one sub-command per module in :mod:`multicam_bringup.commands`.

Each command module defines ``register(subparsers)`` which adds its parser and sets
``func`` (a callable taking the parsed arguments and returning an exit code); a command
with sub-commands stores the one given as ``<command>_command`` (``bag_command``).

A command raises what stops it. :func:`main` alone turns a :class:`MulticamError` or an
``OSError`` into one line on stderr, ``multicam COMMAND: error: MESSAGE`` (``multicam
COMMAND: MESSAGE`` for the commands in :data:`UNTAGGED_ERROR_LINES`), and exit status
:data:`EXIT_ERROR`; a Ctrl-C the command does not handle is ``interrupted`` and
:data:`EXIT_INTERRUPTED`.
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

# the commands whose error line is ``multicam COMMAND: MESSAGE``, without ``error:``
UNTAGGED_ERROR_LINES = frozenset(
    {"checkpoint", "episode", "lifecycle", "run", "select", "sweep", "train", "train-sweep"}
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


def command_name(args: argparse.Namespace) -> str:
    """The command as typed, with its sub-command: ``run``, ``bag info``."""
    sub_command = getattr(args, f"{args.command.replace('-', '_')}_command", None)
    return f"{args.command} {sub_command}" if sub_command else args.command


def error_line(args: argparse.Namespace, error: BaseException) -> str:
    """The one line ``multicam`` prints for an error that stopped a command."""
    tag = "" if args.command in UNTAGGED_ERROR_LINES else "error: "
    return f"multicam {command_name(args)}: {tag}{error}"


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (MulticamError, OSError) as error:
        print(error_line(args, error), file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
