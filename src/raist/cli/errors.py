"""The one exception the command turns into a one-line message, and the checks that raise it."""

from __future__ import annotations

import os


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2, no traceback."""


def check_outputs(**flags: str | os.PathLike[str] | None) -> None:
    """Check each given output file (``flag=path``) before the command's work starts.

    Raises:
        CommandError: naming the flag and the path when it is a folder or cannot be written.
    """
    from raist.io import check_output_file, error_message

    for flag, path in flags.items():
        if path is None:
            continue
        try:
            check_output_file(path)
        except OSError as err:
            raise CommandError(f"--{flag.replace('_', '-')}: {error_message(err)}") from None
