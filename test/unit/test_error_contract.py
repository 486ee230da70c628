"""One error contract: every exception class of the project derives from MulticamError,
through its package's root (multicam_common's is MulticamError itself), and the
``multicam`` command turns one it meets into a single line and exit status 2."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from argparse import Namespace

import pytest

from multicam_common.errors import EXIT_ERROR, MulticamError

from helpers.repo import PACKAGES, ROOT


def project_exception_classes() -> list[type[BaseException]]:
    found = []
    for package_name in PACKAGES:
        package = importlib.import_module(package_name)
        for module_info in pkgutil.walk_packages(package.__path__, f"{package_name}."):
            module = importlib.import_module(module_info.name)
            for _, value in inspect.getmembers(module, inspect.isclass):
                if issubclass(value, BaseException) and value.__module__ == module.__name__:
                    found.append(value)
    return found


def test_every_exception_class_of_the_project_derives_from_multicam_error():
    classes = project_exception_classes()
    assert len(classes) >= 40  # the walk found the packages' errors
    assert [c.__qualname__ for c in classes if not issubclass(c, MulticamError)] == []


PACKAGE_ROOTS = {
    "multicam_common": "multicam_common.errors.MulticamError",
    "multicam_sim": "multicam_sim.errors.MulticamSimError",
    "multicam_policy": "multicam_policy.errors.MulticamPolicyError",
    "multicam_metrics": "multicam_metrics.errors.MulticamMetricsError",
    "multicam_bringup": "multicam_bringup.errors.MulticamBringupError",
}


def test_every_exception_class_derives_from_its_package_s_root():
    assert set(PACKAGE_ROOTS) == set(PACKAGES)
    roots = {}
    for package, dotted in PACKAGE_ROOTS.items():
        module, name = dotted.rsplit(".", 1)
        roots[package] = getattr(importlib.import_module(module), name)
    classes = project_exception_classes()
    outside = [
        f"{c.__module__}.{c.__qualname__}"
        for c in classes
        if not issubclass(c, roots[c.__module__.split(".")[0]])
    ]
    assert outside == []
    assert all(root.__bases__ == (MulticamError,) for root in list(roots.values())[1:])


def main_with_a_failing_command(monkeypatch, argv: list[str], error: BaseException) -> int:
    """``multicam ARGV`` with the command replaced by one that raises ``error``."""
    from multicam_bringup import cli

    def failing(args):
        raise error

    parser = cli.build_parser()
    parse = parser.parse_args
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    failing_args = lambda argv: Namespace(**{**vars(parse(argv)), "func": failing})
    monkeypatch.setattr(parser, "parse_args", failing_args)
    return cli.main(argv)


@pytest.mark.parametrize(
    ("argv", "line"),
    [
        (["bag", "info", "x"], "multicam bag info: error: the file holds no weights"),
        (["checkpoint", "info", "x.pt"], "multicam checkpoint info: the file holds no weights"),
        (["evaluate", "x", "--out", "y"], "multicam evaluate: error: the file holds no weights"),
    ],
)
def test_a_named_error_a_command_raises_is_one_line_and_exit_2(monkeypatch, capsys, argv, line):
    from multicam_policy.checkpoint import CheckpointError

    error = CheckpointError("the file holds no weights")
    assert main_with_a_failing_command(monkeypatch, argv, error) == EXIT_ERROR
    assert capsys.readouterr().err == line + "\n"


def test_an_os_error_a_command_raises_is_one_line_and_exit_2(monkeypatch, capsys):
    error = FileNotFoundError(2, "No such file or directory", "runs/x")
    assert (
        main_with_a_failing_command(monkeypatch, ["evaluate", "x", "--out", "y"], error)
        == EXIT_ERROR
    )
    assert capsys.readouterr().err == (
        "multicam evaluate: error: [Errno 2] No such file or directory: 'runs/x'\n"
    )


def test_no_command_turns_an_error_into_a_line_or_exit_2_itself():
    commands = ROOT / "src/multicam_bringup/multicam_bringup/commands"
    found = [
        f"{path.name}:{number}: {line.strip()}"
        for path in sorted(commands.glob("*.py"))
        for number, line in enumerate(path.read_text().splitlines(), 1)
        if "return EXIT_ERROR" in line or ": error:" in line
    ]
    assert found == []  # raise instead: cli.main prints the line and exits 2


@pytest.mark.parametrize("builtin", [ValueError, RuntimeError])
def test_the_named_errors_are_still_the_builtins_they_refine(builtin):
    refining = [c for c in project_exception_classes() if issubclass(c, builtin)]
    assert refining  # callers that catch ValueError / RuntimeError keep catching them
