import dataclasses
import os

import numpy as np
import pytest
import torch

from raist.config import ModelConfig
from raist.metrics.breakdown import breakdown_results
from raist.model import RAIST
from raist.risk.intervention import identify_risk
from raist.risk.predictions import RiskPrediction
from raist.viz.interactions import draw_interactions, strongest_edges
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


def test_no_examples_asked_draws_none(tmp_path):
    torch.manual_seed(0)
    model = RAIST(ModelConfig(input_dim=8, hidden_dim=8, num_layers=2)).eval()
    clips = _clips()
    fired = [RiskPrediction(c.clip_id, "raist", True) for c in clips]
    assert choose_examples(clips, fired, 0) == []
    preds = identify_risk(model, clips, delta=0.0, groups=False)
    written = draw_pictures(tmp_path, tmp_path / "run", breakdown_results(clips, preds), model,
                            clips, preds, examples=0, store=None)
    assert not (tmp_path / "examples").exists()
    assert all(p.parent == tmp_path for p in written)


def test_the_loss_curves_are_replaced_not_rewritten_in_place(tmp_path):
    # a file is replaced whole (atomic_write), so that a reader, or another name of the same
    # file, never sees it half-copied
    torch.manual_seed(0)
    model = RAIST(ModelConfig(input_dim=8, hidden_dim=8, num_layers=2)).eval()
    clips = _clips()
    preds = identify_risk(model, clips, delta=0.0, groups=False)
    run = tmp_path / "run"
    run.mkdir()
    (run / "loss_curves.png").write_bytes(PNG + b"new")
    out = tmp_path / "demo"
    out.mkdir()
    (tmp_path / "kept.png").write_bytes(PNG + b"old")
    os.link(tmp_path / "kept.png", out / "loss_curves.png")  # the earlier run's file
    draw_pictures(out, run, {}, model, clips, preds, examples=0, store=None)
    assert (out / "loss_curves.png").read_bytes() == PNG + b"new"
    assert (tmp_path / "kept.png").read_bytes() == PNG + b"old"


def test_strongest_edges_are_the_k_largest_off_diagonal_ones():
    g = np.array([[0.5, 0.3, 0.2], [0.1, 0.6, 0.0], [0.45, 0.35, 0.2]])
    assert strongest_edges(g, 2) == [(2, 0, 0.45), (2, 1, 0.35)]
    assert strongest_edges(g, 0) == [] and strongest_edges(g, -1) == []
