"""Every label invariant of docs/dataset.md ("Label invariants"), on a freshly simulated set."""

from __future__ import annotations

import numpy as np
import pytest

from raist.data.store import ClipStore
from raist.data.vocab import AGENT_CAUSES, STIMULI
from raist.sim.config import SimConfig
from raist.sim.generate import generate_dataset
from raist.sim.plan import network_roles


@pytest.fixture(scope="module")
def store(tmp_path_factory: pytest.TempPathFactory) -> ClipStore:
    out = tmp_path_factory.mktemp("invariants")
    cfg = SimConfig(out=str(out), clips=14, seed=11, families=("grid_small", "suburb"),
                    test_families=("suburb",), networks_per_family=3,
                    test_networks_per_family=1, workers=2,
                    mix={"crossing_vehicle": 2, "crossing_pedestrian": 2, "parked_vehicle": 1,
                         "congestion": 1, "red_light": 1, "go": 1})
    generate_dataset(cfg, progress=False)
    return ClipStore(out)


def test_risk_objects_are_visible_tracks_and_agent_causes_have_one(store: ClipStore) -> None:
    causes = set()
    for row in store.entries():
        clip = store.load(row["clip_id"], images=False)
        lab, meta = clip.labels, clip.meta
        assert lab is not None
        ids = set(clip.tracks.track_ids.tolist())
        assert set(lab.risk_ids) <= ids
        assert all(g and set(g) <= ids for g in lab.risk_groups)
        assert not set(meta["risk_out_of_view"]) & set(meta["sumo_ids"])
        causes.add(lab.cause)
        if lab.cause in AGENT_CAUSES:
            # re-simulated until a causal agent projects into view; occlusion by the
            # renderer is the only way to lose it, and then the clip says so
            assert lab.risk_ids or lab.risk_groups or meta["risk_out_of_view"]
        else:
            assert not lab.risk_ids and not lab.risk_groups
        if lab.cause is None:
            assert not lab.is_stop and meta["key_kind"] == "go"
        else:
            assert lab.is_stop
        assert row["stop"] == lab.is_stop
        assert row["stimulus"] == STIMULI[int(lab.stimulus[lab.key_frame])]
        assert lab.key_frame == clip.num_frames - 1
        assert clip.tracks.present.any(axis=1).all()  # every track is seen at least once
        assert np.isfinite(clip.tracks.position).all()
    assert causes & set(AGENT_CAUSES) and None in causes


def test_each_risk_object_has_a_freeing_branch(store: ClipStore) -> None:
    n = 0
    for row in store.entries():
        clip = store.load(row["clip_id"], images=False)
        assert clip.labels is not None
        branches = clip.meta["counterfactual"].get("branches", [])
        for rid in clip.labels.risk_ids:
            assert any(b["freed"] and b["track_ids"] == [rid] for b in branches)
            n += 1
        for group in clip.labels.risk_groups:
            assert any(b["freed"] and set(group) <= {t for t in b["track_ids"] if t}
                       for b in branches)
    assert n > 0


def test_cause_is_decided_by_the_visible_risk_objects(store: ClipStore) -> None:
    for row in store.entries():
        clip = store.load(row["clip_id"], images=False)
        assert clip.labels is not None
        assert "cause_all_agents" in clip.meta
        if not clip.meta["risk_out_of_view"]:
            assert clip.meta["cause_all_agents"] == clip.labels.cause


def test_splits_follow_the_network_roles(store: ClipStore) -> None:
    cfg = SimConfig(**{k: v for k, v in store.info["config"].items()
                       if k in SimConfig.__dataclass_fields__})
    cfg.families, cfg.test_families = tuple(cfg.families), tuple(cfg.test_families)
    roles = network_roles(cfg)
    for split, ids in store.splits.items():
        for row in store.entries(split):
            assert roles[row["network"]] == split
            if row["family"] == "suburb":
                assert split == "test"
        assert len(ids) == len(store.entries(split))
