"""``raist demo --quick``: simulate, train, identify and evaluate end to end, in about a minute."""

from __future__ import annotations

import dataclasses
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from raist.cli import main
from raist.data.store import ClipStore
from raist.data.vocab import AGENT_CAUSES
from raist.risk.predictions import read_predictions

#: Third-party lines the demo must not print at its default verbosity.
NOISE = re.compile(r"💡|litlogger|GPU available|TPU available|LeafSpec")


def _raist(*args: str) -> str:
    """Run ``raist ARGS`` as a user would, in its own process; stdout and stderr together."""
    src = str(Path(__file__).resolve().parents[1] / "src")
    env = {**os.environ, "PYTHONPATH": src + os.pathsep + os.environ.get("PYTHONPATH", "")}
    env.pop("PYTHONWARNINGS", None)
    done = subprocess.run(
        [sys.executable, "-c", "import sys; from raist.cli import main; sys.exit(main())", *args],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, timeout=600)
    assert done.returncode == 0, done.stdout[-3000:]
    return done.stdout


def test_demo_quick_writes_every_report(tmp_path: Path) -> None:
    out = tmp_path / "demo"
    # the quick network
    variant = "raist-posfeat-cf-motion-class-cues-head-rel-int-last-o2-late0.3-pool8-swa0"
    run = f"run-{variant}"
    printed = _raist("demo", "--quick", "--out", str(out))
    lines = printed.replace("\r", "\n").splitlines()
    assert "| Method |" in printed and "| Range |" in printed
    assert [line for line in lines if NOISE.search(line)] == []
    for stage in ("simulate", "features", "train", "identify", "evaluate", "pictures"):
        # a bar with elapsed<remaining and a rate (e.g. "[00:03<00:00, 4.64clip/s]")
        bar = rf"{stage}: +100%\|.*\| [\d.]+/[\d.]+ \[[\d:]+<[\d:]+, +[\d.]+(\w+/s|s/\w+)"
        assert any(re.match(bar, line) for line in lines), stage
    assert any(line.startswith("seed 1 epoch 1/1  train loss ") for line in lines)
    for name in ("results.md", "results.json", "loss_curves.png", "macc_per_cause.png",
                 "macc_vs_distance.png",
                 "macc_vs_agents.png", "predictions.jsonl", f"{run}/best.pt",
                 "data/manifest.jsonl"):
        assert (out / name).is_file(), name
    assert not (out / "macc_vs_iou.png").exists()  # flat on simulated boxes
    assert len(list((out / "examples").glob("*.png"))) == 1
    results = json.loads((out / "results.json").read_text())
    assert set(results["methods"]) == {"raist", "raist@f1", "random", "range"}
    assert set(results["n_samples"]) == set(AGENT_CAUSES)
    for method in results["methods"].values():
        assert set(method["mAcc"]) == set(AGENT_CAUSES)
        assert "f1" in method and "false_alarm" in method
    methods = {p.method for p in read_predictions(out / "predictions.jsonl")}
    assert methods == {"raist", "raist@f1", "random", "range"}
    assert "raist demo --quick" in (out / "results.md").read_text()
    # the "delta for F1" row's operating point is raist benchmark's: a cap on validation alarms
    assert "best validation F1 with at most 15 % validation false alarms" in printed
    assert "with at most 15 % validation false alarms" in (out / "results.md").read_text()
    # ... chosen on validation pooled with clips of a family that neither training nor test draw
    assert "pooled with 4 clips of the `town` family" in (out / "results.md").read_text()
    assert "4 of the town family for the choices" in printed
    towns = {r["family"] for r in ClipStore(out / "val_family").entries()}
    assert towns == {"town"} and len(ClipStore(out / "val_family").entries()) == 4
    assert set(results["comparisons"]) == {"range", "random"}
    assert "RAIST (ours)" in printed and "paired 95 % bootstrap intervals" in printed
    assert "paired 95 % bootstrap intervals" in (out / "results.md").read_text()
    # a rerun resumes: the simulated clips are reused and training continues from last.ckpt;
    # --verbose lets Lightning's banners through (so the check above can see them)
    manifest = (out / "data" / "manifest.jsonl").read_text()
    loud = _raist("demo", "--quick", "--verbose", "--out", str(out))
    assert "GPU available" in loud and "litlogger" in loud
    assert (out / "data" / "manifest.jsonl").read_text() == manifest
    assert json.loads((out / run / "train.json").read_text())["epochs_run"] == 1
    # an ensemble of two reuses that network and trains a second one with the next seed
    assert main(["demo", "--quick", "--ensemble", "2", "--out", str(out)]) == 0
    second = variant.replace("-swa0", "-s2-swa0")  # the second network: training seed 2
    assert (out / f"run-{second}" / "best.pt").is_file()
    report = (out / f"results-{variant}-e2.md").read_text()
    assert "the mean of 2 networks with training seeds 1, 2" in report
    assert "weights averaged from epoch 0 on" in report
    assert "batches of 8 clips of about one size from pools of 8 batches" in report
    assert "raist demo --quick --ensemble 2" in report


