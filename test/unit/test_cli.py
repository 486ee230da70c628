"""The `multicam` command: every sub-command is registered and its help renders."""

from __future__ import annotations

import pytest

from multicam_bringup import cli


@pytest.mark.parametrize("command", cli.COMMANDS)
def test_every_sub_command_prints_its_help(command, capsys):
    with pytest.raises(SystemExit) as exited:
        cli.main([command, "--help"])
    assert exited.value.code == 0
    assert f"multicam {command}" in capsys.readouterr().out
