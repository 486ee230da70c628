"""Argument helpers shared by the ``multicam`` sub-commands."""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from multicam_bringup.errors import MulticamBringupError
from multicam_common.errors import MulticamError
from multicam_common.files import write_json
from multicam_common.names import ALGORITHMS, LEARNED_ALGORITHMS, MODES, TEST_SEED

FOXGLOVE_PORT = 8765  # multicam_metrics.bags.foxglove_view.DEFAULT_PORT (not imported: it is slow)


def add_learned_algorithm_argument(parser: argparse.ArgumentParser) -> None:
    """The positional ALGO of ``train``, ``select`` and ``train-sweep``: a learned algorithm."""
    parser.add_argument(
        "algorithm",
        choices=LEARNED_ALGORITHMS,
        metavar="ALGO",
        help="one of " + ", ".join(LEARNED_ALGORITHMS),
    )


def add_episode_arguments(
    parser: argparse.ArgumentParser, default_algorithm: str = "static"
) -> None:
    """--algorithm, --seed, --frames, --checkpoint: what picks one run."""
    parser.add_argument(
        "--algorithm",
        default=default_algorithm,
        choices=ALGORITHMS,
        help="camera-movement algorithm (default: %(default)s)",
    )
    parser.add_argument(
        "--seed",
        type=int,
        default=TEST_SEED,
        help="surgical sequence; 1000 is the test sequence (default: %(default)s)",
    )
    parser.add_argument(
        "--frames",
        type=int,
        default=None,
        help="frames to run (default: the test sequence's 1000; any number: the scene goes on "
        "past it; `multicam run --mode realtime --frames 0` runs until Ctrl-C / SIGTERM)",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="policy checkpoint for a learned algorithm (default: the shipped one)",
    )
    add_planner_settings_argument(parser)


def add_planner_settings_argument(parser: argparse.ArgumentParser) -> None:
    """--planner-set NAME=VALUE ...: settings of the planner (docs/metrics.md)."""
    parser.add_argument(
        "--planner-set",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="a setting of the planner algorithm, e.g. --planner-set reconstruct_weight=2 "
        "(repeatable; docs/results.md)",
    )


def planner_settings_text(args: argparse.Namespace) -> str:
    """The ``--planner-set`` pairs as one string (the policy node's planner_settings)."""
    return " ".join(getattr(args, "planner_set", []) or [])


def add_foxglove_argument(parser: argparse.ArgumentParser, what: str) -> None:
    """--foxglove [PORT]: stream ``what`` to Foxglove on ws://127.0.0.1:PORT."""
    parser.add_argument(
        "--foxglove",
        type=int,
        nargs="?",
        const=FOXGLOVE_PORT,
        default=None,
        metavar="PORT",
        help=f"stream {what} to Foxglove on ws://127.0.0.1:PORT (default {FOXGLOVE_PORT})",
    )


def add_seeds_argument(parser: argparse.ArgumentParser) -> None:
    """--seeds SEED ...: the surgical sequences of a multi-run command (default: 1000)."""
    parser.add_argument(
        "--seeds",
        nargs="+",
        type=int,
        default=[TEST_SEED],
        metavar="SEED",
        help="surgical sequences; 1000 is the test sequence (default: %(default)s)",
    )


def summary_table(summary: dict) -> str:
    """A short plain-text table of a run summary (visual and motion means)."""
    lines = [
        f"algorithm {summary['algorithm']}  seed {summary['seed']}  frames {summary['frames']}"
    ]
    visual = summary["visual"]
    lines.append("  ".join(f"{name} {visual[name]:.3f}" for name in ("M_V", "M_R", "M_TR", "M_AR")))
    motion = summary.get("motion")
    if motion:
        for metric in ("M_J", "M_S"):
            values = motion[metric]
            cams = ", ".join(f"{values[f'camera{i}']:.3f}" for i in (1, 2, 3))
            lines.append(
                f"{metric} (camera1, camera2, camera3) = ({cams}), all {values['all']:.3f}"
            )
        if "path_mm" in motion:
            paths = ", ".join(f"{motion['path_mm'][f'camera{i}']:.1f}" for i in (1, 2, 3))
            after = motion["path_mm_after_frame_200"]["all"]
            lines.append(
                f"path mm (camera1, camera2, camera3) = ({paths}), after frame 200 {after:.1f}"
                f" (mean), moving on {100 * motion['moving_fraction']['all']:.1f}% of frames"
            )
        if "reversals_per_s" in motion:
            rates = motion["reversals_per_s"]
            reversals = ", ".join(f"{rates[f'camera{i}']:.2f}" for i in (1, 2, 3))
            efficiency = ", ".join(
                "-" if value is None else f"{value:.2f}"
                for value in (motion["path_efficiency"][f"camera{i}"] for i in (1, 2, 3))
            )
            lines.append(
                f"reversals/s (camera1, camera2, camera3) = ({reversals}); "
                f"path efficiency = ({efficiency})"
            )
    return "\n".join(lines)


