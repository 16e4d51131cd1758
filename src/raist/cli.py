"""The ``raist`` command: subcommands only; it fills the config dataclasses and calls the library.

Each subcommand has an ``_add_<name>`` function that declares its flags and a ``_run_<name>``
function that builds configs from the parsed flags and calls into the package.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from raist import __version__


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2, no traceback."""


# --------------------------------------------------------------------------- demo


def _add_demo(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser("demo", help="simulate, train, identify and evaluate on a small benchmark")
    p.add_argument("--out", default="runs/demo", help="output folder (default: runs/demo)")
    p.add_argument("--quick", action=argparse.BooleanOptionalAction, default=False,
                   help="tiny version (seconds), as the tests run it")
    p.set_defaults(func=_run_demo)


def _run_demo(args: argparse.Namespace) -> int:
    print("raist demo: the end-to-end demo (simulate, train, identify, evaluate) is not built yet.")
    return 0


# --------------------------------------------------------------------------- main


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="raist",
        description="Risk-aware driving-scene understanding with spatio-temporal traffic graphs.",
    )
    parser.add_argument("--version", action="version", version=f"raist {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    _add_demo(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``raist`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except CommandError as err:
        print(f"raist {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"raist {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
