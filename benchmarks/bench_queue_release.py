"""What queue release costs identification: ``identify_risk`` with and without it on real clips.

Queue release (``raist identify --queue-release``, ``raist.risk.intervention.queue_held``) adds
no forward rows: each removal masks the track and the queue it holds. It adds the clip's
``track_features`` (to find the queue), and a removal that masks more nodes reaches more of the
graph, so the reused stage-1 forward (``raist.model.reuse``) recomputes more. Rounds interleave
the two because the machine may be shared; only their ratio within one run is meaningful. One
torch thread. With ``--release-model`` the learnt release (``raist fit-release``) is timed as a
third variant, in the same rounds: it also scores every (track, queued track) pair of a clip
with its trees.

    .venv/bin/python benchmarks/bench_queue_release.py \\
        --ckpt runs/bench-route/raist-intent-lw-d0-s1/best.pt --data data/standard-intent \\
        --split val --clips 200 --rounds 3 [--release-model runs/release/release.npz]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import torch

from raist.data.store import ClipStore
from raist.features.dataset import default_cache_dir, load_with_features
from raist.risk.identify import feature_extractor_for, load_members
from raist.risk.intervention import QueueRelease, identify_risk, queue_held
from raist.risk.release import load_release_model


def main(argv: Sequence[str] | None = None) -> int:
    """Print ms per clip with and without queue release, and their ratio."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--ckpt", type=Path, required=True, help="a RAIST model file (RUN/best.pt)")
    p.add_argument("--data", type=Path, required=True)
    p.add_argument("--split", default="val")
    p.add_argument("--clips", type=int, default=200, help="the split's first N clips")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--release-model", type=Path, default=None,
                   help="also time the learnt release of this model (raist fit-release)")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    method, (model,), record = load_members(args.ckpt)
    if method != "raist":
        print(f"bench_queue_release: {args.ckpt} is a {method!r} model, not RAIST",
              file=sys.stderr)
        return 2
    store = ClipStore(args.data)
    extractor = feature_extractor_for(record, default_cache_dir(args.data))
    clips = load_with_features(store, store.ids(args.split)[: args.clips], extractor)
    queued = sum(any(held) for held in map(queue_held, clips))
    variants: dict[str, QueueRelease] = {"without queue release": False, "with the rule": True}
    if args.release_model is not None:
        variants["with the learnt release"] = load_release_model(args.release_model)
    times: dict[str, list[float]] = {name: [] for name in variants}
    for _ in range(args.rounds):
        for name, release in variants.items():
            start = time.perf_counter()
            identify_risk(model, clips, delta=0.0, queue_release=release)
            times[name].append(1000 * (time.perf_counter() - start) / len(clips))
    ms = {name: statistics.median(t) for name, t in times.items()}
    plain = ms["without queue release"]
    print(f"{len(clips)} clips of {args.split} ({queued} with a queue that a track holds), "
          f"median of {args.rounds} rounds, ms per clip: "
          + ", ".join(f"{v:.1f} {name} (x {v / plain:.2f})" for name, v in ms.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
