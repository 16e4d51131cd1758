"""Shared pieces of the property-based tests of the readers of outside data.

A case passes when the reader accepts the input (and the test then checks that it round-trips)
or refuses it with the project's own error whose message names the field (or file and line).
Any other exception, e.g. a TypeError or IndexError from inside numpy or torch, fails the case.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any, TypeVar

import numpy as np
from hypothesis import event
from hypothesis import strategies as st

T = TypeVar("T")


def outcome(fn: Callable[[], T], errors: type[BaseException] | tuple[type[BaseException], ...],
            names: str) -> T | None:
    """``fn()``, or None when it raises one of ``errors`` whose message matches ``names``.

    Args:
        fn: the reader call.
        errors: the project's error types the reader may raise.
        names: a regular expression the message must match (the field, file or line named).

    Raises:
        AssertionError: the project's error does not name what is wrong.
    """
    try:
        value = fn()
    except errors as err:
        msg = str(err)
        assert re.search(names, msg), f"{type(err).__name__} does not name the field: {msg}"
        field = re.search(r"field '([^']+)'", msg)
        event(f"refused: {type(err).__name__}" + (f" ({field.group(1)})" if field else ""))
        return None
    event("accepted")
    return value


#: JSON-like scalars and containers that a hand-edited file may hold in any field.
json_values: st.SearchStrategy[Any] = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70)
    | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner,
                                                                max_size=3),
    max_leaves=8,
)

_DTYPES = [np.bool_, np.int8, np.int32, np.int64, np.uint8, np.uint16, np.uint64, np.float16,
           np.float32, np.float64, np.complex64]


@st.composite
def odd_arrays(draw: st.DrawFn, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """An array of a random dtype and (unless given) shape, sometimes holding NaN / inf."""
    if shape is None:
        ndim = draw(st.integers(0, 4))
        shape = tuple(draw(st.integers(0, 3)) for _ in range(ndim))
    dtype = np.dtype(draw(st.sampled_from(_DTYPES)))
    if dtype.kind == "b":
        return np.asarray(draw(st.lists(st.booleans(), min_size=int(np.prod(shape)),
                                        max_size=int(np.prod(shape)))), bool).reshape(shape)
    if dtype.kind in "iu":
        info = np.iinfo(dtype)
        values = st.integers(int(info.min), int(info.max))
    else:
        values = st.floats(allow_nan=True, allow_infinity=True, width=32) | st.sampled_from(
            [0.0, -1.0, 1e30, -1e30])
    flat = draw(st.lists(values, min_size=int(np.prod(shape)), max_size=int(np.prod(shape))))
    with np.errstate(over="ignore", invalid="ignore"):
        return np.asarray(flat, dtype=dtype).reshape(shape)


#: Anything that may stand where an array is expected.
anything: st.SearchStrategy[Any] = odd_arrays() | json_values | st.just(np.array([None], object))


@st.composite
def damaged(draw: st.DrawFn, data: bytes) -> bytes:
    """``data`` truncated, bit-flipped, with a byte range zeroed or with bytes inserted."""
    kind = draw(st.sampled_from(["truncate", "flip", "flips", "zero", "insert"]))
    event(f"damage: {kind}")
    n = len(data)
    if kind == "truncate":
        return data[: draw(st.integers(0, max(n - 1, 0)))]
    buf = bytearray(data)
    if kind in ("flip", "flips"):
        for _ in range(1 if kind == "flip" else draw(st.integers(2, 8))):
            k = draw(st.integers(0, n - 1))
            buf[k] ^= 1 << draw(st.integers(0, 7))
        return bytes(buf)
    k = draw(st.integers(0, n - 1))
    if kind == "zero":
        size = draw(st.integers(1, 64))
        buf[k:k + size] = bytes(len(buf[k:k + size]))
        return bytes(buf)
    return bytes(buf[:k]) + draw(st.binary(min_size=1, max_size=16)) + bytes(buf[k:])
