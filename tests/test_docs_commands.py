"""Every ``raist`` command that the README and docs/ show parses with the current command line.

The docs are how a reader reproduces a table; a flag renamed or removed since a command was
written would fail for them. Commands are read from fenced and indented code blocks,
continuation lines joined. ``$var`` placeholders read as 1 and ``[--flag V]`` as the optional
flag it shows; commands with ``<...>`` or ``...`` (elided flags) are left out.
"""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path

import pytest

from raist.cli import build_parser

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def shown_commands(text: str) -> list[str]:
    """The ``raist ...`` command lines of a markdown text's code blocks, continuations joined."""
    lines = text.splitlines()
    found, fenced, i = [], False, 0
    while i < len(lines):
        stripped = lines[i].strip()
        if stripped.startswith("```"):
            fenced = not fenced
        elif (fenced or lines[i].startswith("    ")) and stripped.startswith("raist "):
            command = stripped
            while command.endswith("\\") and i + 1 < len(lines):
                i += 1
                command = command[:-1].rstrip() + " " + lines[i].strip()
            found.append(re.sub(r"\s+#.*$", "", command))
        i += 1
    return found


def _argv(command: str) -> list[str] | None:
    if "<" in command or "..." in command:
        return None
    command = re.sub(r"\$\{?\w+\}?", "1", command).replace("[", "").replace("]", "")
    return shlex.split(command)[1:]


def test_shown_commands_are_read_from_blocks() -> None:
    text = ("Run\n\n```\nraist train --data d \\\n    --out r   # a comment\n```\n\n"
            "    raist evaluate --data d --predictions p.jsonl\n\nraist prose is not a command\n")
    assert shown_commands(text) == ["raist train --data d --out r",
                                    "raist evaluate --data d --predictions p.jsonl"]
    assert _argv("raist train --seed $seed [--epochs 2]") == ["train", "--seed", "1",
                                                               "--epochs", "2"]
    assert _argv("raist train <the flags>") is None


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_every_shown_command_parses(doc: Path) -> None:
    parser, failed = build_parser(), []
    for command in shown_commands(doc.read_text()):
        argv = _argv(command)
        if argv is None:
            continue
        err = io.StringIO()
        try:
            with contextlib.redirect_stderr(err):
                parser.parse_args(argv)
        except SystemExit as done:
            if done.code:
                failed.append(f"{command[:120]}: {err.getvalue().strip().splitlines()[-1]}")
    assert not failed, "\n".join(failed)


def test_readme_python_example_names_the_demo_run_folders() -> None:
    """The README's Python example loads the two networks that ``raist demo`` trains."""
    from raist.config import DemoConfig
    from raist.demo import member_configs

    text = (ROOT / "README.md").read_text()
    run = re.search(r'^run = "runs/demo/([^"]+)"$', text, re.MULTILINE)
    assert run is not None, "the README's Python example no longer sets run"
    loaded = re.findall(r'load_model\(f"\{run\}([^"]*)/best\.pt"\)', text)
    shown = [f"{run.group(1)}{suffix}" for suffix in loaded]
    assert shown == [f"run-{m.variant}" for m in member_configs(DemoConfig())]
