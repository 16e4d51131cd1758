"""The .npz writer: plain numpy.load and zipfile read what it writes, bit for bit."""

from __future__ import annotations

import io
import zipfile

import numpy as np
import pytest

from raist.data.npz import write_npz


def _arrays() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(0)
    return {
        "frames": rng.integers(0, 255, (3, 5, 7, 3), dtype=np.uint8),
        "depth": rng.random((3, 5, 7)).astype(np.float16),
        "flags": rng.random((4, 2)) > 0.5,
        "ids": np.arange(6, dtype=np.int64).reshape(2, 3)[:, ::2],  # not contiguous
        "empty": np.zeros((0, 20, 4), np.float32),
        "scalar": np.array(2.5),
        "text": np.frombuffer(b'{"a": 1}', dtype=np.uint8),
    }


@pytest.mark.parametrize("compress", [True, False])
def test_numpy_reads_every_array_back(compress: bool) -> None:
    arrays = _arrays()
    buf = io.BytesIO()
    write_npz(buf, arrays, compress=compress)
    buf.seek(0)
    with np.load(buf, allow_pickle=False) as back:
        assert back.files == list(arrays)
        for name, value in arrays.items():
            assert back[name].dtype == value.dtype and back[name].shape == value.shape
            np.testing.assert_array_equal(back[name], value)
    with zipfile.ZipFile(buf) as archive:
        assert archive.testzip() is None  # every CRC-32 matches
        kinds = {i.compress_type for i in archive.infolist()}
        assert kinds == {zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED}


def test_same_arrays_give_the_same_bytes_and_compression_shrinks() -> None:
    a, b, stored = io.BytesIO(), io.BytesIO(), io.BytesIO()
    arrays = {"zeros": np.zeros((20, 200, 356), np.uint8), **_arrays()}
    write_npz(a, arrays)
    write_npz(b, arrays)
    write_npz(stored, arrays, compress=False)
    assert a.getvalue() == b.getvalue()
    assert len(a.getvalue()) < len(stored.getvalue()) / 20


def test_bad_input_is_named() -> None:
    with pytest.raises(ValueError, match="Python objects"):
        write_npz(io.BytesIO(), {"x": np.array([{"a": 1}], dtype=object)})
    with pytest.raises(ValueError, match="level must be"):
        write_npz(io.BytesIO(), {"x": np.zeros(2)}, level=9)
    with pytest.raises(ValueError, match="ASCII"):
        write_npz(io.BytesIO(), {"é": np.zeros(2)})
