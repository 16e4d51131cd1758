"""Every subcommand prints its help: a help text argparse cannot format fails here."""

from __future__ import annotations

import pytest

from raist.cli import main

COMMANDS = [["benchmark"], ["train"], ["identify"], ["demo"], ["simulate"], ["merge-shards"],
            ["show"], ["evaluate"], ["baseline"], ["extract"], ["hdd", "prepare"]]


@pytest.mark.parametrize("command", COMMANDS, ids=" ".join)
def test_help_prints(command: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as done:
        main([*command, "--help"])
    assert done.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: raist " + " ".join(command))
