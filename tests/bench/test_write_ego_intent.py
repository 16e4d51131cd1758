"""``benchmarks/write_ego_intent.py`` and the simulator's ``meta.ego_intent``: the route's turn."""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

import pytest

from raist.data.clipfile import load_clip, save_clip
from raist.data.intent import clip_intent, intent_from_goal
from raist.data.store import ClipStore, manifest_name
from raist.sim.config import SimConfig
from raist.sim.generate import generate_dataset
from raist.sim.labels import junction_edges, route_intent
from raist.sim.netinfo import NetInfo

ROOT = Path(__file__).resolve().parents[2]


def _script():  # type: ignore[no-untyped-def]
    spec = importlib.util.spec_from_file_location(
        "write_ego_intent", ROOT / "benchmarks" / "write_ego_intent.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules["write_ego_intent"] = module
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def simulated(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("sim") / "data"
    generate_dataset(SimConfig(out=str(out), clips=4, seed=3, families=("grid_small",),
                               networks_per_family=1, render=False), progress=False)
    return out


def test_the_simulator_writes_the_turn_of_the_route(simulated: Path) -> None:
    store = ClipStore(simulated)
    for cid in store.ids():
        clip = store.load(cid, images=False)
        meta = clip.meta
        net = NetInfo.load_cached(simulated / "networks" / f"{meta['network']}.net.xml")
        a, b = junction_edges(meta["route"], meta["junction"], net)
        assert meta["ego_intent"] == route_intent(net, a, b) == clip_intent(clip)
        assert clip.labels is not None
        if clip.labels.goal in ("left_turn", "right_turn"):  # the label turns with the route
            assert intent_from_goal(clip.labels.goal) == meta["ego_intent"]
    with pytest.raises(ValueError, match="does not pass through junction 'nowhere'"):
        junction_edges(meta["route"], "nowhere", net)


def test_an_older_dataset_gets_the_intents_and_a_rerun_resumes(simulated: Path,
                                                               tmp_path: Path) -> None:
    old, out = tmp_path / "old", tmp_path / "new"
    store = ClipStore(simulated)
    wanted = {}
    for name in ("dataset.json", "manifest.jsonl", "splits.json"):
        (old / name).parent.mkdir(parents=True, exist_ok=True)
        (old / name).write_bytes((simulated / name).read_bytes())
    for net in (simulated / "networks").iterdir():
        (old / "networks").mkdir(exist_ok=True)
        (old / "networks" / net.name).write_bytes(net.read_bytes())
    (old / "features" / "small-0").mkdir(parents=True)
    (old / "features" / "small-0" / "x.npz").write_bytes(b"cached")
    for row in store.entries():
        clip = load_clip(simulated / row["path"])
        wanted[clip.clip_id] = clip.meta.pop("ego_intent")
        save_clip(clip, old / row["path"])
    # a sharded run keeps one manifest per shard: every one must come along
    (old / "manifest.jsonl").rename(old / manifest_name((0, 2)))
    script = _script()
    counts = script.write(old, out, progress=False)
    assert (out / manifest_name((0, 2))).is_file()
    assert sum(counts.values()) == len(wanted)
    back = ClipStore(out)
    assert {cid: back.load(cid, images=False).meta["ego_intent"] for cid in back.ids()} == wanted
    linked = out / "features" / "small-0" / "x.npz"
    assert linked.read_bytes() == b"cached"
    assert linked.stat().st_ino == (old / "features" / "small-0" / "x.npz").stat().st_ino
    stamp = {p.name: p.stat().st_mtime_ns for p in (out / "clips").iterdir()}
    assert script.write(old, out, progress=False) == counts  # a rerun rewrites nothing
    assert {p.name: p.stat().st_mtime_ns for p in (out / "clips").iterdir()} == stamp
    assert script.main(["--data", str(old), "--out", str(old)]) == 2
