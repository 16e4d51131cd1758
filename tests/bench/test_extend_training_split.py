"""``benchmarks/extend_training_split.py``: more training clips, the base's held-out clips."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "extend_training_split.py"


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=120, check=False)


def test_the_held_out_splits_are_the_bases_and_training_grows(tmp_path: Path) -> None:
    base, ext = tmp_path / "base", tmp_path / "ext"
    base.mkdir(), ext.mkdir()
    (base / "splits.json").write_text(json.dumps(
        {"train": ["c0", "c2"], "val": ["c1"], "test": ["c3"]}))
    (ext / "splits.json").write_text(json.dumps(
        {"train": ["c0", "c2", "c4", "c7"], "val": ["c1", "c5"], "test": ["c3", "c6"]}))
    res = _run("--base", str(base), "--extended", str(ext))
    assert res.returncode == 0, res.stderr
    assert json.loads((ext / "splits.json").read_text()) == {
        "train": ["c0", "c2", "c4", "c7"], "val": ["c1"], "test": ["c3"]}
    assert "train 2 -> 4 clips" in res.stdout and "2 new held-out clips left out" in res.stdout


def test_a_dataset_that_is_not_the_base_resumed_is_refused(tmp_path: Path) -> None:
    base, ext = tmp_path / "base", tmp_path / "ext"
    base.mkdir(), ext.mkdir()
    (base / "splits.json").write_text(json.dumps({"train": ["c0"], "val": ["c1"], "test": []}))
    before = json.dumps({"train": ["c0", "c1"], "val": [], "test": []})
    (ext / "splits.json").write_text(before)
    res = _run("--base", str(base), "--extended", str(ext))
    assert res.returncode == 2
    assert "1 clips of the base val split (e.g. c1)" in res.stderr
    assert (ext / "splits.json").read_text() == before
