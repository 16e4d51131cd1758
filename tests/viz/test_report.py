import dataclasses

import numpy as np
import pytest
import torch

from raist.config import ModelConfig
from raist.metrics.breakdown import breakdown_results
from raist.model import RAIST
from raist.risk.intervention import identify_risk
from raist.risk.predictions import RiskPrediction
from raist.viz.interactions import draw_interactions
from raist.viz.plots import _bin_label
from raist.viz.report import choose_examples, draw_pictures
from tests.conftest import make_clip

PNG = b"\x89PNG\r\n\x1a\n"


def test_bin_labels_name_counts_and_ranges():
    assert _bin_label(1.0, 3.0, "", True) == "1-2"
    assert _bin_label(3.0, 4.0, "", True) == "3"
    assert _bin_label(0.0, 12.5, " m", False) == "0-12.5 m"


def _clips():
    causes = ["congestion", "congestion", "crossing_vehicle", None]
    clips = []
    for k, cause in enumerate(causes):
        clip = make_clip(f"c{k}", num_agents=2 + k, seed=k)
        clip.labels = dataclasses.replace(clip.labels, cause=cause,
                                          risk_ids=(10,) if cause else ())
        clips.append(clip)
    return clips


def test_examples_are_fired_clips_with_agents_of_distinct_causes():
    clips = _clips()
    preds = [RiskPrediction(c.clip_id, "raist", k != 2) for k, c in enumerate(clips)]
    chosen = choose_examples(clips, preds, 3)
    assert [c.clip_id for c in chosen] == ["c0", "c3"]  # c1 repeats a cause, c2 did not fire
    # clips whose risk object is an agent come first, the Go clip after them
    fired = [RiskPrediction(c.clip_id, "raist", True) for c in clips]
    assert [c.clip_id for c in choose_examples(clips[::-1], fired, 3)] == ["c2", "c1", "c3"]


def test_draw_pictures_writes_the_demo_files(tmp_path):
    torch.manual_seed(0)
    model = RAIST(ModelConfig(input_dim=8, hidden_dim=8, num_layers=2)).eval()
    clips = _clips()
    preds = identify_risk(model, clips, delta=0.0, groups=False)
    run = tmp_path / "run"
    run.mkdir()
    (run / "loss_curves.png").write_bytes(PNG)
    written = draw_pictures(tmp_path, run, breakdown_results(clips, preds), model, clips, preds,
                            examples=2, store=None)
    names = sorted(p.relative_to(tmp_path).as_posix() for p in written)
    assert names == ["examples/c0.png", "examples/c2.png", "loss_curves.png",
                     "macc_vs_agents.png", "macc_vs_distance.png"]
    assert all(p.read_bytes()[:8] == PNG for p in written)


def test_interactions_check_the_graph_shape(tmp_path):
    clip = make_clip("c", num_agents=2)
    with pytest.raises(ValueError, match=r"expected shape \(3, 3\)"):
        draw_interactions(clip, np.zeros((4, 4)), tmp_path / "x.png", bars=True)
    path = draw_interactions(clip, np.eye(3), tmp_path / "x.png", risk_scores={10: 0.2, 11: 0.9},
                             chosen=11, p_stop=0.7, bars=True)
    assert path.read_bytes()[:8] == PNG
