"""The one exception the command turns into a one-line message."""


class CommandError(Exception):
    """A user-facing error: printed as one line, exit status 2, no traceback."""
