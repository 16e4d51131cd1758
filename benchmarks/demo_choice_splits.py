"""Where the demo's operating point is chosen: validation alone, pooled with a held-out family.

A trained ``raist demo`` folder is identified on its validation split, on the clips of a
network family that neither its training nor its test split draws (simulated here, or
resumed), and on its test split. The removal head's blend and the "delta for F1" thresholds
(the best F1 with at most ``--max-false-alarm`` % false alarms) are chosen on each choice set
in turn, and the test split is read once per choice set:

    python benchmarks/demo_choice_splits.py --demo runs/demo --family-data /tmp/town \
        --family town --clips 240 --seed 101

Prints, per choice set, its clips, the blend and thresholds, the false alarms where they were
chosen, and the test table; ``--json`` writes the same figures.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path

from raist.config import DemoConfig
from raist.data.store import ClipStore
from raist.demo import feature_config
from raist.features.cache import build_extractor
from raist.features.dataset import load_with_features
from raist.io import write_json
from raist.metrics.evaluate import evaluate_predictions, format_table
from raist.risk.ensemble import identify_risk_ensemble
from raist.risk.intervention import reblend
from raist.risk.threshold import choose_head_weight, choose_thresholds, with_threshold
from raist.sim.config import SimConfig
from raist.sim.generate import generate_dataset
from raist.train.checkpoint import load_model


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--demo", required=True, help="a finished raist demo folder")
    parser.add_argument("--family-data", required=True,
                        help="folder of the held-out family's clips (simulated if missing)")
    parser.add_argument("--family", default="town", help="that family (default: town)")
    parser.add_argument("--clips", type=int, default=240, help="its clips (default: 240)")
    parser.add_argument("--seed", type=int, default=101, help="its master seed (default: 101)")
    parser.add_argument("--max-false-alarm", type=float, default=DemoConfig.max_false_alarm,
                        help="cap on the chosen thresholds' false alarms [%%] (default: the "
                             "demo's)")
    parser.add_argument("--json", help="write the figures here")
    args = parser.parse_args(argv)
    demo = Path(args.demo)
    runs = sorted(demo.glob("run-*/best.pt"))
    if not runs:
        print(f"{demo}: no run-*/best.pt; run `raist demo --out {demo}` first", file=sys.stderr)
        return 2
    generate_dataset(SimConfig(out=args.family_data, clips=args.clips, seed=args.seed,
                               families=(args.family,), workers=2), progress=True)
    features = feature_config(DemoConfig())
    store, family_store = ClipStore(demo / "data"), ClipStore(args.family_data)
    extractor = build_extractor(features, demo / "data" / "features", progress=False)
    val = load_with_features(store, store.ids("val"), extractor)
    test = load_with_features(store, store.ids("test"), extractor)
    family = load_with_features(family_store, family_store.ids(), build_extractor(
        features, Path(args.family_data) / "features", progress=False))
    models = [load_model(path)[0] for path in runs]

    def identify(clips: list) -> list:
        return identify_risk_ensemble(models, clips, delta=0.0, groups=False)

    scored = {"val": identify(val), "family": identify(family)}
    test_scored = identify(test)
    choice_sets = {"val": (val, scored["val"]),
                   f"val + {args.family}": (val + family, scored["val"] + scored["family"]),
                   args.family: (family, scored["family"])}
    figures = {}
    for name, (clips, preds) in choice_sets.items():
        weight, _ = choose_head_weight(clips, preds)
        chosen = choose_thresholds(clips, reblend(clips, preds, weight), objective="f1",
                                   max_false_alarm=args.max_false_alarm)
        method = f"raist@f1 (chosen on {name})"
        named = [dataclasses.replace(p, method=method) for p in with_threshold(
            reblend(test, test_scored, weight), chosen.delta, chosen.epsilon, chosen.tau)]
        results = evaluate_predictions(test, named)
        print(f"\n{name}: {len(clips)} clips; w = {weight:.2f}, delta = {chosen.delta:.2f}, "
              f"epsilon = {chosen.epsilon:.2f}, tau = {chosen.tau:.2f}; F1 {chosen.value:.1f} "
              f"and {chosen.false_alarm:.1f} % false alarms where chosen")
        print(format_table(results))
        figures[name] = {"clips": len(clips), "weight": weight, **chosen._asdict(),
                         "test": results["methods"][method]}
    if args.json:
        write_json(args.json, figures)
    return 0


if __name__ == "__main__":
    sys.exit(main())
