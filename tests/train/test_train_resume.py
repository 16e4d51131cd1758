"""A resumed training run equals the uninterrupted one bit for bit (one thread).

The SIGKILL version, with kills at random moments of a ``raist train`` process, is
``benchmarks/fault_train_kill.py`` (slow-marked test below).
"""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from raist.train.module import EpochShuffle
from raist.train.run import fit
from tests.train.test_train import FAST, TINY, _clips

ROOT = Path(__file__).resolve().parents[2]


def _last(run: Path) -> dict[str, object]:
    return torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)


def test_epoch_shuffle_is_a_function_of_seed_and_epoch() -> None:
    a, b = EpochShuffle(10, seed=3), EpochShuffle(10, seed=3)
    first = list(a)
    assert sorted(first) == list(range(10)) and list(a) == first  # a permutation, repeatable
    a.set_epoch(1)
    assert list(a) != first
    b.set_epoch(1)
    assert list(b) == list(a)  # a fresh sampler (a resumed run) draws the same order


def test_resumed_fit_gives_the_uninterrupted_weights_bit_for_bit(tmp_path: Path) -> None:
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        clips = _clips(12)
        model = dataclasses.replace(TINY, dropout=0.3, removal_head=True)
        train = dataclasses.replace(FAST, epochs=3, counterfactual_training=True,
                                    late_entry=0.5, removal_ranking=0.5, ranking_candidates=2,
                                    mirror=0.5)
        fit(clips[:8], clips[8:], tmp_path / "whole", model, train)
        fit(clips[:8], clips[8:], tmp_path / "parts", model, dataclasses.replace(train, epochs=1))
        fit(clips[:8], clips[8:], tmp_path / "parts", model, train)  # resumes at epoch 1
    finally:
        torch.set_num_threads(threads)
    whole, parts = _last(tmp_path / "whole"), _last(tmp_path / "parts")
    assert whole["epoch"] == parts["epoch"] == 2
    for key, value in whole["state_dict"].items():  # type: ignore[attr-defined]
        assert torch.equal(value, parts["state_dict"][key]), key  # type: ignore[index]
    opt_w = whole["optimizer_states"][0]["state"]  # type: ignore[index]
    opt_p = parts["optimizer_states"][0]["state"]  # type: ignore[index]
    for key in opt_w:
        for name in opt_w[key]:
            assert torch.equal(opt_w[key][name], opt_p[key][name]), (key, name)


@pytest.mark.slow
def test_raist_train_killed_at_random_moments_resumes_to_the_same_weights(
        tmp_path: Path) -> None:
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, str(ROOT / "benchmarks" / "fault_train_kill.py"), "--kills", "2",
           "--epochs", "4", "--kill-seed", "1", "--out", str(tmp_path)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=900, check=False)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    report = json.loads(res.stdout)
    assert report["kills_that_interrupted_a_run"] >= 1
    assert not report["best_pt_weights_different"] and not report["last_ckpt_weights_different"]
    assert report["best_pt_record_equal"] and report["best_pt_settings_equal"]


def test_a_restart_interrupted_before_its_first_epoch_does_not_resume_the_old_run(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import lightning as L

    from raist.train.checkpoint import read_checkpoint

    clips = _clips(8)
    fit(clips[:6], clips[6:], tmp_path, TINY, FAST)  # the old run, finished
    new = dataclasses.replace(FAST, learning_rate=FAST.learning_rate / 10)

    def killed(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(L.Trainer, "fit", killed)
        with pytest.raises(KeyboardInterrupt):
            fit(clips[:6], clips[6:], tmp_path, TINY, new, resume=False)  # killed in epoch 0
    result = fit(clips[:6], clips[6:], tmp_path, TINY, new)  # resumes the new run
    assert result.clips_per_second > 0  # it trained: the old run's epochs are not the new ones
    record = read_checkpoint(result.best_model)["record"]
    assert record["train_config"]["learning_rate"] == new.learning_rate


def test_a_run_killed_before_its_model_file_writes_it_when_rerun(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from raist.train import run as run_module
    from raist.train.checkpoint import read_checkpoint

    clips = _clips(8)
    fit(clips[:6], clips[6:], tmp_path, TINY, dataclasses.replace(FAST, epochs=1))
    longer = dataclasses.replace(FAST, epochs=2)

    def killed(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(run_module, "save_model", killed)
        with pytest.raises(KeyboardInterrupt):  # epoch 2 trained, best.pt not yet written
            fit(clips[:6], clips[6:], tmp_path, TINY, longer)
    fit(clips[:6], clips[6:], tmp_path, TINY, longer)  # nothing left to train
    record = read_checkpoint(tmp_path / "best.pt")["record"]
    assert record["train_config"]["epochs"] == 2  # not the 1-epoch run's file


def test_a_run_started_again_plots_only_its_own_epochs(tmp_path: Path) -> None:
    from raist.viz.plots import fit_logs, read_epoch_metrics

    clips = _clips(8)
    fit(clips[:6], clips[6:], tmp_path, TINY, dataclasses.replace(FAST, epochs=2))
    fit(clips[:6], clips[6:], tmp_path, TINY, dataclasses.replace(FAST, epochs=1), resume=False)
    logs = fit_logs(tmp_path)
    assert [p.parent.name for p in logs] == ["fit-0"]  # the old run's fit-0 was read too
    assert len(read_epoch_metrics(logs)["val/loss"]) == 1  # not the old run's epoch 2
    assert (tmp_path / "logs" / "earlier-0" / "fit-0" / "metrics.csv").is_file()  # kept