def test_variant_names_the_training_switches():
    from raist.config import DemoConfig

    paper = DemoConfig(counterfactual_others=1, late_entry=0.0, motion_features=False,
                       category_features=False, track_cues=False, readout="mean",
                       average_from=None, ensemble=1, size_pool=0, removal_head=False)
    assert paper.variant == "raist-posfeat-cf"
    cfg = dataclasses.replace(paper, counterfactual_others=2, late_entry=0.3,
                              removal_ranking=0.5)
    assert cfg.variant == "raist-posfeat-cf-o2-late0.3-rank0.5"
    assert dataclasses.replace(paper, train_seed=2).variant == "raist-posfeat-cf-s2"
    assert dataclasses.replace(paper, ensemble=3).variant == "raist-posfeat-cf-e3"
    assert dataclasses.replace(paper, motion_frame="key").variant == "raist-posfeat-cf-keyframe"
    assert dataclasses.replace(paper, size_pool=4).variant == "raist-posfeat-cf-pool4"
    assert dataclasses.replace(paper, track_cues=True).variant == "raist-posfeat-cf-cues"
    assert dataclasses.replace(paper, removal_head=True).variant == "raist-posfeat-cf-head"
    both = dataclasses.replace(paper, removal_head=True, track_cues=True)
    assert both.variant == "raist-posfeat-cf-cues-head-rel-int"  # relations need both
    assert dataclasses.replace(both, relational_cues=False).variant == (
        "raist-posfeat-cf-cues-head-int")
    assert dataclasses.replace(both, relational_cues=False, agent_interactions=False).variant == (
        "raist-posfeat-cf-cues-head")
    assert DemoConfig().variant == (
        "raist-posfeat-cf-motion-class-cues-head-rel-int-last-o2-late0.3-pool8-swa3-e2")


def test_ensemble_members_take_consecutive_training_seeds():
    from raist.config import DemoConfig
    from raist.demo import member_configs

    base = DemoConfig(ensemble=3).variant.removesuffix("-swa3-e3")
    variants = [m.variant for m in member_configs(DemoConfig(ensemble=3))]
    assert variants == [f"{base}-swa3", f"{base}-s2-swa3", f"{base}-s3-swa3"]
    seeded = member_configs(DemoConfig(ensemble=2, train_seed=5))
    assert [m.train_seed for m in seeded] == [5, 6]
    with pytest.raises(ValueError, match="--ensemble"):
        member_configs(DemoConfig(ensemble=0))


def test_the_demo_compares_the_first_raist_row_with_each_baseline():
    from raist.config import DemoConfig
    from raist.demo import _results_markdown, compare_to_baselines, summarize_beats
    from raist.metrics.evaluate import evaluate_predictions, format_table
    from tests.metrics.helpers import always_right, always_wrong, two_agent_set

    clips = two_agent_set(per_cause=(10, 12, 11, 10))  # enough samples for a verdict
    preds = (always_right(clips, "raist") + always_wrong(clips, "raist@f1")
             + always_wrong(clips, "range") + always_right(clips, "random"))
    results = evaluate_predictions(clips, preds, resamples=200)
    comparisons = compare_to_baselines(clips, preds, results)
    assert [(c["a"], c["b"]) for c in comparisons.values()] == [("raist", "range"),
                                                                 ("raist", "random")]
    assert comparisons["range"]["resamples"] == 200
    results["comparisons"] = comparisons
    assert summarize_beats(results) == dict.fromkeys(AGENT_CAUSES, False)  # ties with random
    del comparisons["random"]
    assert summarize_beats(results) == dict.fromkeys(AGENT_CAUSES, True)
    sentences = ["RAIST (ours) beats Range on everything."]
    report = _results_markdown(format_table(results), DemoConfig(), "raist demo", len(clips),
                               sentences)
    table_end = report.index("| *n samples* |")
    assert report.index(sentences[0]) > table_end
    assert report.index(sentences[0]) < report.index("Made by `raist demo`")


def test_demo_backbones_read_their_offline_weights() -> None:
    from raist.config import DemoConfig
    from raist.demo import feature_config
    from raist.features.cache import FeatureExtractor, build_extractor
    from raist.features.mobilenet import MobileNetV2Backbone

    pretrained = build_extractor(feature_config(DemoConfig(backbone="mobilenetv2")), None,
                                 progress=False)
    shipped = FeatureExtractor(MobileNetV2Backbone(weights="imagenet").freeze())
    random = FeatureExtractor(MobileNetV2Backbone(weights=None).freeze())
    assert pretrained.backbone_key == shipped.backbone_key != random.backbone_key
    small = feature_config(DemoConfig())  # the default: the small CNN at its seeded init
    assert (small.backbone, small.weights) == ("small", None)


