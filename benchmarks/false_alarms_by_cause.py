"""False alarms by what stopped the ego: a benchmark's operating points on the no-agent clips.

A false alarm is a clip whose label blames no agent (the ego goes, or it stops at a sign or a
red light) where a method names one. This script splits that rate by the clip's cause, for
each run of a ``raist benchmark`` output at the thresholds the run chose on validation (its
``results.json`` ``thresholds``: the removal head's blend w, delta, epsilon and tau), on one
split. The share of each cause among the no-agent clips is printed beside it: a split with
more red lights than validation has more false alarms at the same per-cause rates.

    python benchmarks/false_alarms_by_cause.py --bench runs/benchmark --data data/standard \
        --split test --runs raist/s1 raist/s2 raist/s3
"""

from __future__ import annotations

import argparse
import sys
from collections import defaultdict
from pathlib import Path

from common import run_predictions
from raist.data.store import ClipStore
from raist.metrics.bootstrap import NO_AGENT
from raist.metrics.evaluate import clip_stratum


def false_alarms(bench: Path, data: Path, split: str, run: str) -> dict[str, tuple[int, int]]:
    """{cause or "go": (no-agent clips, clips where the run named an agent)} for ``run``."""
    store = ClipStore(data)
    clips = [store.load(cid, images=False) for cid in store.ids(split)]
    decided = {p.clip_id: p for p in run_predictions(bench, run, split, clips, decided=True)}
    counts: dict[str, list[int]] = defaultdict(lambda: [0, 0])
    for clip in clips:
        if clip.labels is None or clip_stratum(clip) != NO_AGENT:
            continue
        if clip.clip_id not in decided:
            raise ValueError(f"{bench}: run {run} has no prediction for clip {clip.clip_id} "
                             f"of the {split} split")
        cause = clip.labels.cause or "go"
        counts[cause][0] += 1
        counts[cause][1] += decided[clip.clip_id].risk_id is not None
    return {k: (v[0], v[1]) for k, v in sorted(counts.items())}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bench", type=Path, required=True, help="a raist benchmark --out")
    parser.add_argument("--data", type=Path, required=True, help="its dataset")
    parser.add_argument("--split", default="test")
    parser.add_argument("--runs", nargs="+", required=True, help="e.g. raist/s1 raist/s2")
    args = parser.parse_args(argv)
    print("| run | split | " + " | ".join(
        f"{c}: share / named (%)" for c in ("go", "sign", "red_light")) + " | all (%) |")
    print("|---|---|:-:|:-:|:-:|:-:|")
    for run in args.runs:
        try:
            counts = false_alarms(args.bench, args.data, args.split, run)
        except (OSError, ValueError, KeyError) as err:
            print(f"false_alarms_by_cause: {err}", file=sys.stderr)
            return 2
        total = sum(n for n, _ in counts.values())
        cells = []
        for cause in ("go", "sign", "red_light"):
            n, named = counts.get(cause, (0, 0))
            cells.append(f"{100 * n / total:.0f} / {100 * named / n:.1f}" if n else "-")
        named_all = sum(k for _, k in counts.values())
        print(f"| {run} | {args.split} | " + " | ".join(cells)
              + f" | {100 * named_all / total:.1f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
