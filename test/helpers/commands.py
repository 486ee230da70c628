"""``multicam`` command lines as the tests spell them, and running one in its own process.

:func:`multicam_run_argv` and :func:`compare_argv` build the words after ``multicam``
(what ``cli.main`` takes); ``[*MULTICAM, *words]`` is the same command as a process of
its own, and :func:`run_multicam` runs it to the end.
"""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

MULTICAM = (sys.executable, "-m", "multicam_bringup.cli")
"""``multicam`` as a process of its own: this interpreter on the CLI module."""

ANY_SMOOTH_CANDIDATE = (
    "--max-jerk-fraction",
    "100",
    "--min-path-mm",
    "0",
    "--min-late-path-mm",
    "0",
)
"""``select --rule smooth`` limits every candidate meets (a tiny network moves little)."""


def cli_options(**options: object) -> list[str]:
    """Each keyword as its flag: ``frames=60`` -> ``--frames 60``, ``driver_backend="sim"``
    -> ``--driver-backend sim``; a list or tuple gives several values, True a bare flag;
    None and False are left out."""
    words: list[str] = []
    for name, value in options.items():
        if value is None or value is False:
            continue
        flag = "--" + name.replace("_", "-")
        if value is True:
            words.append(flag)
        elif isinstance(value, list | tuple):
            words += [flag, *map(str, value)]
        else:
            words += [flag, str(value)]
    return words


def set_flags(values: Mapping[str, object]) -> list[str]:
    """``--set NAME=VALUE`` for each of ``values`` (``multicam train``'s config overrides)."""
    return [word for name, value in values.items() for word in ("--set", f"{name}={value}")]


def multicam_run_argv(
    out: Path, *extra: str, algorithm: str = "random", **options: object
) -> list[str]:
    """``run --algorithm ALGORITHM [--OPTION VALUE ...] --out OUT [EXTRA ...]``.

    Args:
        out: the run's folder.
        extra: words put after the rest, as they are.
        algorithm: ``--algorithm``.
        options: further flags, as :func:`cli_options` spells them (``seed=1000``,
            ``mode="realtime"``, ``domain_id=7``, ...).
    """
    return ["run", "--algorithm", algorithm, *cli_options(**options), "--out", str(out), *extra]


def compare_argv(out: Path, algorithms: Sequence[str], *extra: str, **options: object) -> list[str]:
    """``compare --algorithms ALGORITHM ... [--OPTION VALUE ...] --out OUT [EXTRA ...]``
    (``seeds=("1000", "1001")``, ``frames=60``, ``domain_id=7``, ...)."""
    return [
        "compare",
        "--algorithms",
        *algorithms,
        *cli_options(**options),
        "--out",
        str(out),
        *extra,
    ]


def run_multicam(
    words: Sequence[str], env: dict[str, str] | None = None, timeout_s: float = 300.0
) -> subprocess.CompletedProcess[str]:
    """``multicam WORDS`` in its own process, to the end: its exit code and text output."""
    return subprocess.run(
        [*MULTICAM, *words],
        check=False,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout_s,
    )


def log_tails(out: Path, characters: int = 500) -> dict[str, str]:
    """The last ``characters`` of each node log of the run in ``out`` (``out/logs``)."""
    return {path.name: path.read_text()[-characters:] for path in (out / "logs").glob("*.log")}


def graph_run(out: Path, *extra: str, **options: object) -> Path:
    """``multicam run`` in this process (``cli.main``) with :func:`multicam_run_argv`'s
    words; fails with the tails of the node logs unless it exits 0. Returns ``out``."""
    from multicam_bringup import cli

    status = cli.main(multicam_run_argv(out, *extra, **options))
    assert status == 0, log_tails(out)
    return out
