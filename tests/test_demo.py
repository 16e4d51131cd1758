"""``raist demo --quick``: simulate, train, identify and evaluate end to end, in about a minute."""

from __future__ import annotations

import json
from pathlib import Path

from raist.cli import main
from raist.data.vocab import AGENT_CAUSES
from raist.risk.predictions import read_predictions


def test_demo_quick_writes_every_report(tmp_path: Path, capsys) -> None:  # type: ignore[no-untyped-def]
    out = tmp_path / "demo"
    run = "run-raist-posfeat-cf"  # the demo's network variant
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| Method |" in printed and "Range" in printed
    for name in ("results.md", "results.json", "loss_curves.png", "macc_vs_iou.png",
                 "predictions.jsonl", f"{run}/best.pt", "data/manifest.jsonl"):
        assert (out / name).is_file(), name
    results = json.loads((out / "results.json").read_text())
    assert set(results["methods"]) == {"raist", "raist@f1", "random", "range"}
    assert set(results["n_samples"]) == set(AGENT_CAUSES)
    for method in results["methods"].values():
        assert set(method["mAcc"]) == set(AGENT_CAUSES)
        assert "f1" in method and "false_alarm" in method
    methods = {p.method for p in read_predictions(out / "predictions.jsonl")}
    assert methods == {"raist", "raist@f1", "random", "range"}
    assert "raist demo --quick" in (out / "results.md").read_text()
    # a rerun resumes: the simulated clips are reused and training continues from last.ckpt
    manifest = (out / "data" / "manifest.jsonl").read_text()
    assert main(["demo", "--quick", "--out", str(out)]) == 0
    assert (out / "data" / "manifest.jsonl").read_text() == manifest
    assert json.loads((out / run / "train.json").read_text())["epochs_run"] == 1


def test_variant_names_the_training_switches():
    from raist.config import DemoConfig

    cfg = DemoConfig(counterfactual_others=2, late_entry=0.3, removal_ranking=0.5)
    assert cfg.variant == "raist-posfeat-cf-o2-late0.3-rank0.5"
    assert DemoConfig().variant == "raist-posfeat-cf"
    assert DemoConfig(train_seed=2).variant == "raist-posfeat-cf-s2"