class InputError(MulticamBringupError, ValueError):
    """A builtin ``ValueError`` the core raised for a command's input, with its message
    unchanged (see :func:`input_errors_named`)."""


@contextmanager
def input_errors_named() -> Iterator[None]:
    """Raise a plain ``ValueError`` met inside as an :class:`InputError` with the same
    message, so that ``multicam`` prints it as one line; a :class:`MulticamError` passes
    unchanged."""
    try:
        yield
    except MulticamError:
        raise
    except ValueError as error:
        raise InputError(str(error)) from None


class SettingsMismatchError(MulticamBringupError, ValueError):
    """A study folder's settings file is not JSON, or the folder holds work made with other
    settings.

    ``differences`` names each differing setting (``"frames: recorded 100, now 80"``) and
    ``entries`` each differing entry, ``key -> (recorded, now)``; both are empty when the
    file is not JSON.
    """

    def __init__(
        self,
        path: Path,
        differences: list[str] | None = None,
        entries: dict[str, tuple] | None = None,
        problem: str = "",
    ) -> None:
        self.path, self.differences, self.entries = path, differences or [], entries or {}
        self.problem = problem
        super().__init__(self.worded("work made", "entry"))

    def worded(self, holds: str, entry_name: str) -> str:
        """The message, with the folder's work said as ``holds`` (``DIR holds <holds> with
        other settings (...); choose another --out``) and each differing entry named
        ``<entry_name> <key>``."""
        if self.problem:
            return f"{self.path} is not JSON ({self.problem}); choose another --out"
        named = [
            f"{entry_name} {key}: recorded {recorded}, now {now}"
            for key, (recorded, now) in self.entries.items()
        ]
        return (
            f"{self.path.parent} holds {holds} with other settings "
            f"({'; '.join(self.differences + named)}); choose another --out"
        )


def record_settings(path: Path, settings: dict, section: str, entries: dict) -> None:
    """Record a study folder's settings in ``path`` (JSON), or check them against it.

    ``settings`` must equal what is recorded; ``entries`` (one per algorithm, point, ...)
    go under ``section``: new ones are added, a recorded one must be equal.

    Raises:
        SettingsMismatchError: the file is not JSON, or the folder holds work made with
            other settings (the message lists each difference).
    """
    recorded: dict = {}
    if path.exists():
        try:
            recorded = json.loads(path.read_text())
        except json.JSONDecodeError as problem:
            raise SettingsMismatchError(path, problem=str(problem)) from None
        differences = [
            f"{key}: recorded {recorded.get(key)!r}, now {value!r}"
            for key, value in settings.items()
            if recorded.get(key) != value
        ]
        known = recorded.get(section, {})
        changed = {
            key: (known[key], entry)
            for key, entry in entries.items()
            if key in known and known[key] != entry
        }
        if differences or changed:
            raise SettingsMismatchError(path, differences, changed)
    known = recorded.get(section, {})
    write_json(path, {**recorded, **settings, section: {**known, **entries}})


def add_mode_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    """``--mode`` (lockstep or realtime, default lockstep)."""
    parser.add_argument("--mode", choices=MODES, default="lockstep", help=help_text)


def parse_threshold(text: str) -> float | dict[str, float]:
    """``"X"`` (both metrics) or ``"M_J=X,M_S=Y"`` (either or both) -> a comfort threshold."""
    try:
        if "=" not in text:
            return float(text)
        thresholds = {}
        for part in text.split(","):
            name, value = part.split("=", 1)
            name = name.strip()
            if name not in ("M_J", "M_S"):
                raise ValueError(f"unknown metric {name!r}")
            thresholds[name] = float(value)
        return thresholds
    except ValueError as error:
        raise argparse.ArgumentTypeError(
            f"expected a number or M_J=X,M_S=Y, got {text!r} ({error})"
        ) from None


def parse_overrides(pairs: list[str]) -> dict:
    """``["a=1", "b=[0.5, 0.25, 0.25]"]`` -> ``{"a": 1, "b": [0.5, 0.25, 0.25]}`` (YAML values).

    ``3e-4`` is the number 0.0003 (plain YAML 1.1 would read it as a string).
    """
    import yaml

    from multicam_sim.config import yaml_numbers

    overrides = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"override {pair!r} is not NAME=VALUE")
        overrides[name.strip()] = yaml_numbers(yaml.safe_load(value))
    return overrides
