"""raist benchmark --quick on a tiny dataset: every row, the seed means, resuming."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from raist.cli import main
from raist.data.store import ClipStore
from raist.methods import identify
from raist.metrics.evaluate import evaluate_predictions
from raist.risk.predictions import read_predictions
from tests.train.test_train_cli import _dataset

ROWS = ["random", "range", "supervised-tracks", "raist", "li2020", "raist-no-temporal-conv"]
NETWORKS = [f"{row}-s{s}" for row in ("raist", "li2020", "raist-no-temporal-conv")
            for s in (1, 2)]


def _mtimes(out: Path) -> dict[str, float]:
    files = [*out.glob("*/best.pt"), *(out / "predictions").glob("*.jsonl")]
    return {str(f.relative_to(out)): f.stat().st_mtime_ns for f in files}


def test_quick_benchmark_reports_every_row_and_resumes_without_training_again(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    data, out = tmp_path / "data", tmp_path / "bench"
    _dataset(data)
    args = ["benchmark", "--quick", "--data", str(data), "--out", str(out),
            "--accelerator", "cpu"]
    assert main(args) == 0
    assert "6 networks to train, 2 at a time" in capsys.readouterr().out
    for name in ("results.json", "results.md", "timings.json", "macc_congestion.png"):
        assert (out / name).is_file(), name
    assert sorted(p.parent.name for p in out.glob("*/best.pt")) == sorted(NETWORKS)
    results = json.loads((out / "results.json").read_text())

    # one entry per run (the raist evaluate schema), every row aggregated under both rules
    seeded = [f"{row}/s{s}" for row in ROWS if row not in ("range", "supervised-tracks")
              for s in (1, 2)]
    at_f1 = [f"{row}@f1/s{s}" for row in ("raist", "li2020", "raist-no-temporal-conv")
             for s in (1, 2)]
    assert set(results["methods"]) == {*seeded, "range", "supervised-tracks",
                                       "supervised-tracks@f1", *at_f1}
    assert list(results["aggregate"]) == [
        "random", "range", "supervised-tracks", "supervised-tracks@f1", "raist", "raist@f1",
        "li2020", "li2020@f1", "raist-no-temporal-conv", "raist-no-temporal-conv@f1"]
    markdown = (out / "results.md").read_text()
    for title in ("Random Selection", "Range", "Supervised tracks (reference)", "RAIST (ours)",
                  "Li et al. (2020)", "RAIST w/o temporal convolution",
                  "RAIST (ours), delta for F1"):
        assert f"| {title} |" in markdown, title
    assert "raist benchmark --quick" in markdown and "![macc_congestion.png]" in markdown

    # the aggregate of a row is the mean (and sample std) of its runs' cells
    for key, row in results["aggregate"].items():
        for cell, agg in [*row["mAcc"].items(), ("f1", row["f1"]),
                          ("false_alarm", row["false_alarm"])]:
            values = [(results["methods"][r]["mAcc"] if cell in row["mAcc"]
                       else results["methods"][r])[cell] for r in row["runs"]]
            assert agg["values"] == values, (key, cell)
            if None not in values:
                assert agg["mean"] == pytest.approx(np.mean(values)), (key, cell)
                if len(values) > 1:
                    assert agg["std"] == pytest.approx(np.std(values, ddof=1)), (key, cell)
    congestion = results["aggregate"]["raist"]["mAcc"]["congestion"]
    assert congestion["ci"] is not None and len(congestion["values"]) == 2

    # range's entry is range run by hand through the registry and evaluated alone
    store = ClipStore(data)
    test = [store.load(i, images=False) for i in store.ids("test")]
    by_hand = evaluate_predictions(test, identify("range", None, test), resamples=200, seed=0)
    assert results["methods"]["range"] == by_hand["methods"]["range"]
    for run, chosen in results["thresholds"].items():
        assert 0.0 < chosen["delta"] < 1.0, run
    assert results["timings"]["train_s"].keys() == set(NETWORKS)

    # a rerun trains and identifies nothing, and gives the same table
    before = _mtimes(out)
    assert main(args) == 0
    said = capsys.readouterr().out
    assert "6 of 6 networks already trained" in said and "10 of 10 runs already identified" in said
    assert _mtimes(out) == before
    again = json.loads((out / "results.json").read_text())
    assert again["aggregate"] == results["aggregate"]

    # --ensembles adds each network row's ensemble of its two seeds, --ensemble one across
    # rows; neither trains anything more
    joint = "raist-both=raist,raist-no-temporal-conv"
    assert main([*args, "--ensembles", "--ensemble", joint]) == 0
    assert "6 of 6 networks already trained" in capsys.readouterr().out
    assert _mtimes(out) == before
    ens = json.loads((out / "results.json").read_text())
    assert list(ens["aggregate"])[4:8] == ["raist", "raist@f1", "raist-ens", "raist-ens@f1"]
    assert ens["aggregate"]["raist-ens"]["runs"] == ["raist-ens"]
    assert {"raist-ens", "raist-ens@f1", "li2020-ens"} <= set(ens["methods"])
    assert "raist-ens vs supervised-tracks" in ens["comparisons"]
    assert ens["timing"]["raist-ens"]["train_s"]["mean"] == pytest.approx(
        sum(ens["timings"]["train_s"][f"raist-s{s}"] for s in (1, 2)))
    assert "| RAIST (ours), ensemble of 2 seeds |" in (out / "results.md").read_text()
    assert list(ens["aggregate"])[-2:] == ["raist-both", "raist-both@f1"]
    assert ens["timing"]["raist-both"]["train_s"]["mean"] == pytest.approx(sum(
        ens["timings"]["train_s"][f"{row}-s{s}"] for s in (1, 2)
        for row in ("raist", "raist-no-temporal-conv")))
    assert "ensemble of 4 networks (raist, raist-no-temporal-conv)" in (
        out / "results.md").read_text()

    # a network without best.pt is left out of a report, and not trained for it
    (out / "raist-s1" / "best.pt").unlink()
    assert main([*args, "--report-only"]) == 0
    assert "1 network run without a trained model left out (`--report-only`): raist/s1." in (
        out / "results.md").read_text()
    partial = json.loads((out / "results.json").read_text())
    assert partial["aggregate"]["raist"]["runs"] == ["raist/s2"]
    assert "raist/s1" not in partial["methods"] and not (out / "raist-s1" / "best.pt").exists()

    # an interrupted training (a checkpoint, no best.pt) resumes; only its predictions change
    capsys.readouterr()
    assert main(args) == 0
    said = capsys.readouterr().out
    assert "5 of 6 networks already trained" in said and "9 of 10 runs already identified" in said
    assert (out / "raist-s1" / "logs" / "fit-1").is_dir()  # a second session
    after = _mtimes(out)
    changed = sorted(k for k in after if after[k] != before.get(k))
    assert changed == ["predictions/raist-s1.test.jsonl", "predictions/raist-s1.val.jsonl",
                       "raist-s1/best.pt"]
    assert [p.method for p in read_predictions(out / "predictions" / "raist-s1.test.jsonl")] \
        == ["raist/s1"] * len(test)

    # a finished run is not mixed into a table of another budget
    assert main([*args, "--epochs", "2"]) == 2
    err = capsys.readouterr().err
    assert "trained with other flags" in err and "--epochs" in err
