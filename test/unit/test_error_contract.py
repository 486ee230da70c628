"""One error contract: every exception class of the project derives from MulticamError,
and the ``multicam`` command turns one it meets into a single line and exit status 2."""

from __future__ import annotations

import importlib
import inspect
import pkgutil
from argparse import Namespace

import pytest

from multicam_common.errors import EXIT_ERROR, MulticamError

from helpers.repo import PACKAGES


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


def test_a_named_error_a_command_does_not_handle_is_one_line_and_exit_2(monkeypatch, capsys):
    from multicam_bringup import cli
    from multicam_policy.checkpoint import CheckpointError

    def failing(args):
        raise CheckpointError("the file holds no weights")

    parser = cli.build_parser()
    parse = parser.parse_args
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    failing_args = lambda argv: Namespace(**{**vars(parse(argv)), "func": failing})
    monkeypatch.setattr(parser, "parse_args", failing_args)
    assert cli.main(["checkpoint", "info", "x.pt"]) == EXIT_ERROR
    assert capsys.readouterr().err == "multicam checkpoint: error: the file holds no weights\n"


@pytest.mark.parametrize("builtin", [ValueError, RuntimeError])
def test_the_named_errors_are_still_the_builtins_they_refine(builtin):
    refining = [c for c in project_exception_classes() if issubclass(c, builtin)]
    assert refining  # callers that catch ValueError / RuntimeError keep catching them
