"""The benchmark's identification of trained runs: a network it cannot identify with."""

from __future__ import annotations

from pathlib import Path

import pytest

from raist.cli import main
from raist.methods.li2020 import Li2020, Li2020Config
from raist.train.checkpoint import save_model
from tests.train.test_train_cli import _dataset


def test_a_model_without_its_feature_settings_is_one_line_naming_the_run(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, out = tmp_path / "data", tmp_path / "bench"
    _dataset(data)
    config = Li2020Config(input_dim=8, hidden_dim=4)
    (out / "li2020-s1").mkdir(parents=True)
    model = out / "li2020-s1" / "best.pt"
    save_model(model, Li2020(config).state_dict(), config, {})  # no "features" in its record
    assert main(["benchmark", "--quick", "--data", str(data), "--out", str(out),
                 "--accelerator", "cpu", "--methods", "li2020", "--ablations", "--seeds", "1",
                 "--resamples", "0", "--report-only"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert f"run li2020/s1 ({model})" in err and "does not record its feature settings" in err
