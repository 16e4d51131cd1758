"""Property-based tests of the dataset-folder readers: manifest lines, dataset.json, splits.json,
``ClipStore`` and ``make_splits``.

A reader accepts the input (and it round-trips) or refuses it with a ValueError naming the file,
the line and the field.
"""

from __future__ import annotations

import json
import re
import tempfile
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from raist.data.clip import ClipValidationError
from raist.data.splits import make_splits
from raist.data.store import DATASET_FORMAT_VERSION, ClipStore, read_manifest
from tests.fuzzing import json_values, outcome

_DIR = Path(tempfile.mkdtemp(prefix="raist-fuzz-store-"))


@st.composite
def rows(draw: st.DrawFn) -> dict[str, Any]:
    """A manifest row as raist simulate writes it, sometimes with a field replaced or dropped."""
    index = draw(st.integers(0, 30))
    row: dict[str, Any] = {"clip_id": f"s0-{index:06d}", "index": index,
                           "family": draw(st.sampled_from(["grid_small", "suburb"])),
                           "network": f"net{draw(st.integers(0, 4))}",
                           "path": f"clips/s0-{index:06d}.npz"}
    if draw(st.integers(0, 3)) == 0:
        key = draw(st.sampled_from(sorted(row)))
        if draw(st.booleans()):
            row.pop(key)
        else:
            row[key] = draw(json_values | st.sampled_from(["/etc/passwd", "../x.npz", "a\0b"]))
    return row


@st.composite
def manifest_lines(draw: st.DrawFn) -> list[bytes]:
    """Manifest lines: rows, blank lines, garbage, torn rows and bytes that are not UTF-8."""
    out = []
    for _ in range(draw(st.integers(0, 6))):
        kind = draw(st.sampled_from(["row"] * 12 + ["blank", "garbage", "torn", "json"]))
        if kind == "row":
            out.append(json.dumps(draw(rows())).encode())
        elif kind == "blank":
            out.append(b"   ")
        elif kind == "garbage":
            out.append(draw(st.binary(max_size=12)).replace(b"\n", b""))
        elif kind == "torn":
            line = json.dumps(draw(rows())).encode()
            out.append(line[: draw(st.integers(0, len(line) - 1))])
        else:
            out.append(json.dumps(draw(json_values)).encode())
    return out


def _valid_row(line: bytes) -> bool:
    try:
        row = json.loads(line.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return False
    path = row.get("path") if isinstance(row, dict) else None
    return (isinstance(row, dict) and isinstance(row.get("clip_id"), str) and bool(row["clip_id"])
            and isinstance(path, str) and bool(path) and "\0" not in path
            and not path.startswith("/") and ".." not in Path(path).parts
            and type(row.get("index", 0)) is int and row.get("index", 0) >= 0)


@given(lines=manifest_lines(), end_newline=st.booleans())
def test_manifest_lines_are_read_or_the_bad_line_is_named(lines: list[bytes],
                                                          end_newline: bool) -> None:
    path = _DIR / "manifest.jsonl"
    path.write_bytes(b"\n".join(lines) + (b"\n" if end_newline and lines else b""))
    got = outcome(lambda: read_manifest(path), ValueError, rf"{path}: line \d+")
    if got is None:  # the named line is bad and is not the unterminated last one
        return
    kept = [ln for ln in lines if ln.strip()]
    if kept and not end_newline and not _valid_row(kept[-1]):
        kept = kept[:-1]  # a torn last line is skipped
    assert all(_valid_row(ln) for ln in kept)
    assert got == [json.loads(ln) for ln in kept]
    again = _DIR / "again.jsonl"  # what was read writes back and reads the same
    again.write_text("".join(json.dumps(r) + "\n" for r in got))
    assert read_manifest(again) == got


@given(lines=manifest_lines())
def test_a_refused_manifest_names_a_line_that_is_bad(lines: list[bytes]) -> None:
    path = _DIR / "named.jsonl"
    path.write_bytes(b"\n".join(lines) + b"\n")
    try:
        read_manifest(path)
    except ValueError as err:
        n = int(re.search(r"line (\d+)", str(err)).group(1))  # type: ignore[union-attr]
        assert not _valid_row(lines[n - 1]) and lines[n - 1].strip()


_VALID = {"format_version": DATASET_FORMAT_VERSION}
_SPLITS = st.dictionaries(st.sampled_from(["train", "val", "test"]),
                          st.lists(st.sampled_from(["s0-000001", "s0-000002"]), max_size=3))


# manifests with rows dropped leave split members out, with a warning the test does not read
@pytest.mark.filterwarnings("ignore:split .* lists .* clip\\(s\\) that its manifest")
@given(info=st.sampled_from([_VALID] * 3) | json_values | st.binary(max_size=8),
       splits=st.none() | _SPLITS | _SPLITS | st.binary(max_size=8) | json_values
       | st.dictionaries(st.text(max_size=3), json_values, max_size=2),
       lines=manifest_lines(), data=st.data())
def test_clip_store_opens_a_folder_or_names_the_damaged_file(
        info: Any, splits: Any, lines: list[bytes], data: st.DataObject) -> None:
    root = Path(tempfile.mkdtemp(dir=_DIR))
    (root / "dataset.json").write_bytes(info if isinstance(info, bytes) else
                                        json.dumps(info).encode())
    if splits is not None:
        (root / "splits.json").write_bytes(splits if isinstance(splits, bytes) else
                                           json.dumps(splits).encode())
    (root / "manifest.jsonl").write_bytes(b"\n".join(lines) + b"\n")
    store = outcome(lambda: ClipStore(root), ValueError,
                    r"dataset\.json|manifest\.jsonl|splits\.json")
    if store is None:
        return
    ids = store.ids()
    assert len(ids) == len(set(ids)) == len(store)
    for split in store.splits:
        assert set(store.ids(split)) <= set(ids)
    if ids:  # no clip files in this folder: the store names the missing file
        clip_id = data.draw(st.sampled_from(ids))
        outcome(lambda: store.load(clip_id), (FileNotFoundError, ClipValidationError),
                "does not exist|clip file")
    entries = store.entries()
    result = outcome(lambda: make_splits(entries, val_fraction=0.3), ValueError,
                     r"manifest row \d+: field '(family|network)'")
    if result is not None:
        assert sorted(sum(result.values(), [])) == sorted(ids)  # each clip in one split
