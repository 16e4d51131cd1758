"""Bad input to the command line: one line naming what is wrong, exit status 2, before the work."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from raist.cli import main
from tests.train.test_train_cli import _dataset

TRAIN = ["--backbone", "small", "--backbone-weights", "none", "--no-context", "--hidden-dim",
         "8", "--layers", "1", "--epochs", "1", "--batch-size", "4", "--accelerator", "cpu"]


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("bad-input")
    data, run = root / "data", root / "run"
    _dataset(data)
    assert main(["train", "--data", str(data), "--out", str(run), *TRAIN]) == 0
    return data, run / "best.pt"


def _error(capsys: pytest.CaptureFixture[str], argv: list[str]) -> str:
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err.strip().splitlines()[-1]


def test_identify_on_a_damaged_or_missing_clip_is_one_line(
        trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, ckpt = trained
    copy = tmp_path / "data"
    shutil.copytree(data, copy, ignore=shutil.ignore_patterns("features"))
    clip = copy / "clips" / "c12.npz"
    clip.write_bytes(clip.read_bytes()[:200])
    line = _error(capsys, ["identify", "--ckpt", str(ckpt), "--data", str(copy),
                           "--out", str(tmp_path / "p.jsonl")])
    assert line.startswith("raist identify: error: ") and "c12.npz is not a raist clip" in line
    clip.unlink()
    line = _error(capsys, ["identify", "--ckpt", str(ckpt), "--data", str(copy),
                           "--out", str(tmp_path / "p.jsonl")])
    assert "c12.npz does not exist" in line
    assert not (tmp_path / "p.jsonl").exists()


def test_a_split_member_missing_from_the_manifest_is_said(
        trained: tuple[Path, Path], tmp_path: Path) -> None:
    data, ckpt = trained
    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    manifest = copy / "manifest.jsonl"
    rows = [r for r in manifest.read_text().splitlines() if json.loads(r)["clip_id"] != "c12"]
    manifest.write_text("\n".join(rows) + "\n")
    with pytest.warns(UserWarning, match=r"split 'test' .* lists 1 clip\(s\) that its manifest "
                                         r"does not hold \(e.g. \['c12'\]\)"):
        assert main(["identify", "--ckpt", str(ckpt), "--data", str(copy),
                     "--out", str(tmp_path / "p.jsonl")]) == 0


def test_identify_thresholds_and_paths_are_checked_first(
        trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, ckpt = trained
    base = ["identify", "--ckpt", str(ckpt), "--data", str(data)]
    for delta in ("2", "nan", "-0.1"):
        line = _error(capsys, [*base, "--out", str(tmp_path / "p.jsonl"), "--delta", delta])
        assert "--delta is a threshold on P(Stop) in [0, 1]" in line
    folder = tmp_path / "adir"
    folder.mkdir()
    assert "--out: " in _error(capsys, [*base, "--out", str(folder)])
    assert "is a folder" in _error(capsys, [*base, "--out", str(folder)])
    line = _error(capsys, ["identify", "--ckpt", str(ckpt.parent), "--data", str(data),
                           "--out", str(tmp_path / "p.jsonl")])
    assert f"is a folder; pass {ckpt}" in line


def test_evaluate_into_a_folder_fails_before_the_work(
        trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, ckpt = trained
    preds = tmp_path / "p.jsonl"
    assert main(["identify", "--ckpt", str(ckpt), "--data", str(data), "--out", str(preds)]) == 0
    folder = tmp_path / "adir"
    folder.mkdir()
    line = _error(capsys, ["evaluate", "--data", str(data), "--predictions", str(preds),
                           "--json", str(folder)])
    assert line == f"raist evaluate: error: --json: {folder} is a folder; give the path of a " \
                   "file to write"


def test_a_trained_baseline_never_learns_or_chooses_on_what_it_is_scored_on(
        trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, _ = trained
    base = ["baseline", "--data", str(data), "--method", "supervised-tracks",
            "--out", str(tmp_path / "p.jsonl")]
    line = _error(capsys, [*base, "--split", "val", "--train-split", "val"])
    assert line.startswith("raist baseline: error: --train-split val is the split predicted")
    line = _error(capsys, [*base, "--split", "val", "--train-split", "test"])
    assert "--train-split test: the test split is read once" in line
    line = _error(capsys, [*base, "--val-split", "test"])
    assert "--val-split test: iterations and thresholds are chosen on validation" in line
    model = tmp_path / "m.npz"
    model.write_bytes(b"")  # never read: the splits are refused first
    line = _error(capsys, [*base, "--load", str(model), "--val-split", "test", "--delta", "0.5"])
    assert "--val-split test" in line
    assert not (tmp_path / "p.jsonl").exists()


def test_an_error_under_a_progress_bar_starts_a_line(
        trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, _ = trained
    copy = tmp_path / "data"
    shutil.copytree(data, copy, ignore=shutil.ignore_patterns("features"))
    preds = tmp_path / "p.jsonl"
    assert main(["baseline", "--data", str(copy), "--method", "range", "--out", str(preds)]) == 0
    last = json.loads((copy / "splits.json").read_text())["test"][-1]
    clip = copy / "clips" / f"{last}.npz"
    clip.write_bytes(clip.read_bytes()[:200])
    capsys.readouterr()
    assert main(["evaluate", "--data", str(copy), "--predictions", str(preds)]) == 2
    err = capsys.readouterr().err
    assert "loading:" in err  # the clips were loading under a bar when the damaged one came
    assert "\nraist evaluate: error: " in err and f"{last}.npz is not a raist clip" in err


def test_train_refuses_fewer_than_one_epoch_and_a_resume_with_other_settings(
        trained: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, ckpt = trained
    for epochs in ("0", "-1"):
        args = ["train", "--data", str(data), "--out", str(tmp_path / "r"), *TRAIN,
                "--epochs", epochs]
        assert "is a number of passes >= 1" in _error(capsys, args)
    assert not (tmp_path / "r").exists()  # refused before anything was written
    run = tmp_path / "run"
    shutil.copytree(ckpt.parent, run)
    line = _error(capsys, ["train", "--data", str(data), "--out", str(run), *TRAIN,
                           "--epochs", "2", "--hidden-dim", "16"])
    assert "model_config.hidden_dim: 8 -> 16" in line and "--no-resume" in line


def test_video_settings_and_the_mix_are_checked(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    video = tmp_path / "v.mp4"
    video.write_bytes(b"not read: the settings fail first")
    for flag, value in (("--fps", "0"), ("--fps", "-1"), ("--height", "0")):
        line = _error(capsys, ["extract", "--video", str(video), "--out", str(tmp_path / "x"),
                               "--profile", "cpu", flag, value])
        assert f"({flag}) must be a finite number > 0" in line
    for weight in ("nan", "inf"):
        line = _error(capsys, ["simulate", "--out", str(tmp_path / "s"), "--clips", "3",
                               "--mix", f"crossing_vehicle={weight}"])
        assert "weights must be finite" in line
    assert not (tmp_path / "s" / "dataset.json").exists()


def test_hdd_prepare_names_a_missing_root(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    line = _error(capsys, ["hdd", "prepare", "--root", str(tmp_path / "nothing"), "--out",
                           str(tmp_path / "out"), "--profile", "cpu"])
    assert f"--root {tmp_path / 'nothing'}: no such folder" in line


def test_identify_refuses_the_flags_it_would_ignore(tmp_path: Path,
                                                   capsys: pytest.CaptureFixture[str]) -> None:
    video = ["identify", "--ckpt", str(tmp_path / "never-read.pt"), "--video",
             str(tmp_path / "v.mp4"), "--out", str(tmp_path / "o.mp4")]
    line = _error(capsys, [*video, "--epsilon", "0.1", "--name", "mine", "--split", "val"])
    assert line == ("raist identify: error: --split, --epsilon, --name: read with --data only, "
                    "a --video would ignore them; leave them out or identify a dataset")
    assert "--choose-delta-on" in _error(capsys, [*video, "--choose-delta-on", "val"])
    assert "--head-weight" in _error(capsys, [*video, "--head-weight", "0"])
    line = _error(capsys, ["identify", "--ckpt", str(tmp_path / "never-read.pt"), "--data",
                           str(tmp_path), "--out", str(tmp_path / "p.jsonl"), "--delta", "0.5",
                           "--choose-delta-on", "val"])
    assert "--choose-delta-on val chooses the threshold that --delta 0.5 gives" in line


def test_identify_never_chooses_its_thresholds_on_test(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    base = ["identify", "--ckpt", str(tmp_path / "never-read.pt"), "--data", str(tmp_path),
            "--out", str(tmp_path / "p.jsonl"), "--choose-delta-on", "test"]
    for split in ("test", "val"):
        line = _error(capsys, [*base, "--split", split])
        assert "--choose-delta-on test: the thresholds are chosen on validation" in line
    assert not (tmp_path / "p.jsonl").exists()


def test_extract_checks_its_out_folder_before_the_work(tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    video = tmp_path / "v.mp4"
    video.write_bytes(b"not read: the output folder fails first")
    run = ["extract", "--video", str(video), "--profile", "cpu", "--random-weights"]
    (tmp_path / "file").write_text("x")
    line = _error(capsys, [*run, "--out", str(tmp_path / "file")])
    assert line == f"raist extract: error: --out: {tmp_path / 'file'} is a file; give the " \
                   "dataset folder to write"
    # a simulated dataset: its manifest and splits would have been replaced (its clips lost)
    sim = tmp_path / "sim"
    sim.mkdir()
    (sim / "dataset.json").write_text(json.dumps({"format": "raist-sim", "format_version": 1}))
    (sim / "manifest.jsonl").write_text('{"clip_id": "a", "path": "clips/a.npz"}\n')
    line = _error(capsys, [*run, "--out", str(sim)])
    assert f"--out: {sim} holds another dataset" in line and "give a new folder" in line
    assert (sim / "manifest.jsonl").read_text() == '{"clip_id": "a", "path": "clips/a.npz"}\n'


def test_identify_video_checks_the_files_beside_its_mp4_first(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    # OUT.json and OUT.predictions.jsonl were first written after all the work
    video = ["identify", "--ckpt", str(tmp_path / "never-read.pt"), "--video",
             str(tmp_path / "v.mp4"), "--out", str(tmp_path / "o.mp4")]
    for name in ("o.json", "o.predictions.jsonl"):
        (tmp_path / name).mkdir()
        line = _error(capsys, video)
        assert line.startswith(f"raist identify: error: --out: {tmp_path / name} is a folder")
        (tmp_path / name).rmdir()
