"""The dataset plan: networks per family, their split roles, presets."""

from __future__ import annotations

import dataclasses
from collections import Counter

import pytest

from raist.data.splits import make_splits
from raist.sim.config import PRESETS, STANDARD_MIX, SimConfig, preset_config
from raist.sim.plan import clip_plan, network_roles, network_spec, plan_families


def _cfg(**kw: object) -> SimConfig:
    base: dict[str, object] = {"seed": 2, "test_families": ("suburb",),
                               "networks_per_family": 16, "test_networks_per_family": 3}
    return SimConfig(**{**base, **kw})  # type: ignore[arg-type]


def test_roles_hold_out_the_test_family_and_networks_of_the_others() -> None:
    cfg = _cfg()
    roles = network_roles(cfg)
    assert len(roles) == 4 * 16  # every network of every family has one role
    per = Counter((name.split("-")[0], role) for name, role in roles.items())
    assert per[("suburb", "test")] == 16
    for fam in ("grid_small", "grid_large", "arterial"):
        assert per[(fam, "test")] == 3
        assert per[(fam, "val")] == round(0.15 * 13) == 2
        assert per[(fam, "train")] == 11
    assert roles == network_roles(_cfg())  # a pure function of the settings


def test_without_held_out_families_test_still_gets_unseen_networks() -> None:
    roles = network_roles(_cfg(test_families=(), test_networks_per_family=0))
    per = Counter((name.split("-")[0], role) for name, role in roles.items())
    for fam in plan_families(_cfg()):
        assert per[(fam, "test")] == per[(fam, "val")] == 2


def test_the_varied_and_town_families_are_drawn_only_when_named() -> None:
    assert plan_families(_cfg()) == ["arterial", "grid_large", "grid_small", "suburb"]
    assert plan_families(_cfg(test_families=())) == plan_families(_cfg())
    varied = _cfg(families=("varied",), test_families=(), test_networks_per_family=0)
    varied.validate()
    assert plan_families(varied) == ["varied"]
    assert {clip_plan(varied, i)[0] for i in range(50)} == {"varied"}
    town = _cfg(families=("town",), test_families=(), test_networks_per_family=0)
    town.validate()
    assert plan_families(town) == ["town"]
    assert {clip_plan(town, i)[0] for i in range(50)} == {"town"}


def test_network_seeds_depend_on_the_master_seed() -> None:
    a = {network_spec(_cfg(seed=1), f, k).name for f in plan_families(_cfg()) for k in range(16)}
    b = {network_spec(_cfg(seed=2), f, k).name for f in plan_families(_cfg()) for k in range(16)}
    assert len(a) == len(b) == 64 and not a & b


def test_clip_plan_draws_only_planned_networks() -> None:
    cfg = _cfg()
    roles = network_roles(cfg)
    nets = set()
    for i in range(400):
        fam, seed, _ = clip_plan(cfg, i)
        nets.add(f"{fam}-{seed}")
    assert nets <= set(roles) and len(nets) > 50


def test_make_splits_by_roles_never_shares_a_network() -> None:
    cfg = _cfg()
    rows = []
    for i in range(300):
        fam, seed, _ = clip_plan(cfg, i)
        rows.append({"clip_id": f"c{i}", "family": fam, "network": f"{fam}-{seed}"})
    split = make_splits(rows, roles=network_roles(cfg))
    net_of = {r["clip_id"]: r["network"] for r in rows}
    sets = {k: {net_of[c] for c in v} for k, v in split.items()}
    assert not sets["train"] & sets["val"] and not sets["train"] & sets["test"]
    assert not sets["val"] & sets["test"]
    assert sorted(sum(split.values(), [])) == sorted(net_of)
    with pytest.raises(ValueError, match="no split role"):
        make_splits([{"clip_id": "x", "family": "suburb", "network": "suburb-1"}], roles={})


def test_presets_and_overrides() -> None:
    std = preset_config("standard", out="x", workers=2)
    assert std.clips == 4800 and std.test_families == ("suburb",)
    assert std.test_networks_per_family == 3 and std.mix == STANDARD_MIX
    assert std.mix is not PRESETS["standard"]["mix"]  # a copy: editing it changes no preset
    assert preset_config("standard", clips=10).clips == 10
    assert preset_config("demo").clips == 1000
    with pytest.raises(ValueError, match="known presets: demo, standard, large"):
        preset_config("huge")


@pytest.mark.parametrize(("field", "value", "words"), [
    ("networks_per_family", 0, "networks_per_family must be >= 1"),
    ("test_networks_per_family", 16, "networks left for training"),
    ("steps_per_frame", 0, "steps_per_frame must be >= 1"),  # was a ZeroDivisionError
    ("frame_rate", 0.0, "frame_rate must be a positive"),
    ("max_attempts", 0, "max_attempts must be >= 1"),  # was 'every attempt failed: []'
    ("val_fraction", float("nan"), r"val_fraction must be in \[0, 1\)"),  # failed after the run
    ("val_fraction", 1.0, r"val_fraction must be in \[0, 1\)"),  # left no training network
    ("val_fraction", -0.2, r"val_fraction must be in \[0, 1\)"),  # left no validation
    ("track_range", -5.0, "track_range must be a finite number > 0"),  # tracked nobody
    ("cf_range", float("nan"), "cf_range must be a finite number > 0"),
    ("cf_horizon", 0.0, "cf_horizon must be a finite number > 0"),
    ("cf_max_candidates", 0, "cf_max_candidates must be a finite number >= 1"),  # no risk labels
    ("width", 0, "width must be a finite number >= 1"),
    ("background_vehicles", -3, "background_vehicles must be a finite number >= 0"),
    ("background_persons", True, "background_persons must be a finite number >= 0"),
    ("go_gain", float("inf"), "go_gain must be a finite number >= 0"),
    ("hfov_deg", 180.0, r"hfov_deg must be in \(0, 180\)"),
    ("go_speed", 2.0, "must exceed stop_speed"),
])
def test_bad_network_settings_are_refused(field: str, value: int, words: str) -> None:
    with pytest.raises(ValueError, match=words):
        _cfg(**{field: value}).validate()


def test_half_for_validation_without_test_networks_is_refused() -> None:
    cfg = _cfg(test_families=(), test_networks_per_family=0, val_fraction=0.5)
    assert "test" not in network_roles(cfg).values()  # what it would have made
    with pytest.raises(ValueError, match="below 0.5 without test families"):
        cfg.validate()
    _cfg(val_fraction=0.5).validate()  # with test families and networks it leaves training


def test_test_networks_among_fewer_than_three_are_refused() -> None:
    from raist.sim.generate import dataset_splits

    cfg = _cfg(families=("grid_small",), test_families=(), networks_per_family=2,
               test_networks_per_family=0)
    cfg.validate()  # split by clip, as documented for tiny sets
    rows = [{"clip_id": f"c{i}", "index": i, "family": "grid_small",
             "network": f"net{i % 2}"} for i in range(8)]
    split = dataset_splits(cfg, rows)
    test_nets = {f"net{int(c[1:]) % 2}" for c in split["test"]}
    train_nets = {f"net{int(c[1:]) % 2}" for c in split["train"]}
    assert test_nets & train_nets  # why a held-out network cannot be asked for here
    with pytest.raises(ValueError, match="needs networks_per_family >= 3"):
        dataclasses.replace(cfg, test_networks_per_family=1).validate()
