"""The learnt queue release: pairs, their labels from branch records, the model, identification."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from raist.cli import main
from raist.data.clip import Clip, Tracks
from raist.risk import identify_risk
from raist.risk.release import (
    PAIR_FEATURE_NAMES,
    ReleaseConfig,
    ReleaseModel,
    fit_release,
    load_release_model,
    pair_labels,
    pair_rows,
)
from raist.risk.trees import TreeEnsemble, write_model_file
from tests.risk.test_intervention import _go, _model, _queue_scene

SUMO = ["q0", "q1", "x2", "p3", "c4"]  # the queue scene's rows: queued car, queued bicycle,
# crossing car, standing person, parked car


def _column(name: str) -> int:
    return PAIR_FEATURE_NAMES.index(name)


def _constant(log_odds: float) -> ReleaseModel:
    """A model without trees: every pair gets expit(log_odds)."""
    empty_i, empty_f = np.zeros(0, np.int64), np.zeros(0)
    trees = TreeEnsemble(empty_i, empty_f, np.zeros(0, bool), empty_i, empty_i,
                         np.zeros(0, bool), empty_f, empty_i, log_odds,
                         len(PAIR_FEATURE_NAMES))
    return ReleaseModel(trees)


def _with_records(clip: Clip, branches: list[dict], factual: dict[str, float]) -> Clip:
    meta = {**clip.meta, "sumo_ids": SUMO,
            "counterfactual": {"fork_frame": 0, "branches": branches, "factual_moved": factual}}
    return dataclasses.replace(clip, meta=meta)


def test_pairs_are_every_other_track_with_each_queued_one_and_their_geometry():
    clip = _queue_scene()
    pairs, X = pair_rows(clip)
    assert pairs == [(1, 0), (2, 0), (3, 0), (4, 0), (0, 1), (2, 1), (3, 1), (4, 1)]
    assert X.shape == (8, len(PAIR_FEATURE_NAMES))
    crossing = X[pairs.index((2, 0))]
    kf = clip.key_frame
    x2 = float(clip.tracks.position[2, kf, 0])
    assert crossing[_column("dx_key")] == pytest.approx(x2)
    assert crossing[_column("dz_key")] == pytest.approx(8.0)  # 14 m against 6 m ahead
    assert crossing[_column("queue_between")] == 1  # the bicycle at 12 m
    assert crossing[_column("removed_in_queue")] == 0
    assert crossing[_column("queued_rank")] == 0 and crossing[_column("queue_size")] == 2
    assert crossing[_column("queued_is_car")] == 1 and crossing[_column("queued_is_bicycle")] == 0
    assert crossing[_column("cross_ahead")] == pytest.approx(8.0)  # reaches x = 0 at 14 m
    # moving at 3 m/s along x from (x2, 8) relative to the car: nearest 8 m away
    assert crossing[_column("pair_dca")] == pytest.approx(8.0, abs=1e-4)
    assert crossing[_column("pair_tca")] == pytest.approx(-x2 / 3.0, abs=1e-4)
    bicycle = X[pairs.index((1, 0))]
    assert bicycle[_column("removed_in_queue")] == 1 and bicycle[_column("queue_between")] == 0
    assert bicycle[_column("dz_key")] == pytest.approx(6.0)
    assert np.isnan(bicycle[_column("cross_ahead")])  # standing: it never reaches x = 0


def test_pair_labels_read_the_single_removal_branches():
    clip = _with_records(_queue_scene(), [
        {"removed": ["x2"], "moved": {"q0": 6.0, "q1": 0.3, "c4": 0.0}},
        {"removed": ["q1"], "moved": {"q0": 0.2, "x2": 5.0, "c4": 0.0}},
        {"removed": ["c4"], "moved": {"q0": 0.2, "x2": 5.0}},  # q1 not recorded
        {"removed": ["x2", "q1"], "moved": {"q0": 9.0}},  # a group: not a pair's label
    ], {"q0": 0.2, "q1": 0.1, "x2": 5.0, "c4": 0.0})
    pairs, _ = pair_rows(clip)
    labels = dict(zip(pairs, pair_labels(clip, pairs).tolist(), strict=True))
    assert labels == {(1, 0): 0, (2, 0): 1, (3, 0): -1, (4, 0): 0,
                      (0, 1): -1, (2, 1): 0, (3, 1): -1, (4, 1): -1}
    # a 2 m bar: the queued car drove 5.8 m farther, still released; 0.2 m is not
    assert pair_labels(clip, pairs, release=6.0)[pairs.index((2, 0))] == 0
    # a clip simulated before the records existed labels nothing
    assert (pair_labels(_queue_scene(), pairs) == -1).all()


def test_the_model_releases_the_pairs_at_or_above_its_threshold():
    clip = _queue_scene()
    assert _constant(3.0).held(clip) == [(1,), (0,), (0, 1), (0, 1), (0, 1)]
    assert _constant(-3.0).held(clip) == [()] * 5
    assert _constant(3.0).with_threshold(0.99).held(clip) == [()] * 5
    with pytest.raises(ValueError, match=r"in \[0, 1\]"):
        _constant(0.0).with_threshold(1.5)


def test_identification_with_a_release_model_removes_what_it_releases():
    clip = _queue_scene()
    model = _model(2, readout="last", motion_features=True, position_features=True)
    ids = clip.tracks.track_ids.tolist()
    release = _constant(3.0)
    (learnt,) = identify_risk(model, [clip], delta=0.0, queue_release=release, batch_size=3)
    for row, held in enumerate(release.held(clip)):
        gone = [ids[row], *(ids[k] for k in held)]
        assert learnt.scores[ids[row]] == pytest.approx(_go(model, clip.without_tracks(gone)),
                                                        abs=1e-5)
    (none,) = identify_risk(model, [clip], delta=0.0, queue_release=_constant(-3.0))
    (plain,) = identify_risk(model, [clip], delta=0.0)
    assert none.scores == pytest.approx(plain.scores)


def _jittered(seed: int) -> Clip:
    """The queue scene moved a little, with branches where only the crossing car releases."""
    rng = np.random.default_rng(seed)
    clip = _queue_scene()
    pos = clip.tracks.position.copy()
    pos[:, :, 2] += rng.uniform(-1.0, 1.0, (5, 1)).astype(np.float32)
    pos[2, :, 0] += np.float32(rng.uniform(-1.0, 1.0))
    tracks = Tracks(clip.tracks.track_ids, clip.tracks.category, clip.tracks.boxes,
                    clip.tracks.present, pos, clip.tracks.visibility)
    freed = float(rng.uniform(3.0, 8.0))
    return _with_records(dataclasses.replace(clip, clip_id=f"q{seed}", tracks=tracks), [
        {"removed": ["x2"], "moved": {"q0": freed, "q1": freed, "c4": 0.0}},
        {"removed": ["q0"], "moved": {"q1": 0.0, "x2": 5.0, "c4": 0.0}},
        {"removed": ["q1"], "moved": {"q0": 0.0, "x2": 5.0, "c4": 0.0}},
        {"removed": ["c4"], "moved": {"q0": 0.0, "q1": 0.0, "x2": 5.0}},
    ], {"q0": 0.0, "q1": 0.0, "x2": 5.0, "c4": 0.0})


def test_a_fitted_model_learns_who_releases_and_survives_a_round_trip(tmp_path: Path):
    cfg = ReleaseConfig(iterations=(10, 30), min_samples_leaf=5)
    train = [_jittered(s) for s in range(40)]
    val = [_jittered(s) for s in range(40, 50)]
    model = fit_release(train, val, cfg)
    record = model.record
    assert record["train_pairs"] == 40 * 6 and record["train_released"] == 40 * 2
    assert record["iterations"] in (10, 30) and record["val_auc"] == pytest.approx(1.0)
    assert model.held(_jittered(99)) == [(), (), (0, 1), (), ()]
    assert record["val_precision"] == 1.0 and record["val_recall"] == 1.0
    # the rule also releases the car queued behind the bicycle and the parked car
    assert record["val_rule_precision"] < 0.7
    path = tmp_path / "release.npz"
    model.save(path)
    again = load_release_model(path)
    clip = _jittered(98)
    np.testing.assert_array_equal(again.probabilities(clip), model.probabilities(clip))
    assert again.threshold == model.threshold and again.record == record
    with pytest.raises(ValueError, match="simulate the dataset again"):
        fit_release([_queue_scene()], val, cfg)  # no records: no labelled pair
    no_queue = [_jittered(60).without_tracks([10, 11])]  # records, but no one queued
    with pytest.raises(ValueError, match=r"val clips have no labelled pair \(1 of 1 with branch "
                                         r"records, none .* queued .*simulate more clips"):
        fit_release(train, no_queue, cfg)


def test_a_damaged_or_missing_model_file_is_refused_with_the_fix(tmp_path: Path):
    with pytest.raises(FileNotFoundError, match="raist fit-release"):
        load_release_model(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(ValueError, match="not a raist-queue-release model file"):
        load_release_model(bad)
    other = tmp_path / "other.npz"  # a model file of another kind (e.g. supervised-tracks)
    write_model_file(other, {"format": "raist-supervised-tracks", "version": 1}, {})
    with pytest.raises(ValueError, match="header field 'format' expected 'raist-queue-release'"):
        load_release_model(other)


def test_cli_identify_checks_the_release_flags(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    base = ["identify", "--ckpt", str(tmp_path / "m.pt"), "--data", str(tmp_path),
            "--out", str(tmp_path / "p.jsonl")]
    assert main([*base, "--release-threshold", "0.3"]) == 2
    assert "add --release-model" in capsys.readouterr().err
    assert main([*base, "--release-model", str(tmp_path / "none.npz")]) == 2
    assert "raist fit-release" in capsys.readouterr().err


def test_cli_fit_release_writes_a_model_that_identify_reads(tmp_path: Path,
                                                            capsys: pytest.CaptureFixture[str]):
    from tests.bench.folders import write_dataset

    write_dataset(tmp_path / "data", {"train": [_jittered(s) for s in range(40)],
                                      "val": [_jittered(s) for s in range(40, 50)]})
    out = tmp_path / "release.npz"
    assert main(["fit-release", "--data", str(tmp_path / "data"), "--out", str(out),
                 "--threshold", "0.4"]) == 0
    assert '"train_pairs": 240' in capsys.readouterr().out
    model = load_release_model(out)
    assert model.threshold == 0.4 and model.held(_jittered(99)) == [(), (), (0, 1), (), ()]
    write_dataset(tmp_path / "old", {"train": [_queue_scene()], "val": [_queue_scene()]})
    assert main(["fit-release", "--data", str(tmp_path / "old"), "--out", str(out)]) == 2
    assert "simulate the dataset again" in capsys.readouterr().err
