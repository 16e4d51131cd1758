import urllib.error

import numpy as np
import pytest
import torch

from raist.features import (
    ContextEncoder,
    WeightsUnavailableError,
    agent_masks,
    inpaint_clip,
    opencv_inpainter,
)
from tests.features.helpers import BACKGROUND, plain_frames, random_clip, video_clip


def _scene_with_agent(T: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """Smooth background (horizontal gradient) and a red 20 x 24 agent at x 40..64, y 20..40."""
    frames = plain_frames(T)
    ramp = np.linspace(90, 130, frames.shape[2]).astype(np.uint8)
    frames[..., 0] = ramp[None, None, :]
    background = frames.copy()
    frames[:, 20:40, 40:64] = (230, 20, 20)
    boxes = np.tile(np.array([40, 20, 64, 40], np.float32), (1, T, 1))
    return frames, boxes, background


def test_agent_masks_are_the_union_of_present_boxes():
    frames = plain_frames(2)
    boxes = np.array([[[10, 10, 20, 20], [10, 10, 20, 20]], [[15, 15, 30, 25], [0, 0, 5, 5]]],
                     np.float32)
    present = np.array([[True, True], [True, False]])
    masks = agent_masks(video_clip(frames, boxes, present), dilation=0)
    expected0 = np.zeros((64, 112), bool)
    expected0[10:20, 10:20] = True
    expected0[15:25, 15:30] = True
    np.testing.assert_array_equal(masks[0] == 255, expected0)
    np.testing.assert_array_equal(masks[1] == 255, (np.arange(64)[:, None] >= 10)
                                  & (np.arange(64)[:, None] < 20)
                                  & (np.arange(112) >= 10) & (np.arange(112) < 20))
    grown = agent_masks(video_clip(frames, boxes, present), dilation=2)
    assert (grown[1] == 255).sum() == 14 * 14


def test_instance_map_takes_precedence_over_boxes():
    frames = plain_frames(1)
    instance = np.zeros((1, 64, 112), np.int32)
    yy, xx = np.mgrid[:64, :112]
    instance[0][(yy - 30) ** 2 + (xx - 50) ** 2 <= 36] = 1  # a disk of radius 6
    boxes = np.array([[[40, 20, 60, 40]]], np.float32)
    masks = agent_masks(video_clip(frames, boxes, instance=instance), dilation=0)
    np.testing.assert_array_equal(masks[0] == 255, instance[0] > 0)


def test_inpainting_removes_the_agent():
    frames, boxes, background = _scene_with_agent()
    clip = video_clip(frames, boxes)
    scenes = inpaint_clip(clip, opencv_inpainter("telea"), dilation=2)
    region = (slice(None), slice(20, 40), slice(40, 64))
    before = np.abs(frames[region].astype(float) - background[region]).max()
    after = np.abs(scenes[region].astype(float) - background[region])
    assert before > 100
    assert after.max() < 12 and after.mean() < 4
    outside = np.ones(frames.shape[:3], bool)
    outside[:, 17:43, 37:67] = False  # beyond the dilated mask pixels are untouched
    np.testing.assert_array_equal(scenes[outside], frames[outside])
    ns = inpaint_clip(clip, opencv_inpainter("ns"), dilation=2)
    assert np.abs(ns[region].astype(float) - background[region]).max() < 12


def test_custom_inpainter_is_called_with_each_frame_and_mask():
    frames, boxes, background = _scene_with_agent(T=3)
    seen = []

    def paint_background(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
        seen.append(int((mask == 255).sum()))
        out = rgb.copy()
        out[mask == 255] = BACKGROUND
        return out

    enc = ContextEncoder(out_dim=16, inpainter=paint_background, mask_dilation=0)
    scenes = enc.static_scenes(video_clip(frames, boxes))
    assert seen == [20 * 24] * 3
    assert (scenes[:, 20:40, 40:64] == np.array(BACKGROUND, np.uint8)).all()
    with pytest.raises(ValueError, match="inpainter returned"):
        inpaint_clip(video_clip(frames, boxes), lambda rgb, m: rgb[:10], dilation=0)


def test_context_shape_scale_and_determinism():
    clip = random_clip(T=5)
    enc = ContextEncoder(out_dim=128, seed=3)
    c = enc.encode(clip)
    assert c.shape == (5, 128) and c.dtype == np.float32 and np.isfinite(c).all()
    np.testing.assert_allclose(np.sqrt((c**2).mean(axis=1)), 1.0, rtol=1e-5)
    np.testing.assert_array_equal(c, ContextEncoder(out_dim=128, seed=3).encode(clip))
    assert ContextEncoder().encode(clip).shape == (5, 512)
    # the context ignores the agents: the same background with and without an agent agree
    frames, boxes, background = _scene_with_agent(T=2)
    enc_paint = ContextEncoder(out_dim=32, inpainter=lambda rgb, m: np.where(m[..., None] > 0,
                               background[0], rgb).astype(np.uint8))
    with_agent = enc_paint.encode(video_clip(frames, boxes))
    empty = enc_paint.encode(video_clip(background, boxes))
    np.testing.assert_allclose(with_agent, empty, rtol=1e-5, atol=1e-5)
    raw = ContextEncoder(out_dim=32, inpaint=False).encode(video_clip(frames, boxes))
    assert not np.allclose(raw, empty, atol=1e-3)


def test_context_encoder_is_frozen():
    enc = ContextEncoder(out_dim=8).train()
    assert not enc.training and not any(p.requires_grad for p in enc.parameters())
    with pytest.raises(ValueError, match=r"images: expected normalised float \(M, 3, H, W\)"):
        enc(torch.zeros(2, 64, 64, 3))


def test_context_weights_errors_name_the_path(tmp_path, monkeypatch):
    missing = tmp_path / "resnet18.pth"
    with pytest.raises(WeightsUnavailableError, match=str(missing)) as err:
        ContextEncoder(weights=missing)
    assert "--context-weights" in str(err.value)

    def offline(*args, **kwargs):
        raise urllib.error.URLError("no network")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", offline)
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
    with pytest.raises(WeightsUnavailableError, match="resnet18-f37072fd.pth"):
        ContextEncoder(weights="imagenet")


def test_context_loads_a_local_resnet18(tmp_path):
    from torchvision.models import resnet18

    net = resnet18(weights=None)
    path = tmp_path / "r18.pth"
    torch.save(net.state_dict(), path)
    enc = ContextEncoder(weights=path)
    torch.testing.assert_close(enc.encoder.conv1.weight, net.conv1.weight)
    assert enc.weights_id.startswith("file-")


def test_context_at_half_scale():
    frames, boxes, background = _scene_with_agent(T=2)
    enc = ContextEncoder(out_dim=16, scale=0.5)
    clip = video_clip(frames, boxes)
    scenes = enc.static_scenes(clip)
    assert scenes.shape == (2, 32, 56, 3)
    half_bg = background[:, ::2, ::2].astype(float)
    assert np.abs(scenes[:, 10:20, 20:32] - half_bg[:, 10:20, 20:32]).max() < 12
    assert enc.encode(clip).shape == (2, 16)
    assert enc.inpaint_id != ContextEncoder(out_dim=16).inpaint_id
    with pytest.raises(ValueError, match="context scale"):
        ContextEncoder(scale=0.0)


def test_context_weights_of_another_network_name_the_file(tmp_path):
    path = tmp_path / "small.pth"
    torch.save({"trunk.0.0.weight": torch.zeros(16, 3, 3, 3, 3)}, path)
    with pytest.raises(WeightsUnavailableError, match=rf"weights file {path}\b.*expected"):
        ContextEncoder(weights=path)


def test_the_resnet_context_a_few_images_per_forward_equals_the_whole_batch():
    from raist.features.backbones import CHUNK_BYTES, forward_in_chunks, images_per_forward

    enc = ContextEncoder(out_dim=16, weights=None, inpaint=False)
    frames = np.random.default_rng(0).integers(0, 255, (7, 40, 72, 3), dtype=np.uint8)
    x = torch.zeros(7, 3, 40, 72)
    assert images_per_forward(x, 64, 3 * 64 * 20 * 36 * 4) == 3
    assert images_per_forward(x, 64, None) == 7 and images_per_forward(x, 64, 1) == 1
    calls: list[int] = []
    assert forward_in_chunks(lambda b: (calls.append(len(b)), b)[1], x, 3).shape == x.shape
    assert calls == [3, 3, 1]
    enc.chunk_bytes = 2 * 64 * 20 * 36 * 4
    chunked = enc.encode_frames(frames)
    enc.chunk_bytes = None
    whole = enc.encode_frames(frames)
    np.testing.assert_allclose(chunked, whole, rtol=1e-5, atol=1e-5)
    assert ContextEncoder(weights=None).chunk_bytes == CHUNK_BYTES
