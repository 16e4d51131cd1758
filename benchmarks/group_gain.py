"""What a group rule would add to the third stage: the clips it would make name an agent.

The third stage names nobody on a fired clip whose best single removal raises P(Go) by less
than epsilon. A group rule would name, there, the member (best single score) of the best
tried group (``RiskPrediction.groups``) whose joint removal raises P(Go) by epsilon or more.
This script counts, at given thresholds, the clips that such a rule would make name, whether
the clip has a risk object, and whether the member named is one:

    python benchmarks/group_gain.py --data runs/demo/data --predictions val.jsonl \
        --delta 0.35 --epsilon 0.15 --tau 0.2
"""

from __future__ import annotations

import argparse
import json
import sys

from raist.data.store import ClipStore
from raist.metrics.evaluate import gt_risk_ids
from raist.risk.predictions import read_predictions


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", required=True, help="the dataset of the predictions")
    parser.add_argument("--predictions", required=True,
                        help="predictions made at delta = 0, with their groups")
    parser.add_argument("--method", default="raist", help="the method to read (default: raist)")
    parser.add_argument("--delta", type=float, required=True)
    parser.add_argument("--epsilon", type=float, required=True)
    parser.add_argument("--tau", type=float, default=0.0)
    args = parser.parse_args(argv)
    store = ClipStore(args.data)
    preds = [p for p in read_predictions(args.predictions) if p.method == args.method]
    counts = {"clips": len(preds), "named by the group rule": 0, "of them with a risk object": 0,
              "member named is a risk object": 0, "of them without one (false alarms)": 0}
    for p in preds:
        if p.p_stop is None or p.p_stop < args.delta or not p.scores or not p.groups:
            continue
        if p.p_agent_cause is not None and p.p_agent_cause < args.tau:
            continue
        go = 1.0 - p.p_stop
        best = max(p.groups, key=lambda g: g.score)
        if max(p.scores.values()) - go >= args.epsilon or best.score - go < args.epsilon:
            continue
        counts["named by the group rule"] += 1
        truth = set(gt_risk_ids(store.load(p.clip_id, images=False)))
        member = max(best.track_ids, key=lambda t: p.scores.get(t, float("-inf")))
        if truth:
            counts["of them with a risk object"] += 1
            counts["member named is a risk object"] += member in truth
        else:
            counts["of them without one (false alarms)"] += 1
    print(json.dumps(counts, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
