from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from raist.perception.config import DepthConfig
from raist.perception.depth import (
    DepthSource,
    GivenDepth,
    TransformersDepth,
    relative_from_inverse,
    tiny_dpt,
)
from raist.perception.errors import WeightsNotFoundError
from raist.perception.lift import back_project, box_centres, box_depth, lift_tracks, project
from tests.perception.synth import three_agents


def test_back_projection_inverts_projection() -> None:
    K = np.array([[200.0, 0, 170], [0, 190, 95], [0, 0, 1]])
    pts = np.random.default_rng(0).uniform([-5, -2, 1], [5, 2, 60], (50, 3))
    np.testing.assert_allclose(back_project(project(pts, K), pts[:, 2], K), pts, atol=1e-9)
    # the principal point at depth 7 lies on the optical axis
    np.testing.assert_allclose(back_project(np.array([170.0, 95]), np.array(7.0), K), [0, 0, 7])


def test_box_depth_is_robust_median() -> None:
    depth = np.full((20, 20), 50.0)
    depth[4:16, 4:16] = 10.0
    depth[9, 9] = 1000.0  # a spike at the centre
    depth[10, 10] = np.nan
    out = box_depth(depth, np.array([[4, 4, 16, 16], [0, 0, 2, 2], [100, 100, 120, 120]]), 0.5)
    assert out[0] == 10.0 and out[1] == 50.0
    assert out[2] == 50.0  # outside the image: clamped to the border pixel
    assert np.isnan(box_depth(np.zeros((5, 5)), np.array([[0, 0, 5, 5]]))[0])
    with pytest.raises(ValueError, match="window"):
        box_depth(depth, np.zeros((1, 4)), 0.0)


def test_lifting_with_true_depth_reproduces_3d_positions() -> None:
    scene = three_agents()  # agents never overlap in the image
    F = scene.num_frames
    boxes = np.stack([scene.boxes(f) for f in range(F)], axis=1)  # [N, F, 4]
    depth = np.stack([scene.render(f)[1] for f in range(F)])
    present = np.ones(boxes.shape[:2], bool)
    present[1, 3] = False
    pos, valid = lift_tracks(boxes, present, depth, scene.K, window=0.5)
    assert (valid == present).all()
    np.testing.assert_allclose(pos[present], scene.centres[present], atol=1e-4)
    assert (pos[1, 3] == 0).all()
    np.testing.assert_allclose(box_centres(boxes[:, 0]), project(scene.centres[:, 0], scene.K),
                               atol=1e-9)


def test_relative_from_inverse() -> None:
    q = np.array([[[4.0, 2.0], [1.0, 0.0]]])
    np.testing.assert_allclose(relative_from_inverse(q, cap=10.0), [[[1, 2], [4, 10]]])
    np.testing.assert_allclose(relative_from_inverse(np.zeros((1, 2, 2)), cap=10.0), 10.0)


def test_a_non_finite_prediction_is_unknown_not_the_whole_map() -> None:
    # one NaN pixel made every pixel of its map the cap (all agents far, silently); one +inf
    # made the whole map NaN (no agent of the frame lifted)
    for bad in (np.nan, np.inf):
        q = np.array([[[4.0, 2.0], [1.0, bad]], [[4.0, 2.0], [1.0, 0.0]]])
        out = relative_from_inverse(q, cap=10.0)
        np.testing.assert_allclose(out[0], [[1, 2], [4, np.nan]])
        np.testing.assert_allclose(out[1], [[1, 2], [4, 10]])
    assert np.isnan(relative_from_inverse(np.full((1, 2, 2), np.nan))).all()


def test_given_depth() -> None:
    d = GivenDepth(np.ones((3, 4, 5), np.float32))
    assert isinstance(d, DepthSource) and d.units == "m"
    assert d.estimate(np.zeros((2, 4, 5, 3), np.uint8)).shape == (2, 4, 5)
    with pytest.raises(ValueError, match="one H x W map per frame"):
        d.estimate(np.zeros((4, 4, 5, 3), np.uint8))


def test_tiny_dpt_plumbing_and_save_load(tmp_path: Path) -> None:
    cfg = DepthConfig(input_height=64, input_width=64, batch_size=2)
    est = TransformersDepth(tiny_dpt(), cfg)
    assert isinstance(est, DepthSource) and est.units == "relative"
    frames = np.random.default_rng(0).integers(0, 255, (3, 30, 50, 3), dtype=np.uint8)
    raw = est.predict(frames)
    rel = est.estimate(frames)
    assert raw.shape == rel.shape == (3, 30, 50) and rel.dtype == np.float32
    assert np.isfinite(rel).all() and rel.min() >= 1.0 and rel.max() <= cfg.max_relative_depth
    est.model.save_pretrained(tmp_path / "dpt")
    again = TransformersDepth.from_pretrained(tmp_path / "dpt", cfg, progress=False)
    np.testing.assert_allclose(again.predict(frames), raw, rtol=1e-5, atol=1e-5)
    metric = TransformersDepth(est.model, DepthConfig(input_height=64, input_width=64,
                                                      output="metric"))
    assert metric.units == "m" and (metric.estimate(frames[:1]) > 0).all()


def test_missing_depth_weights(tmp_path: Path) -> None:
    with pytest.raises(WeightsNotFoundError, match="no config.json"):
        TransformersDepth.from_pretrained(tmp_path / "none")
    tiny_dpt().save_pretrained(tmp_path / "corrupt")
    for f in (tmp_path / "corrupt").glob("*.safetensors"):
        f.write_bytes(b"garbage")
    with pytest.raises(WeightsNotFoundError, match="cannot load depth model"):
        TransformersDepth.from_pretrained(tmp_path / "corrupt")
    (tmp_path / "broken").mkdir()
    (tmp_path / "broken" / "config.json").write_text('{"model_type": "dpt"}')
    with pytest.raises(WeightsNotFoundError, match="cannot load depth model"):
        TransformersDepth.from_pretrained(tmp_path / "broken")


@pytest.mark.parametrize("text", ["{not json", "[0.5, 0.5]", '{"image_mean": [0.5]}',
                                  '{"image_mean": "abc"}', '{"image_std": [0.5, 0, 0.5]}'])
def test_bad_preprocessor_config_names_the_file(tmp_path: Path, text: str) -> None:
    tiny_dpt().save_pretrained(tmp_path / "dpt")
    (tmp_path / "dpt" / "preprocessor_config.json").write_text(text)
    with pytest.raises(WeightsNotFoundError, match=r"preprocessor_config\.json"):
        TransformersDepth.from_pretrained(tmp_path / "dpt", progress=False)


def test_preprocessor_config_with_one_mean_for_every_channel(tmp_path: Path) -> None:
    tiny_dpt().save_pretrained(tmp_path / "dpt")
    (tmp_path / "dpt" / "preprocessor_config.json").write_text(
        '{"image_mean": 0.25, "image_std": [0.2, 0.3, 0.4]}')
    est = TransformersDepth.from_pretrained(tmp_path / "dpt", progress=False)
    assert est.mean.flatten().tolist() == [0.25] * 3
    np.testing.assert_allclose(est.std.flatten().numpy(), [0.2, 0.3, 0.4])
