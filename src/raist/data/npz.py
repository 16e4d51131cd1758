"""A fast ``.npz`` writer: deflate by ISA-L, a standard ZIP archive that ``numpy.load`` reads.

``numpy.savez_compressed`` (and ``zipfile`` at any level) deflates with zlib at about 200 MB/s
on rendered frames; ISA-L's deflate (the ``isal`` package) writes a standard deflate stream
four to five times faster at a slightly lower ratio, and its CRC-32 is ten times faster than
zlib's. The archive is written here in one go (local headers, data, central directory), with a
fixed member time stamp, so the same arrays always give the same bytes.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Mapping
from typing import IO

import numpy as np
from isal import isal_zlib

#: Deflate level of ISA-L (0-3); 1 compresses rendered frames about 6.8x.
DEFAULT_LEVEL = 1
_DEFLATED, _STORED = 8, 0
_LIMIT = 0xFFFFFFFF  # sizes and offsets without ZIP64 records
_DOS_TIME, _DOS_DATE = 0, (0 << 9) | (1 << 5) | 1  # 1980-01-01 00:00:00
_LOCAL = struct.Struct("<IHHHHHIIIHH")
_CENTRAL = struct.Struct("<IHHHHHHIIIHHHHHII")
_END = struct.Struct("<IHHHHIIH")


def npy_bytes(array: np.ndarray) -> tuple[bytes, memoryview]:
    """The ``.npy`` header and the C-order data of ``array`` (no pickles, no copy if contiguous).

    Raises:
        ValueError: for object arrays, which ``.npy`` can hold only as pickles.
    """
    arr = np.asarray(array, order="C")
    if arr.dtype.hasobject:
        raise ValueError(f"array of dtype {arr.dtype} holds Python objects; .npz members here "
                         "must be plain numeric, bool or fixed-width string arrays")
    head = io.BytesIO()
    np.lib.format.write_array_header_1_0(head, np.lib.format.header_data_from_array_1_0(arr))
    return head.getvalue(), arr.reshape(-1).view(np.uint8).data


def write_npz(handle: IO[bytes], arrays: Mapping[str, np.ndarray], *, compress: bool = True,
              level: int = DEFAULT_LEVEL) -> None:
    """Write ``arrays`` as ``<name>.npy`` members of a ZIP archive to the binary ``handle``.

    Args:
        handle: an open binary file (written from its current position on).
        arrays: member name (without ``.npy``) -> array.
        compress: deflate the members (else store them).
        level: ISA-L deflate level, 0 (fastest) to 3.

    Raises:
        ValueError: a name that is not plain ASCII, an object array, or a member or archive of
            4 GiB or more (ZIP64 is not written).
    """
    if not 0 <= level <= 3:
        raise ValueError(f"level must be an ISA-L deflate level in 0..3, got {level}")
    central: list[bytes] = []
    offset = 0
    for key, value in arrays.items():
        name = f"{key}.npy"
        if not name.isascii():
            raise ValueError(f"array name {key!r} must be ASCII")
        head, data = npy_bytes(value)
        size = len(head) + data.nbytes
        crc = isal_zlib.crc32(data, isal_zlib.crc32(head))
        if compress:
            comp = isal_zlib.compressobj(level, isal_zlib.DEFLATED, -15)
            parts: list[bytes | memoryview] = [comp.compress(head), comp.compress(data),
                                               comp.flush()]
            method = _DEFLATED
        else:
            parts, method = [head, data], _STORED
        csize = sum(len(p) for p in parts)
        if max(size, csize, offset) >= _LIMIT:
            raise ValueError(f"array {key!r} ({size} bytes at offset {offset}) is too large for "
                             "an archive without ZIP64; split the clip")
        raw = name.encode("ascii")
        header = _LOCAL.pack(0x04034B50, 20, 0, method, _DOS_TIME, _DOS_DATE, crc, csize, size,
                             len(raw), 0) + raw
        handle.write(header)
        for part in parts:
            handle.write(part)
        central.append(_CENTRAL.pack(0x02014B50, 20, 20, 0, method, _DOS_TIME, _DOS_DATE, crc,
                                     csize, size, len(raw), 0, 0, 0, 0, 0o644 << 16, offset)
                       + raw)
        offset += len(header) + csize
    directory = b"".join(central)
    if offset + len(directory) >= _LIMIT or len(central) >= 0xFFFF:
        raise ValueError("archive too large for a ZIP without ZIP64; split the clip")
    handle.write(directory)
    handle.write(_END.pack(0x06054B50, 0, 0, len(central), len(central), len(directory), offset,
                           0))
