import dataclasses

import numpy as np
import pytest
import torch

from raist.config import ModelConfig, TrainConfig
from raist.data.batch import collate
from raist.data.clip import Labels
from raist.train.checkpoint import CheckpointError, load_model, read_checkpoint, save_model
from raist.train.module import class_weights
from raist.train.run import fit
from tests.conftest import make_clip

TINY = ModelConfig(input_dim=8, hidden_dim=8, num_layers=2)
FAST = TrainConfig(epochs=2, batch_size=4, progress_bar=False, accelerator="cpu", devices="1")


def _clips(n, seed=0):
    clips = []
    for i in range(n):
        c = make_clip(f"c{i}", num_agents=1 + i % 3, seed=seed + i)
        stim = np.zeros(c.num_frames, np.int64)
        if i % 2:
            stim[-1] = 1
        c.labels = Labels(stim, goal="cruising", cause="congestion" if i % 2 else None,
                          risk_ids=(10,) if i % 2 else ())
        clips.append(c)
    return clips


def test_class_weights_are_inverse_frequency():
    clips = _clips(4)
    clips[0].labels.stimulus[-1] = 1  # 3 stop, 1 go
    w = class_weights(clips, TINY)
    np.testing.assert_allclose(w["stop"], [4 / (2 * 1), 4 / (2 * 3)])
    assert w["goal"][0] == pytest.approx(1.0)


def test_class_weights_count_the_goals_of_the_mirrored_epochs():
    from raist.data.vocab import GOALS

    clips = _clips(10)
    for k, clip in enumerate(clips):
        clip.labels.goal = "left_turn" if k < 8 else "right_turn"
    left, right = GOALS.index("left_turn"), GOALS.index("right_turn")
    plain = class_weights(clips, TINY)["goal"]
    assert plain[left] == pytest.approx(10 / (2 * 8)) and plain[right] == pytest.approx(10 / 4)
    half = class_weights(clips, TINY, mirror=0.5)["goal"]  # 5 left, 5 right expected
    assert half[left] == pytest.approx(1.0) and half[right] == pytest.approx(1.0)
    most = class_weights(clips, TINY, mirror=0.75)["goal"]  # 3.5 left, 6.5 right
    assert most[left] == pytest.approx(10 / (2 * 3.5)) and most[right] == pytest.approx(10 / 13)


def test_model_file_round_trip(tmp_path):
    from raist.model import RAIST

    torch.manual_seed(0)
    model = RAIST(TINY).eval()
    save_model(tmp_path / "m.pt", model.state_dict(), TINY, {"trained_on": "x"})
    back, record = load_model(tmp_path / "m.pt")
    batch = collate(_clips(3))
    with torch.no_grad():
        torch.testing.assert_close(back(batch).stop_logits, model(batch).stop_logits)
    assert record == {"trained_on": "x"}
    assert read_checkpoint(tmp_path / "m.pt")["model_config"] == TINY


