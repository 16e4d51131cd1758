"""Atomic writes: the target is replaced whole, with the permissions open() would give it."""

from __future__ import annotations

import errno
import os
import shutil
import stat
import subprocess
import sys
from pathlib import Path

import pytest

from raist.io import atomic_write, link_or_copy, write_json


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_a_new_file_gets_0666_less_the_umask(tmp_path: Path) -> None:
    old = os.umask(0o022)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
        os.umask(0o077)
        write_json(tmp_path / "b.json", {"x": 1})
    finally:
        os.umask(old)
    assert _mode(tmp_path / "a.json") == 0o644
    assert _mode(tmp_path / "b.json") == 0o600


def test_a_replaced_file_keeps_its_permissions(tmp_path: Path) -> None:
    target = tmp_path / "shared.json"
    target.write_text("{}")
    target.chmod(0o664)
    write_json(target, {"x": 2})
    assert _mode(target) == 0o664 and target.read_text().startswith("{")


def test_a_failed_write_leaves_the_target_and_no_temporary(tmp_path: Path) -> None:
    target = tmp_path / "kept.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_write(target, "w") as handle:
        handle.write("new")
        raise RuntimeError("stopped")
    assert target.read_text() == "old" and sorted(os.listdir(tmp_path)) == ["kept.txt"]


def test_text_is_written_as_utf8_under_an_ascii_locale(tmp_path: Path) -> None:
    target = tmp_path / "results.md"
    code = ("import sys; from raist.io import write_text; "
            "write_text(sys.argv[1], 'mAcc \\u2014 0.5 \\u00d7 2')")
    env = {**os.environ, "LC_ALL": "C", "PYTHONUTF8": "0"}
    subprocess.run([sys.executable, "-c", code, str(target)], env=env, check=True)
    assert target.read_bytes().decode("utf-8") == "mAcc \u2014 0.5 \u00d7 2"


def test_an_interrupted_copy_leaves_no_half_file_that_a_rerun_would_keep(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    src, dst = tmp_path / "a" / "clip.npz", tmp_path / "b" / "clip.npz"
    src.parent.mkdir()
    src.write_bytes(bytes(range(256)) * 64)

    def other_file_system(a: object, b: object) -> None:
        raise OSError(errno.EXDEV, "Invalid cross-device link")

    def half_then_full_disk(a: str, b: str, **kwargs: object) -> str:
        Path(b).write_bytes(Path(a).read_bytes()[:1000])
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "link", other_file_system)
    monkeypatch.setattr(shutil, "copyfile", half_then_full_disk)
    with pytest.raises(OSError, match="No space"):
        link_or_copy(src, dst)
    assert os.listdir(dst.parent) == []
    monkeypatch.undo()
    monkeypatch.setattr(os, "link", other_file_system)
    link_or_copy(src, dst)
    assert dst.read_bytes() == src.read_bytes() and os.listdir(dst.parent) == ["clip.npz"]


def test_a_write_syncs_the_file_and_then_its_folder(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    synced: list[str] = []
    real_fsync = os.fsync

    def fsync(fd: int) -> None:
        synced.append("folder" if stat.S_ISDIR(os.fstat(fd).st_mode) else "file")
        real_fsync(fd)

    monkeypatch.setattr(os, "fsync", fsync)
    write_json(tmp_path / "a.json", {"x": 1})
    assert synced == ["file", "folder"]


def test_read_json_object_names_a_damaged_file_and_the_fix(tmp_path) -> None:
    from raist.io import read_json_object

    good = tmp_path / "good.json"
    good.write_text('{"a": 1}')
    assert read_json_object(good, "fix it") == {"a": 1}
    for name, text, why in (("torn.json", '{"a": ', "Expecting value"),
                            ("list.json", "[1, 2]", "a JSON list, not an object")):
        (tmp_path / name).write_text(text)
        with pytest.raises(ValueError, match=rf"{name} is damaged \({why}.*\); fix it$"):
            read_json_object(tmp_path / name, "fix it")
