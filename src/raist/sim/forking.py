"""Run a function in a forked copy of this process and get its (pickled) result back.

A forked libsumo process holds an exact copy of the simulation, so a branch of the world can be
re-run in a child while the parent's simulation stays untouched (SUMO_NOTES: fork-based
counterfactuals are exact and deterministic; in-process ``loadState`` is not).
"""

from __future__ import annotations

import os
import pickle
import traceback
from collections.abc import Callable
from typing import TypeVar

R = TypeVar("R")


#: exceptions that mean the code is wrong, not that the simulated scene failed
CODE_ERRORS = (NameError, TypeError, AttributeError, ImportError, SyntaxError)


class ForkError(RuntimeError):
    """The forked child failed; the message carries its traceback.

    Attributes:
        code_error: the child raised one of ``CODE_ERRORS`` (a bug, which a retry repeats).
    """

    def __init__(self, message: str, *, code_error: bool = False) -> None:
        super().__init__(message)
        self.code_error = code_error


def fork_call(fn: Callable[[], R]) -> R:
    """Call ``fn()`` in a forked child and return its result.

    The child writes its pickled result (or its traceback) to a pipe and leaves with
    ``os._exit``, so no atexit handler, buffered output or simulation teardown runs twice.

    Raises:
        ForkError: when the child raised or died; ``code_error`` says whether it raised one
            of ``CODE_ERRORS``.
    """
    read_fd, write_fd = os.pipe()
    pid = os.fork()
    if pid == 0:  # child
        os.close(read_fd)
        code = 0
        try:
            payload = pickle.dumps((True, fn()), protocol=pickle.HIGHEST_PROTOCOL)
        except BaseException as err:  # noqa: BLE001 - everything goes back to the parent
            code_error = isinstance(err, CODE_ERRORS) or getattr(err, "code_error", False)
            failure = (traceback.format_exc(), code_error)
            payload = pickle.dumps((False, failure))
            code = 1
        try:
            view = memoryview(payload)
            while view:
                n = os.write(write_fd, view)
                view = view[n:]
        finally:
            os._exit(code)
    os.close(write_fd)
    chunks = []
    with os.fdopen(read_fd, "rb") as handle:
        while True:
            chunk = handle.read(1 << 20)
            if not chunk:
                break
            chunks.append(chunk)
    _, status = os.waitpid(pid, 0)
    data = b"".join(chunks)
    if not data:
        raise ForkError(f"forked child {pid} died without a result (wait status {status})")
    ok, value = pickle.loads(data)
    if not ok:
        text, code_error = value
        raise ForkError(f"forked child failed:\n{text}", code_error=code_error)
    return value
