"""raist train --method li2020 / attention-selector, then raist identify with their models."""

from __future__ import annotations

from pathlib import Path

import pytest

from raist.cli import main
from raist.risk.predictions import read_predictions
from raist.train.checkpoint import read_checkpoint
from tests.train.test_train_cli import _dataset


def test_train_and_identify_the_other_methods(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    data = tmp_path / "data"
    _dataset(data)
    common = ["--data", str(data), "--backbone", "small", "--backbone-weights", "none",
              "--no-context", "--hidden-dim", "8", "--epochs", "1", "--batch-size", "4",
              "--accelerator", "cpu", "--devices", "1"]
    for method in ("li2020", "attention-selector"):
        run = tmp_path / method
        assert main(["train", "--method", method, "--out", str(run), *common]) == 0
        ckpt = read_checkpoint(run / "best.pt")
        assert ckpt["method"] == method and ckpt["model_config"].hidden_dim == 8
        assert ckpt["record"]["method"] == method
        out = tmp_path / f"{method}.jsonl"
        assert main(["identify", "--ckpt", str(run / "best.pt"), "--data", str(data),
                     "--out", str(out)]) == 0
        preds = read_predictions(out)
        assert [p.clip_id for p in preds] == ["c11", "c12", "c13"]
        assert {p.method for p in preds} == {method}
        assert all(p.fired == (p.p_stop >= ckpt["record"]["delta"]) for p in preds)
    capsys.readouterr()
    li = str(tmp_path / "li2020" / "best.pt")
    assert main(["identify", "--ckpt", li, "--ckpt", li, "--data", str(data), "--out",
                 str(tmp_path / "e.jsonl"), "--delta", "0.5"]) == 2
    assert "an ensemble averages RAIST networks" in capsys.readouterr().err
    attention = str(tmp_path / "attention-selector" / "best.pt")
    assert main(["identify", "--ckpt", attention, "--data", str(data), "--out",
                 str(tmp_path / "x.jsonl"), "--epsilon", "0.1"]) == 2
    assert "does not score removals" in capsys.readouterr().err
    for flags, named in ((["--queue-release"], "--queue-release / --release-model"),
                         (["--queue-release", "--queue-gate", "0.5"], "--queue-gate"),
                         (["--head-weight", "0.5"], "--head-weight")):
        for ckpt in (li, attention):
            out = tmp_path / "refused.jsonl"
            assert main(["identify", "--ckpt", ckpt, "--data", str(data), "--out", str(out),
                         *flags]) == 2
            err = capsys.readouterr().err
            assert named in err and "does not read it" in err and not out.exists()
    assert main(["train", "--method", "range", "--out", str(tmp_path / "r"), *common]) == 2
    assert "expected a method with a network" in capsys.readouterr().err
