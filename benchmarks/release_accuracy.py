"""How well a queue release names who drives on without whom, on labelled pairs of a dataset.

The pairs are the (removed track, queued track) pairs of ``raist.risk.release`` whose label the
simulator's branch records give (the queued track drove at least ``--release`` metres farther
without the removed one). For each release model given, and for the hand-built rule of
``raist identify --queue-release`` (release every queued track nearer to the ego than the removed
one), this prints the pairs, the released share, and precision and recall of the release; for a
model also its ROC AUC. The dataset must have been simulated with the records.

    python benchmarks/release_accuracy.py --data data/varied-rec --split val \\
        --model runs/release/release-std.npz runs/release/release-both.npz
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from raist.data.store import ClipStore
from raist.risk.release import (
    ReleaseConfig,
    labelled_pairs,
    load_release_model,
    roc_auc,
    rule_releases,
)


def _row(name: str, released: np.ndarray, y: np.ndarray, auc: float | None) -> str:
    precision = f"{100 * y[released].mean():.1f}" if released.any() else "-"
    recall = f"{100 * released[y == 1].mean():.1f}" if (y == 1).any() else "-"
    return (f"| {name} | {100 * released.mean():.1f} | {precision} | {recall} | "
            f"{'-' if auc is None else f'{auc:.3f}'} |")


def main(argv: Sequence[str] | None = None) -> int:
    """Print the table (module docstring)."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--split", nargs="+", default=["val"])
    p.add_argument("--model", type=Path, nargs="*", default=[], help="release model files")
    p.add_argument("--release", type=float, default=ReleaseConfig.release,
                   help="released: at least this much farther without the removed track [m]")
    args = p.parse_args(argv)
    try:
        store = ClipStore(args.data)
        clips = [store.load(i, images=False) for s in args.split for i in store.ids(s)]
        models = {m.name: load_release_model(m) for m in args.model}
    except (OSError, ValueError, KeyError) as err:
        print(f"release_accuracy: {err}", file=sys.stderr)
        return 2
    X, y = labelled_pairs(clips, release=args.release)
    if not y.size:
        print(f"release_accuracy: no labelled pair in {args.data} {' '.join(args.split)}; "
              "simulate it again with this version of raist", file=sys.stderr)
        return 2
    print(f"{y.size} labelled pairs of {len(clips)} clips ({args.data} "
          f"{' + '.join(args.split)}), {100 * y.mean():.1f} % released\n")
    print("| release | releases (% of pairs) | precision | recall | ROC AUC |")
    print("|---|:-:|:-:|:-:|:-:|")
    print(_row("rule: every queued track nearer than the removed one", rule_releases(X), y,
               None))
    for name, model in models.items():
        prob = model.trees.predict_proba(X)
        print(_row(f"{name} (P >= {model.threshold:g})", prob >= model.threshold, y,
                   roc_auc(prob, y)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
