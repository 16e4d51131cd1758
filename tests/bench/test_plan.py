"""The benchmark's rows, runs and raist train flags; its aggregates on hand-built predictions."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from raist.bench.aggregate import aggregate_rows, compare_rows, entry_name
from raist.bench.config import (
    ABLATIONS,
    BenchmarkConfig,
    Row,
    plan_rows,
    plan_runs,
    train_flags,
    what_it_trains,
)
from raist.metrics.evaluate import evaluate_predictions
from tests.metrics.helpers import always_right, always_wrong, two_agent_set


def test_rows_follow_the_registry_and_the_ablations_and_runs_follow_the_seeds():
    cfg = BenchmarkConfig(methods=("range", "raist", "li2020", "random"),
                          ablations=("no-distance-gate", "no-context"), seeds=3)
    rows, notes = plan_rows(cfg)
    assert [r.name for r in rows] == ["range", "raist", "li2020", "random",
                                      "raist-no-distance-gate", "raist-paper"]
    assert rows[-1].recipe == ("--no-counterfactual-training",)  # the paper's own training
    assert len(notes) == 2 and "no-context" in notes[0]  # the features have no context
    runs = plan_runs(rows, cfg.seeds)
    assert [r.name for r in runs if r.row.name in ("range", "random")] == [
        "range", "random/s1", "random/s2", "random/s3"]  # range does not depend on the seed
    assert [r.stem for r in runs if r.row.name == "raist-no-distance-gate"] == [
        "raist-no-distance-gate-s1", "raist-no-distance-gate-s2", "raist-no-distance-gate-s3"]
    with_context, _ = plan_rows(BenchmarkConfig(context=True, ablations=("no-context",)))
    assert with_context[-2].name == "raist-no-context"
    every, _ = plan_rows(BenchmarkConfig())
    assert {"supervised-tracks", "attention-selector", "raist-no-ego-feature"} <= {
        r.name for r in every}
    with pytest.raises(ValueError, match="unknown method.*'nope'.*li2020"):
        plan_rows(BenchmarkConfig(methods=("nope",)))
    with pytest.raises(ValueError, match="unknown ablation.*no-distance-gate"):
        plan_rows(BenchmarkConfig(ablations=("no-gate",)))
    with pytest.raises(ValueError, match="--seeds"):
        plan_runs(rows, 0)
    with pytest.raises(ValueError, match="leave the table without a row"):
        plan_rows(BenchmarkConfig(methods=(), ablations=(), variants=()))
    clash = BenchmarkConfig(methods=("raist",), ablations=(), variants=(),
                            additions=(("raist-ens", ("--mirror", "0.5")),))
    assert [r.name for r in plan_rows(clash)[0]] == ["raist", "raist-ens"]
    with pytest.raises(ValueError, match="row raist-ens: with --ensembles it is also the name"):
        plan_rows(dataclasses.replace(clash, ensembles=True))


def test_an_ablation_is_raists_recipe_with_its_switch_last():
    cfg = BenchmarkConfig(epochs=3, hidden_dim=16, accelerator="gpu", devices="2",
                          strategy="ddp")
    rows, _ = plan_rows(BenchmarkConfig(methods=("raist", "li2020"),
                                        ablations=("no-counterfactual-training",)))
    raist, li, ablation, paper = (plan_runs([row], 1)[0] for row in rows)
    assert "--track-cues" in train_flags(cfg, raist)
    assert not {"--track-cues", "--counterfactual-training"} & set(train_flags(cfg, paper))
    flags = train_flags(cfg, ablation)
    assert flags[:4] == ["--method", "raist", "--seed", "1"]
    assert flags[-1] == "--no-counterfactual-training"
    assert flags.index("--counterfactual-training") < flags.index("--no-counterfactual-training")
    assert flags[-2] == "--no-removal-head"  # the head learns from the counterfactuals too
    assert flags.index("--removal-head") < flags.index("--no-removal-head")
    assert train_flags(cfg, raist) == flags[:-2]
    li_flags = train_flags(cfg, li)
    assert "--counterfactual-training" not in li_flags  # Li et al.: Stop/Go on the clips
    for shared in (["--epochs", "3"], ["--hidden-dim", "16"], ["--devices", "2"]):
        at = li_flags.index(shared[0])
        assert li_flags[at:at + 2] == shared and shared[0] in flags
    placement = flags.index("--accelerator")
    assert flags[placement:placement + 6] == ["--accelerator", "gpu", "--devices", "2",
                                              "--strategy", "ddp"]
    assert what_it_trains(flags) == flags[:placement] + flags[placement + 6:]
    assert set(ABLATIONS) == {"no-temporal-conv", "no-context", "no-vulnerability-weights",
                              "no-fourier-mapping", "no-distance-gate", "no-ego-feature",
                              "no-counterfactual-training", "no-removal-head"}


def test_aggregates_are_the_seed_means_with_the_interval_of_the_mean():
    clips = two_agent_set(per_cause=(10, 11, 0, 12), no_agent=(None, "sign") * 5)
    rows = [Row("raist", "raist", "RAIST (ours)"), Row("range", "range", "Range", seeded=False)]
    runs = plan_runs(rows, 2)
    preds = (always_right(clips, "raist/s1") + always_wrong(clips, "raist/s2")
             + always_wrong(clips, "range"))
    results = evaluate_predictions(clips, preds, resamples=100, seed=1)
    agg = aggregate_rows(rows, runs, clips, preds, results, resamples=100, seed=1)
    assert list(agg) == ["raist", "range"]  # no @f1 predictions here
    raist = agg["raist"]
    assert raist["runs"] == ["raist/s1", "raist/s2"] and raist["seeds"] == [1, 2]
    cell = raist["mAcc"]["crossing_vehicle"]
    assert cell["values"] == [100.0, 0.0] and cell["mean"] == 50.0
    assert cell["std"] == pytest.approx(np.std([100.0, 0.0], ddof=1))
    assert cell["ci"] == [50.0, 50.0]  # right and wrong on the same resampled clips
    assert raist["mAcc"]["parked_vehicle"] == {"mean": None, "std": None,
                                               "values": [None, None], "ci": None}
    assert raist["false_alarm"]["values"] == [0.0, 100.0]
    rng = agg["range"]
    assert rng["runs"] == ["range"] and rng["f1"]["std"] is None  # one run: no std
    assert rng["mAcc"]["congestion"]["mean"] == results["methods"]["range"]["mAcc"][
        "congestion"]
    cmp = compare_rows(agg, clips, preds, resamples=100, seed=1)
    assert list(cmp) == ["raist vs range"]
    assert cmp["raist vs range"]["cells"]["congestion"]["diff"] == 50.0
    assert cmp["raist vs range"]["rule"] == "every clip"
    assert entry_name(runs[0], "@f1") == "raist@f1/s1" and entry_name(runs[-1], "") == "range"


def test_command_errors_are_one_line(tmp_path, capsys):
    from raist.cli import main

    out = str(tmp_path / "out")
    assert main(["benchmark", "--out", out, "--data", str(tmp_path / "none")]) == 2
    assert "no dataset there (no splits.json)" in capsys.readouterr().err
    assert main(["benchmark", "--out", out, "--data", out, "--methods", "nope"]) == 2
    assert "unknown method(s) ['nope']" in capsys.readouterr().err
    assert main(["benchmark", "--out", out, "--epochs", "3", "--average-from", "3"]) == 2
    assert "--average-from: expected an epoch in [0, 3)" in capsys.readouterr().err
    assert main(["benchmark", "--out", out, "--seeds", "0"]) == 2
    assert "--seeds: expected a number >= 1" in capsys.readouterr().err
    for flag, value, least in (("--resamples", "-1", 0), ("--train-clips", "0", 1),
                               ("--hidden-dim", "0", 1), ("--size-pool", "-2", 0),
                               ("--clips", "0", 1), ("--workers", "0", 1)):
        assert main(["benchmark", "--out", out, "--data", out, flag, value]) == 2
        assert f"{flag}: expected a number >= {least}, got {value}" in capsys.readouterr().err
    (tmp_path / "sim" / "data").mkdir(parents=True)  # a dataset of other settings there
    (tmp_path / "sim" / "data" / "dataset.json").write_text(
        '{"format": "raist-sim", "format_version": 1, "config": {"seed": 999}}')
    assert main(["benchmark", "--out", str(tmp_path / "sim"), "--preset", "demo", "--clips",
                 "2", "--methods", "range", "--ablations"]) == 2
    assert "holds a dataset made with other settings (seed" in capsys.readouterr().err
    compared = ["benchmark", "--out", out, "--methods", "range", "raist", "--ablations"]
    assert main([*compared, "--compare", "raist", "raist-ens"]) == 2
    err = capsys.readouterr().err
    assert "--compare: no row 'raist-ens' in this table; its rows: range raist" in err
    assert main([*compared, "--ensemble", "both=raist,raist-lw"]) == 2
    assert "--ensemble both: no row 'raist-lw' in this table" in capsys.readouterr().err
    assert main([*compared, "--ensemble", "raist=raist"]) == 2
    assert "the table already has a row 'raist'" in capsys.readouterr().err
    assert main([*compared, "--ensembles", "--ensemble", "raist-ens=raist"]) == 2
    assert "the table already has a row 'raist-ens'" in capsys.readouterr().err
    assert main([*compared, "--ensemble", "both=raist,range"]) == 2  # was refused after training
    assert "must be network rows of one method, got raist (raist), range (range)" in \
        capsys.readouterr().err
    assert main([*compared, "--seeds", "1", "--ensemble", "one=raist"]) == 2
    assert "have 1 network(s) with --seeds 1; an ensemble needs two or more" in \
        capsys.readouterr().err
    assert main([*compared, "--ensemble", "raist,range"]) == 2
    assert "--ensemble: expected NAME=ROW,ROW" in capsys.readouterr().err
    assert main([*compared, "--compare", "raist", "nope"]) == 2
    assert capsys.readouterr().err.rstrip().endswith("its rows: range raist raist-paper")
    assert main([*compared, "--no-paper-row", "--compare", "raist", "raist-paper"]) == 2
    assert capsys.readouterr().err.rstrip().endswith(
        "no row 'raist-paper' in this table; its rows: range raist")


def test_an_addition_is_raists_recipe_with_its_flags_after_it():
    cfg = BenchmarkConfig(methods=("raist",), ablations=(),
                          additions=(("raist-mirror", ("--mirror", "0.5")),))
    rows, notes = plan_rows(cfg)
    raist, addition = (plan_runs([row], 1)[0] for row in (rows[0], rows[-1]))
    assert rows[-1].name == "raist-mirror" and rows[-1].method == "raist"
    assert train_flags(cfg, addition) == [*train_flags(cfg, raist), "--mirror", "0.5"]
    assert any("raist-mirror" in note for note in notes)
    with pytest.raises(ValueError, match="addition 'raist'"):
        plan_rows(dataclasses.replace(cfg, additions=(("raist", ("--mirror", "1")),)))


def test_add_flag_parses_name_and_flags():
    from raist.cli.bench import _addition
    from raist.cli.errors import CommandError

    assert _addition("raist-mirror=--mirror 0.5 --late-entry 0") == (
        "raist-mirror", ("--mirror", "0.5", "--late-entry", "0"))
    with pytest.raises(CommandError, match="NAME=FLAGS"):
        _addition("raist-mirror")
    with pytest.raises(CommandError, match="No closing quotation"):
        _addition("raist-mirror=--mirror '0.5")  # an unbalanced quote: one line, no traceback


def test_an_ensemble_row_follows_its_row_and_averages_its_seeds():
    from raist.bench.aggregate import ensemble_runs
    from raist.risk.predictions import RiskPrediction

    clips = {"val": two_agent_set(per_cause=2, no_agent=(None,)),
             "test": two_agent_set(per_cause=3, no_agent=("sign",))}
    rows = [Row("raist", "raist", "RAIST (ours)"), Row("range", "range", "Range", seeded=False),
            Row("li2020", "li2020", "Li et al. (2020)")]
    runs = plan_runs(rows, 2)

    def scored(split: str, method: str, p_stop: float, s1: float, s2: float):
        return [RiskPrediction(clip_id=c.clip_id, method=method, fired=True, p_stop=p_stop,
                               scores={1: s1, 2: s2}, risk_id=1 if s1 >= s2 else 2)
                for c in clips[split]]

    preds = {split: {"raist/s1": scored(split, "raist/s1", 0.8, 0.9, 0.2),
                     "raist/s2": scored(split, "raist/s2", 0.4, 0.1, 0.6),
                     "range": scored(split, "range", 1.0, 0.5, 0.5),
                     "li2020/s1": scored(split, "li2020/s1", 0.5, 0.5, 0.5)}
             for split in clips}  # li2020/s2 was not identified: no ensemble for li2020
    out_rows, out_runs, out = ensemble_runs(rows, runs, clips, preds)
    assert [r.name for r in out_rows] == ["raist", "raist-ens", "range", "li2020"]
    ens = out_rows[1]
    assert ens.ensemble_of == ("raist",) and not ens.seeded and ens.method == "raist"
    assert ens.title == "RAIST (ours), ensemble of 2 seeds"
    assert out_runs[-1].name == "raist-ens" and len(out_runs) == len(runs) + 1
    for split in clips:
        mean = out[split]["raist-ens"]
        assert len(mean) == len(clips[split]) and {p.method for p in mean} == {"raist-ens"}
        assert all(p.p_stop == pytest.approx(0.6) and p.risk_id == 1 for p in mean)
        assert mean[0].scores == pytest.approx({1: 0.5, 2: 0.4})
    assert "raist-ens" not in preds["val"]  # the arguments are left as they were

    preds["test"]["raist/s2"] = preds["test"]["raist/s2"][1:]
    with pytest.raises(ValueError,
                       match="raist-ens: run raist/s2 has no test prediction for 1 clip"):
        ensemble_runs(rows, runs, clips, preds)


def test_an_ensemble_across_rows_averages_every_seed_of_each_row():
    from raist.bench.aggregate import ensemble_runs
    from raist.risk.predictions import RiskPrediction

    clips = {"val": two_agent_set(per_cause=2, no_agent=(None,)),
             "test": two_agent_set(per_cause=2, no_agent=("sign",))}
    rows = [Row("raist", "raist", "RAIST (ours)"), Row("raist-lw", "raist", "RAIST, listwise"),
            Row("range", "range", "Range", seeded=False)]
    runs = plan_runs(rows, 2)

    def scored(split: str, method: str, p_stop: float, s1: float):
        return [RiskPrediction(clip_id=c.clip_id, method=method, fired=True, p_stop=p_stop,
                               scores={1: s1, 2: 0.5}, risk_id=1 if s1 >= 0.5 else 2)
                for c in clips[split]]

    values = {"raist/s1": (0.9, 0.9), "raist/s2": (0.5, 0.1), "raist-lw/s1": (0.3, 0.2),
              "raist-lw/s2": (0.7, 0.4), "range": (1.0, 1.0)}
    preds = {split: {name: scored(split, name, *v) for name, v in values.items()}
             for split in clips}
    out_rows, out_runs, out = ensemble_runs(rows, runs, clips, preds, per_row=False,
                                            joint=(("raist-all", ("raist", "raist-lw")),))
    assert [r.name for r in out_rows] == ["raist", "raist-lw", "range", "raist-all"]
    joint = out_rows[-1]
    assert joint.ensemble_of == ("raist", "raist-lw") and not joint.seeded
    assert joint.title == "ensemble of 4 networks (raist, raist-lw)"
    assert out_runs[-1].name == "raist-all"
    for split in clips:
        mean = out[split]["raist-all"]
        assert all(p.p_stop == pytest.approx(0.6) and p.risk_id == 2 for p in mean)
        assert mean[0].scores == pytest.approx({1: 0.4, 2: 0.5})
    with pytest.raises(ValueError, match="its rows must be network rows of one method"):
        ensemble_runs(rows, runs, clips, preds, joint=(("mixed", ("raist", "range")),))
    with pytest.raises(ValueError, match="no row 'nope'"):
        ensemble_runs(rows, runs, clips, preds, joint=(("x", ("raist", "nope")),))


def test_the_feature_stage_takes_the_cores_of_the_parallel_trainings() -> None:
    import torch

    from raist.bench.run import feature_threads

    before = torch.get_num_threads()
    try:
        torch.set_num_threads(1)  # as under OMP_NUM_THREADS=1
        with feature_threads(2) as threads:
            assert threads == 2 and torch.get_num_threads() == 2
        assert torch.get_num_threads() == 1  # restored for what follows
        with feature_threads(1) as threads:
            assert threads == 1 and torch.get_num_threads() == 1
        torch.set_num_threads(3)
        with feature_threads(2) as threads:  # never fewer than it had
            assert threads == 3
    finally:
        torch.set_num_threads(before)
