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


def _demo_parser():
    import argparse

    from raist.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    return sub.choices["demo"]


def test_the_demo_help_states_the_demo_config_defaults() -> None:
    import dataclasses
    import re

    from raist.config import DemoConfig

    defaults = {f.name: getattr(DemoConfig(), f.name) for f in dataclasses.fields(DemoConfig)}
    checked = 0
    for action in _demo_parser()._actions:
        said = re.search(r"\(default: ([^)]+)\)", action.help or "")
        if said is None or defaults.get(action.dest) is None:  # None: said in words
            continue
        value = defaults[action.dest]
        expected = ("on" if value else "off") if isinstance(value, bool) else f"{value:g}" \
            if isinstance(value, float) else str(value)
        assert re.split("[,;]", said.group(1))[0].strip() == expected, (action.dest, said.group(1))
        checked += 1
    assert checked >= 10