def test_checkpoint_errors(tmp_path):
    with pytest.raises(CheckpointError, match="does not exist"):
        read_checkpoint(tmp_path / "none.pt")
    (tmp_path / "bad.pt").write_bytes(b"garbage")
    with pytest.raises(CheckpointError, match="cannot be read"):
        read_checkpoint(tmp_path / "bad.pt")
    torch.save({"a": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointError, match="not a raist checkpoint"):
        read_checkpoint(tmp_path / "other.pt")


def test_checkpoints_record_the_motion_frame_and_old_ones_read_as_camera(tmp_path):
    from raist.model import RAIST

    key = dataclasses.replace(TINY, motion_features=True, motion_frame="key")
    save_model(tmp_path / "key.pt", RAIST(key).state_dict(), key)
    assert read_checkpoint(tmp_path / "key.pt")["model_config"].motion_frame == "key"
    assert load_model(tmp_path / "key.pt")[0].config.motion_frame == "key"
    old = torch.load(tmp_path / "key.pt", weights_only=True)
    del old["model_config"]["motion_frame"]  # written before the setting existed,
    old["version"] = 1  # by a version that wrote no digest
    del old["digest"]
    torch.save(old, tmp_path / "old.pt")
    assert read_checkpoint(tmp_path / "old.pt")["model_config"].motion_frame == "camera"


def test_fit_writes_run_and_resumes(tmp_path):
    clips = _clips(12)
    events = []
    result = fit(clips[:8], clips[8:], tmp_path / "run", TINY, FAST, report=events.append,
                 name="net")
    run = tmp_path / "run"
    for name in ("best.pt", "loss_curves.png", "train.json", "logs/fit-0/metrics.csv",
                 "checkpoints/last.ckpt"):
        assert (run / name).is_file(), name
    assert result.epochs_run == 2
    # the Lightning checkpoint holds its config and loads with weights_only=True
    lightning_ckpt = read_checkpoint(result.best_checkpoint)
    assert lightning_ckpt["model_config"] == TINY
    model, record = load_model(run / "best.pt")
    assert record["n_train"] == 8 and record["monitor"] == "val/loss"
    assert np.isfinite(record["best_monitor"]) and result.best_monitor == record["best_monitor"]
    assert result.monitor == "val/loss" and "best_val_loss" not in record
    assert 0.0 < record["delta"] < 1.0  # chosen on the validation clips
    # resume: two more epochs continue from last.ckpt
    more = fit(clips[:8], clips[8:], run, TINY, dataclasses.replace(FAST, epochs=4),
               report=events.append, name="net")
    assert more.epochs_run == 4
    assert more.clips_per_second == pytest.approx(8 * 2 / more.seconds)  # its own 2 epochs
    done = fit(clips[:8], clips[8:], run, TINY, dataclasses.replace(FAST, epochs=4))
    assert done.epochs_run == 4 and done.clips_per_second == 0.0  # nothing was left to train
    from raist.train.progress import EpochEnd, FitStart
    from raist.viz.plots import read_epoch_metrics

    first = read_epoch_metrics(run / "logs" / "fit-0" / "metrics.csv")
    second = read_epoch_metrics(run / "logs" / "fit-1" / "metrics.csv")
    assert sorted(first["val/loss"]) == [0, 1]
    assert sorted(second["val/loss"]) == [2, 3]  # resumed at epoch 2, not from scratch
    # the progress events: where each fit starts, then every epoch with the logged metrics
    assert [e for e in events if isinstance(e, FitStart)] == [FitStart("net", 0, 2),
                                                              FitStart("net", 2, 4)]
    ends = [e for e in events if isinstance(e, EpochEnd)]
    assert [(e.name, e.epoch, e.epochs) for e in ends] == [("net", k, 2 if k < 2 else 4)
                                                          for k in range(4)]
    for e in ends:
        metrics = first if e.epoch < 2 else second
        assert set(e.metrics) == {"train/loss", "val/loss", "val/stop_loss", "val/stop_acc"}
        for key, value in e.metrics.items():
            assert value == pytest.approx(metrics[key][e.epoch], rel=1e-6), key


def test_val_macc_picks_the_epoch_whose_removals_name_the_risk_best(tmp_path):
    from raist.metrics.evaluate import evaluate_predictions
    from raist.risk.intervention import identify_risk
    from raist.risk.threshold import mean_macc
    from raist.viz.plots import read_epoch_metrics

    clips = _clips(12)
    fit(clips[:8], clips[8:], tmp_path, TINY,
        dataclasses.replace(FAST, epochs=3, monitor="val/macc"))
    per_epoch = read_epoch_metrics(tmp_path / "logs" / "fit-0" / "metrics.csv")["val/macc"]
    assert sorted(per_epoch) == [0, 1, 2]
    model, record = load_model(tmp_path / "best.pt")
    assert record["monitor"] == "val/macc"  # the field says what it holds: a mAcc
    assert record["best_monitor"] == pytest.approx(max(per_epoch.values()))
    assert per_epoch[record["best_epoch"]] == max(per_epoch.values())
    preds = identify_risk(model, clips[8:], delta=0.0, groups=False)
    method = evaluate_predictions(clips[8:], preds)["methods"]["raist"]
    assert mean_macc(method) == pytest.approx(max(per_epoch.values()), abs=1e-4)


def _last_weights(run):
    state = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    return {k.removeprefix("model."): v for k, v in state["state_dict"].items()
            if k.startswith("model.")}


def test_a_resume_with_other_settings_or_a_damaged_checkpoint_is_refused(tmp_path):
    clips = _clips(12)
    run = tmp_path / "run"
    fit(clips[:8], clips[8:], run, TINY, dataclasses.replace(FAST, epochs=1))
    before = (run / "checkpoints" / "last.ckpt").read_bytes()
    with pytest.raises(ValueError, match=r"other settings \(model_config.hidden_dim: 8 -> 16"):
        fit(clips[:8], clips[8:], run, dataclasses.replace(TINY, hidden_dim=16), FAST)
    with pytest.raises(ValueError, match=r"train_config.learning_rate: 0.001 -> 0.01.*--no-resume"):
        fit(clips[:8], clips[8:], run, TINY, dataclasses.replace(FAST, learning_rate=0.01))
    with pytest.raises(ValueError, match="clip_ids"):  # other training clips, same count
        fit(clips[4:], clips[:4], run, TINY, FAST)
    assert (run / "checkpoints" / "last.ckpt").read_bytes() == before  # nothing was trained
    (run / "checkpoints" / "last.ckpt").write_bytes(before[: len(before) // 2])
    with pytest.raises(ValueError, match=r"last.ckpt is damaged .*delete it"):
        fit(clips[:8], clips[8:], run, TINY, FAST)
    # without resuming the folder trains again from scratch
    assert fit(clips[:8], clips[8:], run, TINY, FAST, resume=False).epochs_run == 2


def test_fit_refuses_fewer_than_one_epoch(tmp_path):
    clips = _clips(6)
    for epochs in (0, -1):
        with pytest.raises(ValueError, match=r"--epochs\) is a number of passes >= 1"):
            fit(clips[:4], clips[4:], tmp_path / "run", TINY,
                dataclasses.replace(FAST, epochs=epochs))


def test_weight_averaging_is_the_mean_over_epochs_and_survives_a_resume(tmp_path):
    from raist.model import RAIST
    from raist.train.averaging import recompute_batch_norm
    from raist.train.module import ClipDataModule

    clips = _clips(12)
    cfg = dataclasses.replace(FAST, epochs=1, average_from=0)
    fit(clips[:8], clips[8:], tmp_path, TINY, cfg)
    first = _last_weights(tmp_path)  # after epoch 0
    _, record = load_model(tmp_path / "best.pt")
    assert record["weights"] == "average" and record["averaged_epochs"] == 1
    fit(clips[:8], clips[8:], tmp_path, TINY, dataclasses.replace(cfg, epochs=2))  # resumes
    second = _last_weights(tmp_path)  # after epoch 1
    model, record = load_model(tmp_path / "best.pt")
    assert record["averaged_epochs"] == 2 and record["batch_norm"] == "recomputed"
    assert record["batch_norm_batches"] == 2  # 8 training clips in batches of 4
    averaged = model.state_dict()
    mean = {k: (first[k] + second[k]) / 2 if v.is_floating_point() else second[k]
            for k, v in averaged.items()}
    # the batch-norm statistics are those of the averaged weights on the training batches
    expected = RAIST(TINY)
    expected.load_state_dict(mean)
    loader = ClipDataModule(clips[:8], clips[8:], cfg).train_dataloader()
    assert recompute_batch_norm(expected, loader) == 2
    moved = 0
    for key, value in averaged.items():
        if key.endswith(("running_mean", "running_var")):
            torch.testing.assert_close(value, expected.state_dict()[key])
            assert not torch.allclose(value, mean[key])  # not the mean of the epochs' statistics
        elif value.is_floating_point():
            torch.testing.assert_close(value, mean[key])
            moved += int(not torch.equal(first[key], second[key]))
        else:
            assert torch.equal(value, second[key])
    assert moved > 0  # the epochs really differ
    for name in ("recomputed", "averaged"):
        scores = record[f"val_with_{name}_batch_norm"]
        assert np.isfinite(scores["val/loss"]) and 0.0 <= scores["val/macc"] <= 100.0


def test_fit_rejects_empty_split(tmp_path):
    with pytest.raises(ValueError, match="both splits"):
        fit(_clips(2), [], tmp_path, TINY, FAST)


@pytest.mark.parametrize("change, match", [
    ({"late_entry": 1.5}, "late-entry"),
    ({"early_exit": -0.1}, "early-exit"),
    ({"mirror": -0.1}, "--mirror"),
    ({"removal_head_weight": -1.0}, "removal-head-weight"),
    ({"removal_ranking": -1.0}, "removal-ranking"),
    ({"removal_ranking": 1.0, "ranking_candidates": 1}, "ranking-candidates"),
    ({"counterfactual_others": -1}, "counterfactual-others"),
    ({"others_near": -5.0}, "others-near"),
    ({"monitor": "val/acc"}, "--monitor"),
    ({"average_from": 2}, "--average-from"),
    ({"size_pool": -1}, "--size-pool"),
    ({"size_pool": 2, "strategy": "ddp"}, "--size-pool 0"),
])
def test_fit_rejects_out_of_range_settings(tmp_path, change, match):
    with pytest.raises(ValueError, match=match):
        fit(_clips(4), _clips(2, seed=9), tmp_path, TINY, dataclasses.replace(FAST, **change))
    assert not (tmp_path / "checkpoints").exists()  # rejected before anything is written


def test_counterfactual_dataset_follows_the_simulated_interventions():
    from raist.train.module import CounterfactualDataset

    clip = make_clip("s", num_agents=4, seed=3)  # Stop, risk object 10
    clip.labels.risk_groups = ((11, 12),)
    go_clip = _clips(1)[0]  # a Go clip gives nothing
    data = CounterfactualDataset([clip, go_clip], seed=0, others_per_clip=2)
    assert len(data) == 2 + 2 + 2 and data.num_counterfactual == 4
    items = data.epoch_clips()
    assert [c.clip_id for c in items[:4]] == ["s", go_clip.clip_id, "s~without-10",
                                              "s~without-11-12"]
    freed = items[2]
    assert not freed.labels.is_stop and freed.labels.cause is None
    assert freed.tracks.track_ids.tolist() == [11, 12, 13]
    assert not items[3].labels.is_stop
    for still in items[4:]:  # only agent 13 is neither a risk object nor in a group
        assert still.clip_id == "s~without-13"
        assert still.labels.is_stop and still.labels.risk_ids == (10,)
    assert clip.labels.is_stop and clip.num_agents == 4  # the original is untouched


def test_counterfactual_dataset_redraws_the_other_agent_every_epoch():
    from raist.train.module import CounterfactualDataset

    clip = make_clip("s", num_agents=6, seed=3)  # risk object 10; others 11..15
    data = CounterfactualDataset([clip], seed=0, others_per_clip=1)
    drawn = []
    for epoch in range(12):
        data.set_epoch(epoch)
        drawn.append(data[2].clip_id)
        assert data[2].clip_id == drawn[-1]  # reproducible within an epoch
    assert len(set(drawn)) >= 3
    assert all(int(d.rsplit("-", 1)[1]) in {11, 12, 13, 14, 15} for d in drawn)


def test_near_draws_weigh_the_other_agents_by_their_distance_to_the_ego():
    from raist.train.module import CounterfactualDataset, _nearness

    clip = make_clip("s", num_agents=4, seed=3)  # risk object 10; others 11, 12, 13
    k = clip.key_frame
    clip.tracks.position[:, :, :] = 0.0
    clip.tracks.present[:, :] = True
    clip.tracks.position[1:, k, 2] = [5.0, 15.0, 45.0]  # 11, 12, 13 ahead of the ego [m]
    clip.tracks.present[3, k] = False  # 13 is not seen at the key frame: its nearest frame
    clip.tracks.position[3, :, 2] = 45.0
    weights = np.exp(-np.array([5.0, 15.0, 45.0]) / 10.0)
    np.testing.assert_allclose(_nearness(clip, [11, 12, 13], 10.0), weights / weights.sum())
    data = CounterfactualDataset([clip], seed=0, others_per_clip=1, others_near=10.0)
    drawn = []
    for epoch in range(400):
        data.set_epoch(epoch)
        drawn.append(int(data[2].clip_id.rsplit("-", 1)[1]))
    share = [drawn.count(i) / len(drawn) for i in (11, 12, 13)]
    assert share[0] > 0.6 and share[0] > share[1] > share[2]  # expected 0.73, 0.27, 0.005
    uniform = CounterfactualDataset([clip], seed=0, others_per_clip=1)
    assert uniform.others[0][2] is None


def _removal_logit(model, batch, row, node):
    """Stop-minus-Go logit of clip ``row`` without node ``node``, one clip at a time."""
    mask = batch.mask[row : row + 1].clone()
    mask[:, :, node] = False
    with torch.no_grad():
            out = model.forward_tensors(
            batch.appearance[row : row + 1], batch.position[row : row + 1], mask,
            batch.vulnerable[row : row + 1], batch.context[row : row + 1],
            category=batch.category[row : row + 1], ego_pose=batch.ego_pose[row : row + 1])
    return float(out.stop_logits[0, 1] - out.stop_logits[0, 0])


@pytest.mark.parametrize("frame", ["camera", "key"])
def test_removal_ranking_loss_is_the_softmax_over_single_removals(frame):
    from raist.model import RAIST
    from raist.train.module import removal_ranking_loss

    stop_risk = make_clip("a", num_agents=4, seed=3)  # Stop; tracks 10..13 = nodes 1..4
    stop_risk.labels = dataclasses.replace(stop_risk.labels, risk_ids=(12,))  # node 3
    go = _clips(1)[0]  # Go: never ranked
    two = make_clip("b", num_agents=2, seed=4)  # Stop, risk object node 1
    two.meta["yaw_rate"] = [0.2, 0.4, 0.4, 0.3, 0.3]  # the ego turns left [rad/s]
    batch = collate([stop_risk, go, two])
    torch.manual_seed(0)
    model = RAIST(dataclasses.replace(TINY, context=True, motion_frame=frame,
                                      motion_features=frame == "key")).eval()
    with torch.no_grad():
        loss = removal_ranking_loss(model, batch, candidates=8)

    def listwise(row, nodes, risk_node):
        freeing = torch.tensor([-_removal_logit(model, batch, row, n) for n in nodes])
        return float(freeing.logsumexp(0) - freeing[nodes.index(risk_node)])

    expected = (listwise(0, [1, 2, 3, 4], 3) + listwise(2, [1, 2], 1)) / 2
    assert loss is not None and float(loss) == pytest.approx(expected, rel=1e-5)
    # fewer candidates: the risk object is always among them, the loss only shrinks
    with torch.no_grad():
        small = removal_ranking_loss(model, batch, candidates=2)
    assert small is not None and float(small) <= float(loss) + 1e-6
    # no Stop clip with a present risk object: nothing to rank
    assert removal_ranking_loss(model, collate([go]), candidates=8) is None


def test_removal_ranking_trains_and_is_logged(tmp_path):
    cfg = dataclasses.replace(FAST, removal_ranking=1.0, ranking_candidates=3)
    result = fit(_clips(8), _clips(4, seed=50), tmp_path / "run", TINY, cfg)
    from raist.viz.plots import read_epoch_metrics

    metrics = read_epoch_metrics(tmp_path / "run" / "logs" / "fit-0" / "metrics.csv")
    assert sorted(metrics["train/ranking_loss"]) == [0, 1]
    assert all(np.isfinite(v) and v >= 0 for v in metrics["train/ranking_loss"].values())
    assert result.epochs_run == 2


def test_last_checkpoint_holds_the_last_epoch_when_the_best_is_older(tmp_path):
    # validate on the training clips with Stop and Go swapped: the better the network learns,
    # the worse its validation Stop loss, so the best checkpoint stays at epoch 0
    train = _clips(8)
    flipped = []
    for c in _clips(8):
        stim = 1 - c.labels.stimulus
        c.labels = dataclasses.replace(c.labels, stimulus=stim, cause=None, risk_ids=())
        flipped.append(c)
    cfg = dataclasses.replace(FAST, epochs=3, learning_rate=1e-2, monitor="val/stop_loss")
    fit(train, flipped, tmp_path / "run", TINY, cfg)
    ckpt = tmp_path / "run" / "checkpoints"
    assert [p.name for p in ckpt.glob("best-*.ckpt")] == ["best-epoch=000.ckpt"]
    def last_epoch():
        return torch.load(ckpt / "last.ckpt", map_location="cpu", weights_only=True)["epoch"]

    assert last_epoch() == 2
    more = fit(train, flipped, tmp_path / "run", TINY, dataclasses.replace(cfg, epochs=4))
    assert more.epochs_run == 4
    assert last_epoch() == 3


def test_late_entries_hide_the_start_of_tracks_and_keep_their_last_frame():
    from raist.train.module import late_entries

    clip = make_clip("a", num_agents=4, num_frames=6, seed=5)
    clip.tracks.present[:] = True
    clip.tracks.present[3, 1:] = False  # one present frame: never changed
    rng = np.random.default_rng(0)
    late = late_entries(clip, rng, prob=1.0)
    first = late.tracks.present.argmax(axis=1)
    assert (first[:3] >= 1).all()  # every track with two or more frames now starts later
    for n in range(3):  # ...and is present from its new start to the end
        row = late.tracks.present[n]
        assert row[first[n]:].all() and not row[: first[n]].any()
    np.testing.assert_array_equal(late.tracks.present[3], clip.tracks.present[3])
    assert clip.tracks.present.all(axis=1)[:3].all()  # the input is not modified
    assert late.labels == clip.labels
    assert late_entries(clip, rng, prob=0.0) is clip


def test_early_exits_hide_the_end_of_tracks_and_keep_their_first_frame():
    from raist.train.module import early_exits

    clip = make_clip("a", num_agents=4, num_frames=6, seed=5)
    clip.tracks.present[:] = True
    clip.tracks.present[2, :2] = False  # present from frame 2 on
    clip.tracks.present[3, 1:] = False  # one present frame: never changed
    rng = np.random.default_rng(0)
    early = early_exits(clip, rng, prob=1.0)
    present = early.tracks.present
    last = present.shape[1] - 1 - present[:, ::-1].argmax(axis=1)
    assert (last[:3] < 5).all()  # every track with two or more frames now ends earlier
    for n, start in enumerate((0, 0, 2)):  # ...and is present from its start to its new end
        assert present[n, start:last[n] + 1].all() and not present[n, last[n] + 1:].any()
        assert not present[n, :start].any()
    np.testing.assert_array_equal(present[3], clip.tracks.present[3])
    assert clip.tracks.present[:2].all()  # the input is not modified
    assert early.labels == clip.labels
    assert early_exits(clip, rng, prob=0.0) is clip


def test_hidden_frames_draw_late_entries_as_before_and_early_exits_apart():
    from raist.train.module import HiddenFramesDataset, early_exits, late_entries

    clips = _clips(4)
    for c in clips:
        c.tracks.present[:] = True
    late = HiddenFramesDataset(clips, late_entry=0.5, seed=3)
    both = HiddenFramesDataset(clips, late_entry=0.5, early_exit=0.5, seed=3)
    late.set_epoch(2)
    both.set_epoch(2)
    for i, clip in enumerate(clips):
        # the late entries come from (seed, epoch, item, 1) with or without early exits
        expected = late_entries(clip, np.random.default_rng((3, 2, i, 1)), 0.5)
        np.testing.assert_array_equal(late[i].tracks.present, expected.tracks.present)
        then = early_exits(expected, np.random.default_rng((3, 2, i, 2)), 0.5)
        np.testing.assert_array_equal(both[i].tracks.present, then.tracks.present)
    assert HiddenFramesDataset(clips, early_exit=1.0)[0].tracks.present[:, -1].sum() < len(
        clips[0].tracks.track_ids)


def test_late_entry_dataset_redraws_per_epoch_and_wraps_the_counterfactual_set():
    from raist.train.module import CounterfactualDataset, HiddenFramesDataset

    clips = _clips(6)
    for c in clips:
        c.tracks.present[:] = True
    data = HiddenFramesDataset(CounterfactualDataset(clips, seed=0), late_entry=0.5, seed=0)
    assert len(data) == len(data.base)
    epoch0 = [data[i].tracks.present.copy() for i in range(len(data))]
    assert [data[i].tracks.present.tolist() for i in range(len(data))] == [
        p.tolist() for p in epoch0]  # the same epoch draws the same
    data.set_epoch(1)
    assert data.base.epoch == 1
    epoch1 = [data[i].tracks.present for i in range(len(data))]
    assert any((a != b).any() for a, b in zip(epoch0, epoch1, strict=True))


def test_counterfactual_release_drops_what_the_branch_let_drive_on():
    from raist.train.module import CounterfactualDataset
    from tests.risk.test_release import _queue_scene, _with_records

    # rows / ids: 10 queued car, 11 queued bicycle, 12 crossing car, 13 person, 14 parked car
    clip = _with_records(_queue_scene(), [
        {"removed": ["x2"], "moved": {"q0": 6.0, "q1": 6.0, "c4": 0.0}},
        {"removed": ["q1"], "moved": {"q0": 3.0, "x2": 5.0, "c4": 0.0}},
        {"removed": ["q0"], "moved": {"q1": 0.0, "x2": 5.0, "c4": 0.0}},
    ], {"q0": 0.0, "q1": 0.0, "x2": 5.0, "c4": 0.0})
    clip.labels = dataclasses.replace(clip.labels, cause="crossing_vehicle", risk_ids=(12,))
    plain = CounterfactualDataset([clip], seed=0, others_per_clip=1)
    assert plain[1].tracks.track_ids.tolist() == [10, 11, 13, 14]  # the queue still stands
    data = CounterfactualDataset([clip], seed=0, others_per_clip=1, release=True)
    freed = data[1]
    assert freed.clip_id == "queue~without-12-10-11" and not freed.labels.is_stop
    assert freed.tracks.track_ids.tolist() == [13, 14]
    seen = set()
    for epoch in range(30):
        data.set_epoch(epoch)
        still = data[2]
        assert still.labels.is_stop and data.item_agents(2) == still.num_agents
        seen.add(still.clip_id)
    # the queued car stays a candidate of its own; without the bicycle the car behind it goes
    assert seen == {"queue~without-10", "queue~without-11-10", "queue~without-13",
                    "queue~without-14"}
    assert data.item_agents(1) == 2
