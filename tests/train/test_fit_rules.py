"""What ``fit`` decides for the user: the feature size, the monitor's name, averaging's rule."""

from __future__ import annotations

import dataclasses
import json
import logging
import re

import pytest
import torch

from raist.config import DemoConfig
from raist.train.checkpoint import best_monitor, load_model, read_checkpoint
from raist.train.run import fit
from tests.conftest import make_clip
from tests.train.test_train import FAST, TINY, _clips


def test_input_dim_comes_from_the_features_with_a_log_line(tmp_path, caplog):
    cfg = dataclasses.replace(FAST, epochs=1)
    with caplog.at_level(logging.INFO, logger="raist.train.run"):
        fit(_clips(4), _clips(2, seed=9), tmp_path, dataclasses.replace(TINY, input_dim=99), cfg)
    assert "ModelConfig.input_dim 99 replaced by the features' size 8" in caplog.text
    assert read_checkpoint(tmp_path / "best.pt")["model_config"].input_dim == 8


def test_features_of_different_sizes_are_refused_naming_the_clip(tmp_path):
    val = _clips(2, seed=9)
    wide = make_clip("wide", dim=12, seed=3)
    with pytest.raises(ValueError, match=r"clip 'wide': features of size 12, but clip 'c0' has 8"):
        fit(_clips(4), [*val, wide], tmp_path, TINY, FAST)
    assert not (tmp_path / "checkpoints").exists()


def test_with_averaging_the_monitor_does_not_change_the_network(tmp_path):
    clips = _clips(12)
    weights, records = [], []
    for monitor in ("val/loss", "val/macc"):
        cfg = dataclasses.replace(FAST, average_from=0, monitor=monitor)
        fit(clips[:8], clips[8:], tmp_path / monitor.replace("/", "-"), TINY, cfg)
        model, record = load_model(tmp_path / monitor.replace("/", "-") / "best.pt")
        weights.append(model.state_dict())
        records.append(record)
    for key, value in weights[0].items():
        assert torch.equal(value, weights[1][key]), key
    assert [r["monitor"] for r in records] == ["val/loss", "val/macc"]
    # so the demo does not name its run folder after the monitor when it averages
    swa = DemoConfig(average_from=10)
    assert dataclasses.replace(swa, monitor="val/macc").variant == swa.variant
    best = DemoConfig(average_from=None, ensemble=1)
    assert dataclasses.replace(best, monitor="val/macc").variant == best.variant + "-macc"


def test_best_monitor_reads_new_and_old_records():
    assert best_monitor({"monitor": "val/macc", "best_monitor": 61.5}) == ("val/macc", 61.5)
    old = {"best_val_loss": 61.5, "train_config": {"monitor": "val/macc"}}
    assert best_monitor(old) == ("val/macc", 61.5)  # the old field held a mAcc
    assert best_monitor({"best_val_loss": 0.7}) == ("val/loss", 0.7)
    assert best_monitor({"trained_on": "x"}) is None


def test_resuming_with_fewer_epochs_than_trained_is_refused_before_training(tmp_path):
    clips = _clips(6)
    run = tmp_path / "run"
    fit(clips[:4], clips[4:], run, TINY, dataclasses.replace(FAST, epochs=3))
    files = {p: p.read_bytes() for p in (run / "checkpoints" / "last.ckpt", run / "best.pt")}
    # 1 crashed in Lightning ("You restored a checkpoint with current_epoch=2 ..."); 2 went
    # through silently, keeping 3 epochs' weights under a record that said 2
    for asked in (1, 2):
        with pytest.raises(ValueError, match=rf"^{re.escape(str(run))} .*trained 3 epochs, "
                                             rf"more than --epochs {asked}; give --epochs 3 "
                                             r"or more .*another --out"):
            fit(clips[:4], clips[4:], run, TINY, dataclasses.replace(FAST, epochs=asked))
    assert all(p.read_bytes() == data for p, data in files.items())  # nothing was rewritten
    assert not (run / "logs" / "fit-1").exists()
    assert fit(clips[:4], clips[4:], run, TINY, dataclasses.replace(FAST, epochs=3)
               ).clips_per_second == 0.0  # as many epochs as trained: the finished run is reused


@pytest.mark.parametrize("mu", [float("nan"), -3.0])
def test_fit_refuses_a_distance_threshold_out_of_range(tmp_path, mu):
    # NaN removed every edge, and -3 acted as 3 (the gate compares d^2 <= mu^2)
    with pytest.raises(ValueError, match=r"ModelConfig.distance_threshold "
                                         rf"\(--distance-threshold\) is a distance > 0 .*got {mu}"):
        fit(_clips(4), _clips(2, seed=9), tmp_path,
            dataclasses.replace(TINY, distance_threshold=mu), FAST)
    assert not (tmp_path / "checkpoints").exists()


def test_rerunning_a_finished_averaged_run_keeps_its_model_file(tmp_path):
    # the averaged weights' batch norm is recomputed over augmented training batches with
    # dropout on; a rerun that trains nothing must not redraw them
    clips = _clips(8)
    run = tmp_path / "run"
    cfg = dataclasses.replace(FAST, epochs=2, average_from=0)
    model = dataclasses.replace(TINY, dropout=0.5)
    fit(clips[:6], clips[6:], run, model, cfg)
    files = {p: p.read_bytes() for p in (run / "best.pt", run / "train.json")}
    torch.manual_seed(12345)  # another random state than the first run ended with
    fit(clips[:6], clips[6:], run, model, cfg)
    assert all(p.read_bytes() == data for p, data in files.items())


def test_a_run_stopped_between_its_model_file_and_its_summary_writes_the_summary(tmp_path):
    # the rerun of a finished run kept the model file and returned, so a train.json lost to a
    # stop after best.pt was never written (raist benchmark reads its fit time there)
    clips = _clips(8)
    run = tmp_path / "run"
    cfg = dataclasses.replace(FAST, epochs=1)
    fit(clips[:6], clips[6:], run, TINY, cfg)
    first = json.loads((run / "train.json").read_text())
    model = (run / "best.pt").read_bytes()
    (run / "train.json").unlink()
    again = fit(clips[:6], clips[6:], run, TINY, cfg)
    summary = json.loads((run / "train.json").read_text())
    assert (run / "best.pt").read_bytes() == model
    assert summary["seconds"] == first["seconds"] == again.seconds > 0
    assert summary["record"] == first["record"]
    assert summary["model_config"] == first["model_config"]
    assert summary["epochs_run"] == first["epochs_run"]
    # a summary of another run (newer on disk than the model file) is written again too
    (run / "train.json").write_text(json.dumps({**first, "record": {"epochs": 99}}))
    fit(clips[:6], clips[6:], run, TINY, cfg)
    assert json.loads((run / "train.json").read_text())["record"] == first["record"]


@pytest.mark.parametrize("field", ["removal_head_weight", "head_listwise", "removal_ranking",
                                   "others_near"])
def test_a_nan_loss_weight_or_scale_is_refused_before_training(tmp_path, field):
    # `x < 0` let NaN through, to a NaN loss in the first step
    with pytest.raises(ValueError, match=rf"TrainConfig\.{field} .*got nan"):
        fit(_clips(4), _clips(2, seed=9), tmp_path, TINY,
            dataclasses.replace(FAST, **{field: float("nan")}))
    assert not (tmp_path / "checkpoints").exists()
