"""Table I per network family (``raist.bench.aggregate.by_family``): exact cells by hand."""

from __future__ import annotations

import dataclasses

import numpy as np

from raist.bench.aggregate import by_family
from raist.bench.config import Row, Run
from raist.bench.report import _family_table
from raist.data.clip import Labels
from raist.metrics.evaluate import gt_boxes
from raist.risk.predictions import RiskPrediction
from tests.conftest import make_clip

#: (clip id, family, cause).
CLIPS = [("a0", "grid", "crossing_vehicle"), ("a1", "grid", "crossing_vehicle"),
         ("b0", "suburb", "crossing_vehicle"), ("b1", "suburb", "congestion"),
         ("b2", "suburb", None)]


def _clips():
    out = []
    for k, (cid, family, cause) in enumerate(CLIPS):
        clip = make_clip(cid, seed=k)
        stimulus = np.full(clip.num_frames, 0 if cause is None else 1, np.int64)
        out.append(dataclasses.replace(clip, meta={**clip.meta, "family": family}, labels=Labels(
            stimulus=stimulus, goal="cruising", cause=cause,
            risk_ids=(10,) if cause is not None else ())))
    return out


def _prediction(clip, method: str, right: bool) -> RiskPrediction:
    track = 10 if right else 11
    box = tuple(map(float, gt_boxes(clip)[0])) if right else (0.0, 0.0, 1.0, 1.0)
    return RiskPrediction(clip.clip_id, method, True, p_stop=0.9, scores={track: 0.9},
                          risk_id=track, risk_box=box)


def test_each_row_is_the_seed_mean_of_its_runs_on_each_family():
    clips = _clips()
    raist = Row("raist", "raist", "RAIST (ours)")
    other = Row("range", "range", "Range", seeded=False)
    runs = [Run(raist, 1), Run(raist, 2), Run(other, None)]
    right = {"raist/s1": {"a0", "b0", "b1"}, "raist/s2": {"a0", "a1", "b0"}, "range": set()}
    preds = [_prediction(c, name, c.clip_id in ids) for name, ids in right.items() for c in clips]
    out = by_family([raist, other], runs, clips, preds)
    assert out["families"] == ["grid", "suburb"]
    assert out["n_samples"]["grid"]["crossing_vehicle"] == 2
    assert out["n_samples"]["suburb"]["congestion"] == 1
    cells = out["rows"]["raist"]["mAcc"]
    assert cells["grid"]["crossing_vehicle"] == 75.0  # 50 and 100
    assert cells["suburb"]["crossing_vehicle"] == 100.0
    assert cells["suburb"]["congestion"] == 50.0  # 100 and 0
    assert cells["grid"]["congestion"] is None  # no sample
    assert out["rows"]["range"]["mAcc"]["grid"]["crossing_vehicle"] == 0.0
    table = _family_table(out)
    assert "| grid | RAIST (ours) | 75.0 | – | – | – |" in table
    assert "|  | Range | 0.0 | – | – | 0.0 |" in table
    assert "|  | *n samples* | 1 | 0 | 0 | 1 |" in table  # suburb's


def test_one_family_gives_no_table():
    clips = [dataclasses.replace(c, meta={**c.meta, "family": "grid"}) for c in _clips()]
    row = Row("range", "range", "Range", seeded=False)
    assert by_family([row], [Run(row, None)], clips, []) == {}
