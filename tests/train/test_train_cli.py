"""raist train on a small dataset in the ClipStore layout, then raist identify with its model."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from raist.cli import main
from raist.data import store
from raist.data.clip import Labels, save_clip
from raist.risk.predictions import read_predictions
from raist.train.checkpoint import read_checkpoint
from tests.conftest import make_clip


def _dataset(root: Path) -> None:
    rows, splits = [], {"train": [], "val": [], "test": []}
    rng = np.random.default_rng(0)
    for i in range(14):
        clip = make_clip(f"c{i}", num_agents=2 + i % 2, seed=i, context=False)
        clip.features = None
        clip.frames = rng.integers(0, 255, (clip.num_frames, 32, 48, 3), dtype=np.uint8)
        if i % 2 == 0:
            clip.labels = Labels(np.zeros(clip.num_frames, np.int64))
        save_clip(clip, root / "clips" / f"{clip.clip_id}.npz")
        rows.append(json.dumps({"clip_id": clip.clip_id, "path": f"clips/{clip.clip_id}.npz",
                                "index": i}))
        splits["train" if i < 8 else "val" if i < 11 else "test"].append(clip.clip_id)
    (root / "dataset.json").write_text(json.dumps({"format_version": store.DATASET_FORMAT_VERSION}))
    (root / "manifest.jsonl").write_text("\n".join(rows) + "\n")
    (root / "splits.json").write_text(json.dumps(splits))


def test_train_then_identify(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, run = tmp_path / "data", tmp_path / "run"
    _dataset(data)
    args = ["train", "--data", str(data), "--out", str(run), "--backbone", "small",
            "--backbone-weights", "none", "--no-context", "--hidden-dim", "8", "--layers", "1",
            "--epochs", "2", "--batch-size", "4", "--distance-threshold", "20",
            "--position-scale", "0.05", "--position-features", "--motion-frame", "key",
            "--counterfactual-training",
            "--monitor", "val/stop_loss", "--dropout", "0.2", "--weight-decay", "1e-4",
            "--accelerator", "cpu", "--devices", "1"]
    assert main(args) == 0
    assert "best val/stop_loss" in capsys.readouterr().out
    ckpt = read_checkpoint(run / "best.pt")
    cfg, record = ckpt["model_config"], ckpt["record"]
    assert cfg.position_features and cfg.position_scale == 0.05 and cfg.input_dim == 64
    assert cfg.motion_frame == "key"
    assert cfg.dropout == 0.2 and record["train_config"]["monitor"] == "val/stop_loss"
    assert record["features"]["backbone"] == "small" and record["n_counterfactual"] > 0
    assert main(["identify", "--ckpt", str(run / "best.pt"), "--data", str(data),
                 "--out", str(tmp_path / "p.jsonl")]) == 0
    preds = read_predictions(tmp_path / "p.jsonl")
    assert [p.clip_id for p in preds] == ["c11", "c12", "c13"]
    assert all(p.fired == (p.p_stop >= record["delta"]) for p in preds)
    # the same network twice is an ensemble equal to it; its threshold is chosen on val
    capsys.readouterr()
    twice = ["identify", "--ckpt", str(run / "best.pt"), "--ckpt", str(run / "best.pt"),
             "--data", str(data), "--out", str(tmp_path / "e.jsonl")]
    assert main(twice) == 2
    assert "--choose-delta-on" in capsys.readouterr().err
    assert main([*twice, "--choose-delta-on", "val"]) == 0
    assert "mean of 2 networks" in capsys.readouterr().out
    for one, two in zip(preds, read_predictions(tmp_path / "e.jsonl"), strict=True):
        assert two.scores == pytest.approx(one.scores) and two.p_stop == pytest.approx(one.p_stop)


def test_train_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["train", "--data", str(tmp_path / "none"), "--out", str(tmp_path / "r")]) == 2
    assert "does not exist" in capsys.readouterr().err
    _dataset(tmp_path / "d")
    assert main(["train", "--data", str(tmp_path / "d"), "--out", str(tmp_path / "r"),
                 "--backbone", "s3d", "--backbone-weights", str(tmp_path / "missing.pth")]) == 2
    assert "missing.pth" in capsys.readouterr().err


def test_train_with_track_cues_then_identify(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    from raist.features.cues import CUE_DIM

    data, run = tmp_path / "data", tmp_path / "run"
    _dataset(data)
    args = ["train", "--data", str(data), "--out", str(run), "--backbone", "small",
            "--backbone-weights", "none", "--no-context", "--track-cues", "--hidden-dim", "8",
            "--layers", "1", "--epochs", "1", "--batch-size", "4", "--accelerator", "cpu"]
    assert main(args) == 0
    ckpt = read_checkpoint(run / "best.pt")
    assert ckpt["model_config"].input_dim == 64 + CUE_DIM
    assert ckpt["record"]["features"]["track_cues"] is True
    # identify rebuilds the cues from the model file's record
    assert main(["identify", "--ckpt", str(run / "best.pt"), "--data", str(data),
                 "--out", str(tmp_path / "p.jsonl")]) == 0
    assert len(read_predictions(tmp_path / "p.jsonl")) == 3
    capsys.readouterr()
    # with the context the cues cannot be multiplied in: a one-line error
    with_context = [a if a != "--no-context" else "--context" for a in args]
    assert main([*with_context, "--out", str(tmp_path / "r2")]) == 2
    assert "--no-context" in capsys.readouterr().err


def test_train_with_the_ego_intent_then_identify_from_each_source(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, run = tmp_path / "data", tmp_path / "run"
    _dataset(data)
    args = ["train", "--data", str(data), "--out", str(run), "--backbone", "small",
            "--backbone-weights", "none", "--no-context", "--track-cues", "--removal-head",
            "--agent-interactions", "--ego-intent", "--intent-dropout", "0.5",
            "--intent-features", "--hidden-dim", "8", "--layers", "1", "--epochs", "1",
            "--batch-size", "4", "--accelerator", "cpu"]
    assert main(args) == 0
    ckpt = read_checkpoint(run / "best.pt")
    assert ckpt["model_config"].ego_intent is True
    assert ckpt["model_config"].intent_features is True
    assert ckpt["record"]["train_config"]["intent_dropout"] == 0.5
    frees = {}
    for source in ("given", "predicted", "none"):
        out = tmp_path / f"{source}.jsonl"
        assert main(["identify", "--ckpt", str(run / "best.pt"), "--data", str(data),
                     "--out", str(out), "--intent", source]) == 0
        frees[source] = [p.extra["frees"] for p in read_predictions(out)]
    assert frees["given"] != frees["none"] and frees["predicted"] != frees["none"]
    capsys.readouterr()
    assert main([*args, "--out", str(tmp_path / "r2"), "--intent-dropout", "2"]) == 2
    assert "--intent-dropout" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["identify", "--ckpt", str(run / "best.pt"), "--data", str(data),
              "--out", str(tmp_path / "x.jsonl"), "--intent", "oracle"])
    capsys.readouterr()
    no_intent = [a for a in args if a not in ("--ego-intent", "--intent-features")]
    assert main([*no_intent, "--out", str(tmp_path / "r3")]) == 2
    assert "add --ego-intent" in capsys.readouterr().err
    features_alone = [a for a in args if a not in ("--ego-intent", "--intent-dropout", "0.5")]
    assert main([*features_alone, "--out", str(tmp_path / "r5")]) == 2
    assert "train with --ego-intent too" in capsys.readouterr().err
    no_head = [a for a in args if a not in ("--removal-head", "--agent-interactions")]
    assert main([*no_head, "--out", str(tmp_path / "r4")]) == 2
    assert "--removal-head" in capsys.readouterr().err
    ident = ["identify", "--ckpt", str(run / "best.pt"), "--data", str(data),
             "--out", str(tmp_path / "y.jsonl")]
    assert main([*ident, "--ego-intent", "left"]) == 2
    assert "leave it out with --data" in capsys.readouterr().err


def test_training_subsets_are_nested_and_checked() -> None:
    from raist.cli.errors import CommandError
    from raist.cli.run import training_subset

    ids = [f"c{i:03d}" for i in range(50)]
    small, large = training_subset(ids, 10), training_subset(ids, 30)
    assert len(small) == 10 and len(set(small)) == 10 and set(small) <= set(large)
    assert small == sorted(small, key=ids.index)  # the split's order is kept
    assert training_subset(ids, None) == ids and training_subset(ids, 50) == ids
    for bad in (0, 51):
        with pytest.raises(CommandError, match="choose 1 to 50"):
            training_subset(ids, bad)


def test_train_with_the_mobilenet_backbone(tmp_path: Path) -> None:
    data, run = tmp_path / "data", tmp_path / "run"
    _dataset(data)
    args = ["train", "--data", str(data), "--out", str(run), "--backbone", "mobilenetv2",
            "--no-context", "--hidden-dim", "8", "--layers", "1", "--epochs", "1",
            "--batch-size", "4", "--accelerator", "cpu"]
    assert main(args) == 0
    ckpt = read_checkpoint(run / "best.pt")
    assert ckpt["model_config"].input_dim == 96
    features = ckpt["record"]["features"]
    assert features["backbone"] == "mobilenetv2" and features["weights"] == "imagenet"
    cached = list((data / "features").iterdir())
    assert len(cached) == 1 and cached[0].name.startswith("mobilenetv2-")
    assert len(list(cached[0].glob("*.npz"))) == 11  # train and val clips
    assert main(["identify", "--ckpt", str(run / "best.pt"), "--data", str(data),
                 "--out", str(tmp_path / "p.jsonl")]) == 0
    assert len(read_predictions(tmp_path / "p.jsonl")) == 3


def test_train_with_averaging_says_best_pt_is_the_average(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, run = tmp_path / "data", tmp_path / "run"
    _dataset(data)
    assert main(["train", "--data", str(data), "--out", str(run), "--backbone", "small",
                 "--backbone-weights", "none", "--no-context", "--hidden-dim", "8",
                 "--layers", "1", "--epochs", "3", "--batch-size", "4", "--average-from", "1",
                 "--accelerator", "cpu", "--devices", "1"]) == 0
    printed = capsys.readouterr().out.strip().splitlines()[-1]
    record = json.loads((run / "train.json").read_text())["record"]
    average = record["val_with_recomputed_batch_norm"]["val/loss"]
    assert printed.startswith(f"raist train: model {run / 'best.pt'}, the mean of the weights "
                              f"of 2 epochs from --average-from 1: val/loss {average:.4f}; ")
    assert f"the best single epoch had val/loss {record['best_monitor']:.4f}" in printed
    assert printed.endswith(" training clips/s")
    args = ["train", "--data", str(data), "--out", str(run), "--backbone", "small",
            "--backbone-weights", "none", "--no-context", "--hidden-dim", "8", "--layers", "1",
            "--epochs", "3", "--batch-size", "4", "--average-from", "1", "--accelerator", "cpu",
            "--devices", "1"]
    assert main(args) == 0  # the same command again: the run had finished
    assert capsys.readouterr().out.strip().endswith("; no epoch was left to train")
