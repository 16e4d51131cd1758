"""``benchmarks/add_training_clips.py``: extra clips join training, held-out clips stay."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = ROOT / "benchmarks" / "add_training_clips.py"


def _run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=120, check=False)


def _dataset(folder: Path, ids: list[str], splits: dict[str, list[str]] | None) -> None:
    (folder / "clips").mkdir(parents=True)
    (folder / "features" / "small-0").mkdir(parents=True)
    (folder / "dataset.json").write_text(json.dumps({"format": "raist-sim", "config": {
        "seed": int(ids[0][1])}}))
    rows = []
    for k, cid in enumerate(ids):
        (folder / "clips" / f"{cid}.npz").write_bytes(cid.encode())
        (folder / "features" / "small-0" / f"{cid}.npz").write_bytes(b"f" + cid.encode())
        rows.append({"clip_id": cid, "path": f"clips/{cid}.npz", "index": k})
    (folder / "manifest.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    if splits is not None:
        (folder / "splits.json").write_text(json.dumps(splits))


def test_extra_clips_train_and_the_base_keeps_its_held_out_clips(tmp_path: Path) -> None:
    base, extra, out = tmp_path / "base", tmp_path / "extra", tmp_path / "out"
    _dataset(base, ["s2-0", "s2-1", "s2-2"], {"train": ["s2-0"], "val": ["s2-1"],
                                              "test": ["s2-2"]})
    _dataset(extra, ["s5-0", "s5-1"], {"train": ["s5-0"], "val": [], "test": ["s5-1"]})
    res = _run("--base", str(base), "--extra", str(extra), "--out", str(out))
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "splits.json").read_text()) == {
        "train": ["s2-0", "s5-0", "s5-1"], "val": ["s2-1"], "test": ["s2-2"]}
    rows = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    assert [r["clip_id"] for r in rows] == ["s2-0", "s2-1", "s2-2", "s5-0", "s5-1"]
    assert (out / "clips" / "s5-1.npz").read_bytes() == b"s5-1"
    assert (out / "features" / "small-0" / "s2-2.npz").read_bytes() == b"fs2-2"
    assert (out / "clips" / "s2-0.npz").stat().st_ino == (base / "clips" / "s2-0.npz").stat().st_ino
    record = json.loads((out / "dataset.json").read_text())
    assert record["config"]["seed"] == 2 and record["extra_training_clips"]["clips"] == 2


def test_an_extra_run_with_the_bases_seed_is_refused(tmp_path: Path) -> None:
    base, extra, out = tmp_path / "base", tmp_path / "extra", tmp_path / "out"
    _dataset(base, ["s2-0", "s2-1"], {"train": ["s2-0"], "val": ["s2-1"], "test": []})
    _dataset(extra, ["s2-1", "s2-7"], None)
    res = _run("--base", str(base), "--extra", str(extra), "--out", str(out))
    assert res.returncode == 2
    assert "another --seed" in res.stderr and "s2-1" in res.stderr
    assert not (out / "splits.json").exists()


def test_extra_clips_as_a_split_of_their_own(tmp_path: Path) -> None:
    base, extra, out = tmp_path / "base", tmp_path / "extra", tmp_path / "out"
    _dataset(base, ["s2-0", "s2-1", "s2-2"], {"train": ["s2-0"], "val": ["s2-1"],
                                              "test": ["s2-2"]})
    _dataset(extra, ["s5-0", "s5-1"], None)
    res = _run("--base", str(base), "--extra", str(extra), "--out", str(out),
               "--split", "val_family")
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "splits.json").read_text()) == {
        "train": ["s2-0"], "val": ["s2-1"], "test": ["s2-2"], "val_family": ["s5-0", "s5-1"]}
    assert "val_family 2" in res.stdout
    assert json.loads((out / "dataset.json").read_text())["extra_split_val_family"]["clips"] == 2
    again = _run("--base", str(base), "--extra", str(extra), "--out", str(tmp_path / "o2"),
                 "--split", "val")
    assert again.returncode == 2 and "split of the base already" in again.stderr


def test_only_the_listed_extra_clips_join(tmp_path: Path) -> None:
    base, extra, out = tmp_path / "base", tmp_path / "extra", tmp_path / "out"
    _dataset(base, ["s2-0", "s2-1", "s2-2"], {"train": ["s2-0"], "val": ["s2-1"],
                                              "test": ["s2-2"]})
    _dataset(extra, ["s5-0", "s5-1", "s5-2"], None)
    ids = tmp_path / "ids.txt"
    ids.write_text("s5-2\ns5-0\n")
    res = _run("--base", str(base), "--extra", str(extra), "--out", str(out),
               "--extra-ids", str(ids))
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "splits.json").read_text())["train"] == ["s2-0", "s5-0", "s5-2"]
    rows = [json.loads(line) for line in (out / "manifest.jsonl").read_text().splitlines()]
    assert [r["clip_id"] for r in rows] == ["s2-0", "s2-1", "s2-2", "s5-0", "s5-2"]
    assert not (out / "clips" / "s5-1.npz").exists()
    assert not (out / "features" / "small-0" / "s5-1.npz").exists()
    assert (out / "features" / "small-0" / "s5-2.npz").read_bytes() == b"fs5-2"
    ids.write_text("s5-0\ns5-9\n")
    again = _run("--base", str(base), "--extra", str(extra), "--out", str(tmp_path / "o2"),
                 "--extra-ids", str(ids))
    assert again.returncode == 2 and "s5-9" in again.stderr and "not clips" in again.stderr