def test_the_chosen_thresholds_say_when_validation_has_no_clip_to_alarm_on() -> None:
    from raist.demo import _alarms_phrase

    assert _alarms_phrase(13.5) == "13.5 % validation false alarms"
    assert "nan" not in _alarms_phrase(float("nan"))
    assert _alarms_phrase(float("nan")).startswith("no validation clip without an agent cause")


def test_demo_refuses_an_averaging_epoch_past_its_epochs_before_simulating(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "demo"
    assert main(["demo", "--clips", "40", "--epochs", "2", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "got 3: with --epochs 2, give --average-from 0 to 1, or none" in err
    assert not out.exists()  # nothing simulated


def _no_simulation(*args: object, **kwargs: object) -> None:
    raise AssertionError("the demo simulated before it checked its settings")


@pytest.mark.parametrize(("field", "value"), [
    ("distance_threshold", -40.0),  # the gate squares it: it would act as 40
    ("distance_threshold", float("nan")),
    ("position_scale", 0.0),
    ("hidden_dim", 0),
    ("batch_size", 0),
    ("dropout", 1.0),
    ("weight_decay", -1e-4),
    ("others_near", float("nan")),
    ("removal_ranking", float("nan")),
    ("examples", -1),
    ("max_false_alarm", 150.0),
    ("backbone", "resnet"),
    ("readout", "sum"),
    ("val_family_clips", -1),
    ("val_family", "suburb"),  # the test family
    ("val_family", "arterial"),  # a training family
    ("val_family", "atlantis"),
])
def test_demo_refuses_settings_out_of_range_before_simulating(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, field: str, value: object) -> None:
    from raist import demo

    monkeypatch.setattr(demo, "generate_dataset", _no_simulation)
    cfg = dataclasses.replace(demo.QUICK, **{field: value})
    with pytest.raises(ValueError, match=rf"DemoConfig\.{field}\b.*got"):
        demo.run_demo(cfg, tmp_path / "demo")
    assert not (tmp_path / "demo").exists()


def test_demo_cli_names_the_flag_of_a_bad_distance_threshold(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from raist import demo

    monkeypatch.setattr(demo, "generate_dataset", _no_simulation)
    out = tmp_path / "demo"
    assert main(["demo", "--quick", "--distance-threshold", "-40", "--out", str(out)]) == 2
    assert "(--distance-threshold) is a distance > 0 [m], got -40.0" in capsys.readouterr().err
    assert not out.exists()


def test_demo_refuses_a_dataset_with_more_clips_than_asked(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from raist import demo
    from raist.data.store import DATASET_FORMAT_VERSION

    def earlier_run(sim: object, progress: bool = True) -> None:
        # what an earlier `raist demo --clips 3` left: simulating 2 clips adds nothing
        data = tmp_path / "demo" / "data"
        (data / "clips").mkdir(parents=True)
        (data / "dataset.json").write_text(json.dumps(
            {"format": "raist-sim", "format_version": DATASET_FORMAT_VERSION,
             "config": {"clips": 3}}))
        (data / "manifest.jsonl").write_text("".join(
            json.dumps({"clip_id": f"c{k}", "path": f"clips/c{k}.npz", "index": k}) + "\n"
            for k in range(3)))
        (data / "splits.json").write_text(json.dumps(
            {"train": ["c0"], "val": ["c1"], "test": ["c2"]}))

    monkeypatch.setattr(demo, "generate_dataset", earlier_run)
    with pytest.raises(ValueError, match=r"holds 3 simulated clips, 1 more than "
                                         r"DemoConfig\.clips \(--clips\) 2.*--clips 3"):
        demo.run_demo(dataclasses.replace(demo.QUICK, clips=2, val_family_clips=0),
                      tmp_path / "demo")


def test_demo_cli_reports_a_simulation_error_in_one_line(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    from raist import demo
    from raist.sim.generate import SimulationError

    def clashing_run(sim: object, progress: bool = True) -> None:
        raise SimulationError("dataset made with seed 1; this run asks for seed 2")

    monkeypatch.setattr(demo, "generate_dataset", clashing_run)
    assert main(["demo", "--quick", "--seed", "2", "--out", str(tmp_path / "demo")]) == 2
    err = capsys.readouterr().err
    assert "seed 1; this run asks for seed 2" in err and "Traceback" not in err


@pytest.mark.parametrize(("field", "value"), [("delta", 0.3), ("head_weight", 0.0)])
def test_demo_refuses_the_risk_settings_it_chooses_itself(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, field: str, value: float) -> None:
    from raist import demo
    from raist.config import RiskConfig

    monkeypatch.setattr(demo, "generate_dataset", _no_simulation)
    with pytest.raises(ValueError, match=rf"risk\.{field} = {value} is not used: .* on "
                                         "validation"):
        demo.run_demo(demo.QUICK, tmp_path / "demo",
                      risk=dataclasses.replace(RiskConfig(), **{field: value}))
    assert not (tmp_path / "demo").exists()
