"""Dataset runs: determinism, resume after a kill, bad input."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from raist.cli import main
from raist.data.store import ClipStore
from raist.sim.config import SimConfig, parse_mix
from raist.sim.generate import SimulationError, dataset_splits, generate_dataset

SRC = str(Path(__file__).resolve().parents[2] / "src")


def _cfg(out: Path, clips: int, render: bool = False) -> SimConfig:
    return SimConfig(out=str(out), clips=clips, seed=3, families=("grid_small",),
                     networks_per_family=1, render=render)


def test_same_seed_gives_byte_identical_dataset(tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    ca, cb = _cfg(a, 3, render=True), _cfg(b, 3, render=True)
    ca.networks_per_family = cb.networks_per_family = 2
    cb.workers = 2  # and independent of the number of workers
    sa = generate_dataset(ca, progress=False)
    generate_dataset(cb, progress=False)
    assert len({e["network"] for e in ClipStore(a).entries()}) == 2
    assert (a / "manifest.jsonl").read_bytes() == (b / "manifest.jsonl").read_bytes()
    assert (a / "splits.json").read_bytes() == (b / "splits.json").read_bytes()
    names = sorted(p.name for p in (a / "clips").glob("*.npz"))
    assert len(names) == 3 == sa["clips"]
    for name in names:
        assert (a / "clips" / name).read_bytes() == (b / "clips" / name).read_bytes()
    clip = ClipStore(a).load(ClipStore(a).ids()[0])
    assert clip.frames is not None and clip.frames.shape == (20, 200, 356, 3)
    assert clip.instance is not None and clip.instance.max() <= clip.num_agents


def test_killed_run_resumes_without_duplicates_or_loss(tmp_path: Path) -> None:
    run = tmp_path / "run"
    cmd = [sys.executable, "-c", "import sys; from raist.cli import main; sys.exit(main())",
           "simulate", "--out", str(run), "--clips", "8", "--seed", "3",
           "--family", "grid_small", "--no-render"]
    env = {**os.environ, "PYTHONPATH": SRC}
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    manifest = run / "manifest.jsonl"
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if manifest.is_file() and manifest.read_text().count("\n") >= 1:
            break
        time.sleep(0.05)
    killed = proc.poll() is None
    if killed:
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    assert killed, "the run finished before it could be killed; make it longer"
    before = manifest.read_text().count("\n")
    assert 1 <= before < 8
    assert main(["simulate", "--out", str(run), "--clips", "8", "--seed", "3",
                 "--family", "grid_small", "--no-render"]) == 0
    rows = [json.loads(line) for line in manifest.read_text().splitlines()]
    assert [r["index"] for r in rows] == list(range(8))
    # the resumed run equals an uninterrupted run of the same settings
    fresh = tmp_path / "fresh"
    assert main(["simulate", "--out", str(fresh), "--clips", "8", "--seed", "3",
                 "--family", "grid_small", "--no-render"]) == 0
    assert manifest.read_bytes() == (fresh / "manifest.jsonl").read_bytes()
    assert len(list((run / "clips").glob("*.npz"))) == 8
    for name in ["splits.json", "dataset.json"] + [f"clips/s3-{i:06d}.npz" for i in range(8)]:
        assert (run / name).read_bytes() == (fresh / name).read_bytes(), name
    store = ClipStore(run)  # leftover temporary files of the kill are not clips
    assert len(store) == 8 and len(set(store.ids())) == 8


def test_unknown_family_is_a_clear_error(tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--out", str(tmp_path / "x"), "--clips", "1",
                 "--family", "moon_base"]) == 2
    err = capsys.readouterr().err
    assert "moon_base" in err and "grid_small" in err


@pytest.mark.parametrize(("mix", "words"), [
    ("crossing_vehicle=2,teleport=1", ["teleport", "known"]),
    ("go=fast", ["fast", "not a number"]),
    ("go", ["name=weight"]),
    ("go=0", ["not all 0"]),
])
def test_bad_mix_is_a_clear_error(tmp_path: Path, capsys: pytest.CaptureFixture[str], mix: str,
                                  words: list[str]) -> None:
    assert main(["simulate", "--out", str(tmp_path / "x"), "--clips", "1", "--mix", mix]) == 2
    err = capsys.readouterr().err
    for w in words:
        assert w in err


def test_unwritable_folder_is_a_clear_error(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    with pytest.raises(SimulationError, match="writable --out"):
        generate_dataset(_cfg(blocker / "data", 1), progress=False)


def test_rerun_with_other_settings_is_refused(tmp_path: Path) -> None:
    generate_dataset(_cfg(tmp_path, 1), progress=False)
    other = _cfg(tmp_path, 1)
    other.seed = 4
    with pytest.raises(SimulationError, match="seed"):
        generate_dataset(other, progress=False)


def test_rerun_with_other_queued_leads_is_refused_and_an_older_dataset_resumes(
        tmp_path: Path) -> None:
    generate_dataset(_cfg(tmp_path, 1), progress=False)
    info = tmp_path / "dataset.json"
    record = json.loads(info.read_text())
    del record["config"]["queued_lead"]  # a dataset made before the setting existed
    info.write_text(json.dumps(record))
    generate_dataset(_cfg(tmp_path, 2), progress=False)  # its default: the same settings
    other = _cfg(tmp_path, 2)
    other.queued_lead = 0.5
    with pytest.raises(SimulationError, match="queued_lead"):
        generate_dataset(other, progress=False)


def test_queued_lead_out_of_range_is_a_clear_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["simulate", "--out", str(tmp_path / "x"), "--clips", "1",
                 "--queued-lead", "1.5"]) == 2
    assert "queued_lead must be in [0, 1], got 1.5" in capsys.readouterr().err


def test_shards_split_the_clips_without_overlap(tmp_path: Path) -> None:
    for i in range(2):
        cfg = _cfg(tmp_path, 3)
        cfg.shard = (i, 2)
        generate_dataset(cfg, progress=False)
    store = ClipStore(tmp_path)
    assert [e["index"] for e in store.entries()] == [0, 1, 2]
    assert sorted(p.name for p in tmp_path.glob("manifest*.jsonl")) == [
        "manifest.shard-0-of-2.jsonl", "manifest.shard-1-of-2.jsonl"]
    split = json.loads((tmp_path / "splits.json").read_text())
    assert sorted(split["train"] + split["val"] + split["test"]) == store.ids()


def test_parse_mix() -> None:
    assert parse_mix("go=2, sign=0.5") == {"go": 2.0, "sign": 0.5}


def test_a_whole_run_after_a_shard_makes_only_the_missing_clips(tmp_path: Path) -> None:
    shard = _cfg(tmp_path, 4)
    shard.shard = (0, 2)
    generate_dataset(shard, progress=False)
    summary = generate_dataset(_cfg(tmp_path, 4), progress=False)  # finishes the dataset
    made = [json.loads(line)["index"] for line in (tmp_path / "manifest.jsonl").open()]
    assert made == [1, 3]  # the shard's clips 0 and 2 are not made again
    assert summary["clips"] == 4
    split = json.loads((tmp_path / "splits.json").read_text())
    ids = split["train"] + split["val"] + split["test"]
    assert sorted(ids) == ClipStore(tmp_path).ids() == [f"s3-{i:06d}" for i in range(4)]


@pytest.mark.parametrize("text", ['{"config": {"seed"', '{"format": "raist-sim"}', "[1, 2]",
                                  '{"config": [1]}'])
def test_a_damaged_dataset_json_is_a_clear_error(tmp_path: Path, text: str,
                                                 capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "dataset.json").write_text(text)
    assert main(["simulate", "--out", str(tmp_path), "--clips", "1", "--no-render"]) == 2
    err = capsys.readouterr().err
    assert str(tmp_path / "dataset.json") in err and "another --out" in err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.parametrize(("name", "value"), [("cf_range", 20.0), ("stop_speed", 1.0),
                                             ("background_vehicles", 5), ("track_range", 30.0)])
def test_rerun_with_other_label_settings_is_refused(tmp_path: Path, name: str,
                                                    value: object) -> None:
    generate_dataset(_cfg(tmp_path, 1), progress=False)
    other = _cfg(tmp_path, 2)
    setattr(other, name, value)
    with pytest.raises(SimulationError, match=name):
        generate_dataset(other, progress=False)
    assert json.loads((tmp_path / "dataset.json").read_text())["config"][name] != value


def test_a_worker_whose_run_stopped_exits_without_a_traceback(tmp_path: Path) -> None:
    import json
    import os
    import subprocess
    import sys

    cfg = _cfg(tmp_path / "d", 3)
    (tmp_path / "d" / "clips").mkdir(parents=True)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": SRC}
    worker = subprocess.Popen([sys.executable, "-m", "raist.sim.worker"], stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    assert worker.stdin is not None and worker.stdout is not None
    worker.stdin.write(json.dumps({"config": cfg.to_dict(), "indices": [0, 1, 2]}).encode())
    worker.stdin.close()
    first = json.loads(worker.stdout.readline())
    assert first["ok"]
    worker.stdout.close()  # the run stops reading, as a killed raist simulate does
    assert worker.stderr is not None
    err = worker.stderr.read()  # to its end: the worker and its renderer have exited
    assert worker.wait(timeout=120) != 0
    assert b"Traceback" not in err, err.decode()[-2000:]


def test_a_negative_seed_splits_a_tiny_set() -> None:
    # the split by clip (fewer than 3 networks) seeded numpy with the master seed: after every
    # clip was made, a negative one failed with "expected non-negative integer"
    rows = [{"clip_id": f"s-1-{i:06d}", "index": i, "family": "grid_small",
             "network": "grid_small-5"} for i in range(8)]
    cfg = SimConfig(seed=-1, networks_per_family=1)
    split = dataset_splits(cfg, rows)
    assert sorted(c for ids in split.values() for c in ids) == [r["clip_id"] for r in rows]
    assert split["train"] and split == dataset_splits(cfg, rows)


def test_the_docs_list_the_meta_the_simulator_writes(tmp_path: Path) -> None:
    # docs/dataset.md said "not written by the simulator" of meta.ego_intent, which every
    # simulated clip has, and did not list meta.failures
    doc = (Path(__file__).resolve().parents[2] / "docs" / "dataset.md").read_text()
    table = doc.split("### meta (inside the clip's JSON header)")[1].split("\n## ")[0]
    documented, absent = set(), set()
    for line in table.splitlines():
        cells = line.split("|")
        if len(cells) < 3 or "`" not in cells[1]:
            continue
        names = set(cells[1].replace("`", "").replace(" ", "").split(","))
        documented |= names
        if cells[2].strip().startswith("not written by the simulator"):
            absent |= names
    generate_dataset(_cfg(tmp_path, 1), progress=False)
    store = ClipStore(tmp_path)
    meta = store.load(store.ids()[0], images=False).meta
    assert set(meta) - documented == set()
    assert set(meta) & absent == set()
