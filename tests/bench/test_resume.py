"""A resumed benchmark on a dataset whose splits changed since its runs were made."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from raist.cli import main
from tests.train.test_train_cli import _dataset


def _move_a_training_clip_to_test(data: Path) -> None:
    splits = json.loads((data / "splits.json").read_text())
    splits["test"].append(splits["train"].pop())
    (data / "splits.json").write_text(json.dumps(splits))


def test_runs_are_identified_again_when_the_splits_changed(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, out = tmp_path / "data", tmp_path / "bench"
    _dataset(data)
    args = ["benchmark", "--quick", "--data", str(data), "--out", str(out),
            "--accelerator", "cpu", "--methods", "range", "random", "--ablations",
            "--resamples", "20"]
    assert main(args) == 0
    assert main(args) == 0
    assert "3 of 3 runs already identified" in capsys.readouterr().out
    _move_a_training_clip_to_test(data)
    assert main(args) == 0
    assert "already identified" not in capsys.readouterr().out
    results = json.loads((out / "results.json").read_text())
    assert results["n_clips"] == 4
    assert {name: m["n_missing"] for name, m in results["methods"].items()} == {
        "range": 0, "random/s1": 0, "random/s2": 0}


def test_a_finished_network_trained_on_other_clips_is_refused(tmp_path: Path) -> None:
    from raist.bench.train import BenchmarkError, _check_finished, split_digests

    data, folder = tmp_path / "data", tmp_path / "raist-s1"
    _dataset(data)
    folder.mkdir()
    before = split_digests(data)
    (folder / "bench.json").write_text(json.dumps(
        {"flags": ["--epochs", "1"], "clips": {s: before[s] for s in ("train", "val")}}))
    _check_finished(folder, ["--epochs", "1"], before)  # the same clips: taken
    _move_a_training_clip_to_test(data)
    now = split_digests(data)
    assert now["train"] != before["train"] and now["val"] == before["val"]
    with pytest.raises(BenchmarkError, match="trained on other train clips"):
        _check_finished(folder, ["--epochs", "1"], now)
    (folder / "bench.json").write_text(json.dumps({"flags": ["--epochs", "1"]}))
    _check_finished(folder, ["--epochs", "1"], now)  # a record without digests: unchecked


def test_a_run_trained_again_from_scratch_counts_only_its_new_training(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from raist.bench import train as bench_train
    from raist.bench.config import BenchmarkConfig, Row, Run
    from raist.bench.timings import Timings

    monkeypatch.setattr(bench_train, "train_command",
                        lambda cfg, data, out, run: [sys.executable, "-c", "pass"])
    out, run = tmp_path / "bench", Run(Row("raist", "raist", "RAIST"), 1)
    timings = Timings(tmp_path / "timings.json")
    timings.add_training(run.stem, 1000.0)  # its folder was deleted since, to train it again
    bench_train.train_runs(BenchmarkConfig(epochs=1), tmp_path / "data", out, [run], timings,
                           lambda _: None)
    assert timings.training_seconds(run.stem, None) < 100.0
    checkpoints = out / run.stem / "checkpoints"
    checkpoints.mkdir()
    (checkpoints / "last.ckpt").write_bytes(b"")  # interrupted: it resumes from here
    timings.add_training(run.stem, 1000.0)
    bench_train.train_runs(BenchmarkConfig(epochs=1), tmp_path / "data", out, [run], timings,
                           lambda _: None)
    assert timings.training_seconds(run.stem, None) > 1000.0


@pytest.mark.parametrize("text", ["{", "[]"])
def test_a_damaged_record_of_the_benchmark_names_its_file(tmp_path: Path, text: str) -> None:
    from raist.bench.timings import Timings
    from raist.bench.train import BenchmarkError, _check_finished

    (tmp_path / "timings.json").write_text(text)
    with pytest.raises(ValueError, match=r"timings\.json is damaged .*delete it"):
        Timings(tmp_path / "timings.json")
    folder = tmp_path / "raist-s1"
    folder.mkdir()
    (folder / "bench.json").write_text(text)
    with pytest.raises(BenchmarkError, match=r"bench\.json is damaged .*delete it"):
        _check_finished(folder, ["--epochs", "1"])
