"""The ``raist`` command: subcommands only; it fills the config dataclasses and calls the library.

Each subcommand has an ``add_<name>`` function that declares its flags and a ``run_<name>``
function that builds configs from the parsed flags and calls into the package; heavy imports
happen inside the ``run_`` functions, so ``raist --help`` stays fast.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from raist import __version__
from raist.cli.bench import add_benchmark
from raist.cli.errors import CommandError
from raist.cli.evaluate import add_baseline, add_evaluate, add_fit_release
from raist.cli.hdd import add_hdd
from raist.cli.run import add_demo, add_identify, add_train
from raist.cli.sim import add_merge_shards, add_show, add_simulate
from raist.cli.video import add_extract

__all__ = ["CommandError", "build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every subcommand."""
    parser = argparse.ArgumentParser(
        prog="raist",
        description="Risk-aware driving-scene understanding with spatio-temporal traffic graphs.",
    )
    parser.add_argument("--version", action="version", version=f"raist {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    add_demo(sub)
    add_train(sub)
    add_identify(sub)
    add_simulate(sub)
    add_merge_shards(sub)
    add_evaluate(sub)
    add_baseline(sub)
    add_fit_release(sub)
    add_benchmark(sub)
    add_extract(sub)
    add_hdd(sub)
    add_show(sub)
    return parser


def end_progress_bars() -> None:
    """Close the progress bars that an error left open, so that its message starts a line.

    A bar draws itself with a carriage return and no newline; a message written while one is
    open goes on the bar's line. Closing a bar writes its last state and the newline.
    """
    std = sys.modules.get("tqdm.std")
    if std is not None:
        for bar in list(std.tqdm._instances):
            bar.close()


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``raist`` console script."""
    parser = build_parser()
    args = parser.parse_args(argv)
    args.command_line = ["raist", *(sys.argv[1:] if argv is None else argv)]
    try:
        return int(args.func(args) or 0)
    except CommandError as err:
        end_progress_bars()
        print(f"raist {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        end_progress_bars()
        print(f"raist {args.command}: interrupted", file=sys.stderr)
        return 130
    except Exception as err:
        # a damaged or missing input file, an output that cannot be written: what the command
        # did not catch itself is still one line that names the file (imported here, so that
        # `raist --help` loads no numpy)
        from raist.data.clip import ClipValidationError
        from raist.io import error_message

        if not isinstance(err, ClipValidationError | OSError):
            raise
        end_progress_bars()
        print(f"raist {args.command}: error: {error_message(err)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
