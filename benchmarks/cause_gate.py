"""The cause gate on and off, on the same networks: thresholds chosen on val, test read once.

For each RAIST run of a finished ``raist benchmark`` folder, chooses (delta, epsilon) on the
validation predictions without the gate (tau = 0) and (delta, epsilon, tau) with it, applies
each to the run's test predictions and prints F1, false alarms and mAcc per cause:

    .venv/bin/python benchmarks/cause_gate.py --data data/standard --bench runs/benchmark \
        --runs raist-s1 raist-s2 raist-s3
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence


def main(argv: Sequence[str] | None = None) -> int:
    """Print one line per run and rule."""
    from raist.data.store import ClipStore
    from raist.metrics.evaluate import evaluate_predictions
    from raist.risk.predictions import read_predictions
    from raist.risk.threshold import TAU_GRID, choose_thresholds, with_threshold

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="the benchmark's dataset")
    p.add_argument("--bench", required=True, help="the raist benchmark folder")
    p.add_argument("--runs", nargs="+", default=["raist-s1", "raist-s2", "raist-s3"])
    args = p.parse_args(argv)
    store = ClipStore(args.data)
    val = [store.load(i, images=False) for i in store.ids("val")]
    test = [store.load(i, images=False) for i in store.ids("test")]
    print("| run | rule | delta / epsilon / tau | F1 (%) | false alarm (%) | mAcc per cause |")
    print("|---|---|---|:-:|:-:|---|")
    for run in args.runs:
        on_val = read_predictions(f"{args.bench}/predictions/{run}.val.jsonl")
        on_test = read_predictions(f"{args.bench}/predictions/{run}.test.jsonl")
        for rule, taus in (("no gate", (0.0,)), ("cause gate", TAU_GRID)):
            c = choose_thresholds(val, on_val, taus=taus)
            preds = with_threshold(on_test, c.delta, c.epsilon, c.tau)
            m = next(iter(evaluate_predictions(test, preds, resamples=0)["methods"].values()))
            macc = " / ".join(f"{v:.1f}" for v in m["mAcc"].values())
            print(f"| {run} | {rule} | {c.delta:.2f} / {c.epsilon:.2f} / {c.tau:.2f} | "
                  f"{m['f1']:.1f} | {m['false_alarm']:.1f} | {macc} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
