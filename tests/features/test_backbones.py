import urllib.error

import numpy as np
import pytest
import torch
import torchvision
from torchvision.models.video import s3d
from torchvision.models.video.s3d import SepInceptionBlock3D

from raist.features import (
    S3DBackbone,
    SmallVideoCNN,
    WeightsUnavailableError,
    get_backbone,
    pool_features,
    time_index,
)
from tests.features.helpers import plain_frames, random_clip, video_clip


@pytest.fixture(scope="module")
def s3d_random() -> S3DBackbone:
    return S3DBackbone(weights=None, seed=0)


def test_s3d_cut_is_mixed_3c_with_480_channels_and_claimed_strides(s3d_random):
    bb = s3d_random
    assert len(bb.trunk) == 7 and isinstance(bb.trunk[6], SepInceptionBlock3D)
    assert (bb.out_channels, bb.temporal_stride, bb.spatial_stride) == (480, 2, 8)
    with torch.no_grad():
        fmap = bb(torch.zeros(1, 3, 8, 64, 112))
        assert tuple(fmap.shape) == (1, 480, 4, 64 // 8, 112 // 8)
        odd = bb(torch.zeros(1, 3, 5, 60, 100))  # ceil(T/2), ceil(H/8), ceil(W/8)
        assert tuple(odd.shape) == (1, 480, 3, 8, 13)


def test_small_cnn_strides():
    bb = SmallVideoCNN()
    assert (bb.out_channels, bb.temporal_stride, bb.spatial_stride) == (64, 1, 8)
    with torch.no_grad():
        assert tuple(bb(torch.zeros(2, 3, 6, 64, 112)).shape) == (2, 64, 6, 8, 14)
    assert SmallVideoCNN(channels=(8, 16, 32)).out_channels == 32


def test_time_index_maps_frames_to_map_steps():
    assert time_index(4, 2).tolist() == [0, 0, 1, 1]
    assert time_index(20, 10).tolist() == [t // 2 for t in range(20)]
    assert time_index(5, 3).tolist() == [0, 0, 1, 1, 2]


def test_roi_align_on_hand_built_map():
    # map (B=1, C=2, T'=2, H'=8, W'=14) at stride 8: left half cells (< 7) hold 1, right half 3;
    # channel 1 holds the map time index + 10.
    fmap = torch.zeros(1, 2, 2, 8, 14)
    fmap[:, 0, :, :, :7] = 1.0
    fmap[:, 0, :, :, 7:] = 3.0
    fmap[:, 1, 0] = 10.0
    fmap[:, 1, 1] = 11.0
    T = 4
    left = [8.0, 8.0, 40.0, 56.0]  # cells 1..5 -> all inside the left half
    right = [64.0, 8.0, 104.0, 48.0]  # cells 8..13
    boxes = torch.tensor([[left] * T, [right] * T])[None]  # (1, 2, 4, 4)
    present = torch.ones(1, 2, T, dtype=torch.bool)
    agent, ego = pool_features(fmap, boxes, present, spatial_stride=8, output_size=7)
    assert agent.shape == (1, 2, T, 2) and ego.shape == (1, T, 2)
    torch.testing.assert_close(agent[0, 0, :, 0], torch.full((T,), 1.0))
    torch.testing.assert_close(agent[0, 1, :, 0], torch.full((T,), 3.0))
    torch.testing.assert_close(agent[0, :, :, 1], torch.tensor([[10.0, 10, 11, 11]] * 2))
    torch.testing.assert_close(ego[0, :, 0], torch.full((T,), 2.0))
    torch.testing.assert_close(ego[0, :, 1], torch.tensor([10.0, 10, 11, 11]))


def test_a_box_with_a_side_of_zero_length_reads_the_map_along_its_line():
    # the left half of the map holds 1, the right half 3 (stride 8); a vertical line box at
    # x = 20 px lies in the left half, a point box at (90, 30) in the right half
    fmap = torch.zeros(1, 1, 1, 8, 14)
    fmap[..., :7] = 1.0
    fmap[..., 7:] = 3.0
    boxes = torch.tensor([[[[20.0, 8.0, 20.0, 40.0]], [[90.0, 30.0, 90.0, 30.0]],
                           [[8.0, 8.0, 40.0, 56.0]]]])  # (1, 3, 1, 4)
    present = torch.ones(1, 3, 1, dtype=torch.bool)
    agent, _ = pool_features(fmap, boxes, present, spatial_stride=8)
    torch.testing.assert_close(agent[0, :, 0, 0], torch.tensor([1.0, 3.0, 1.0]))


def test_absent_entries_are_exactly_zero():
    fmap = torch.rand(2, 3, 4, 8, 14) + 1.0
    boxes = torch.tensor([0.0, 0.0, 50.0, 50.0]).expand(2, 3, 4, 4).clone()
    present = torch.ones(2, 3, 4, dtype=torch.bool)
    present[0, 1, 2] = False
    present[1, 2] = False
    agent, _ = pool_features(fmap, boxes, present, spatial_stride=8)
    assert (agent[~present] == 0).all()
    assert (agent[present] > 0).all()
    clip = random_clip(T=4)
    a, e = SmallVideoCNN().appearance(clip)
    assert a.shape == (2, 4, 64) and e.shape == (4, 64) and a.dtype == np.float32
    assert not a[1, 1].any() and a[0, 1].any()


def _patch_frames(T: int, x: int, y: int = 32, side: int = 24) -> np.ndarray:
    frames = plain_frames(T, H=96, W=176)  # wide margins: no zero-padding effects near the box
    frames[:, y : y + side, x : x + side] = (230, 30, 30)
    return frames


@pytest.mark.parametrize("name", ["small", "s3d"])
def test_box_feature_follows_a_translated_object(name, s3d_random):
    bb = s3d_random if name == "s3d" else SmallVideoCNN(seed=1).freeze()
    T, y, side = 4, 32, 24
    here, there = 40, 40 + 6 * 8  # translations by whole feature cells
    box_here = np.tile(np.array([here, y, here + side, y + side], np.float32), (1, T, 1))
    box_there = box_here + np.array([there - here, 0, there - here, 0], np.float32)
    a_here, _ = bb.appearance(video_clip(_patch_frames(T, here), box_here))
    b, _ = bb.appearance(video_clip(_patch_frames(T, there), np.concatenate([box_there, box_here])))
    followed = np.linalg.norm(b[0] - a_here[0])  # box on the moved patch vs box on the patch
    left_behind = np.linalg.norm(b[1] - a_here[0])  # box where the patch was: now background
    # exact up to the frame borders inside S3D's large receptive field
    assert followed < 0.05 * left_behind


def test_box_feature_follows_a_moving_object_over_time():
    bb = SmallVideoCNN(seed=1).freeze()
    T, side, y = 10, 24, 32
    frames = plain_frames(T, H=96, W=176)
    xs = [24 + 8 * t for t in range(T)]  # the red patch moves right by one cell per frame
    for t, x in enumerate(xs):
        frames[t, y : y + side, x : x + side] = (230, 30, 30)
    follow = np.array([[x, y, x + side, y + side] for x in xs], np.float32)
    fixed = np.tile(follow[:1], (T, 1))  # where the patch was at frame 0
    a, _ = bb.appearance(video_clip(frames, np.stack([follow, fixed])))
    t0, t1 = 3, 6  # 3 frames from the temporal borders (3 layers of temporal zero padding)
    moved = np.linalg.norm(a[0, t1] - a[0, t0])
    stayed = np.linalg.norm(a[1, t1] - a[1, t0])
    assert moved < 1e-3 * stayed


def test_preprocess_normalises_in_the_frames_memory_order():
    bb = SmallVideoCNN(seed=0)
    frames = torch.from_numpy(random_clip(T=3, seed=2).frames)[None]  # (1, T, H, W, 3)
    x = bb.preprocess(frames)
    assert x.is_contiguous(memory_format=torch.channels_last_3d)
    plain = (frames.permute(0, 4, 1, 2, 3).contiguous().float() / 255.0 - bb._mean) / bb._std
    assert torch.equal(x, plain)


def test_small_cnn_trains_end_to_end_and_freezes():
    bb = SmallVideoCNN(seed=0).train()
    clip = random_clip(T=4)
    x = bb.preprocess(torch.from_numpy(clip.frames)[None])
    agent, ego = bb.extract(x, torch.from_numpy(clip.tracks.boxes)[None],
                            torch.from_numpy(clip.tracks.present)[None])
    (agent.square().mean() + ego.mean()).backward()
    for name, p in bb.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name
    bb.freeze().train()
    assert bb.frozen and not bb.training
    assert not any(p.requires_grad for p in bb.parameters())
    assert not bb.extract(x, torch.from_numpy(clip.tracks.boxes)[None],
                          torch.from_numpy(clip.tracks.present)[None])[0].requires_grad


def test_s3d_loads_a_local_state_dict_and_freezes(tmp_path):
    full = s3d(weights=None)
    path = tmp_path / "s3d.pth"
    torch.save(full.state_dict(), path)
    bb = get_backbone("s3d", weights=path)
    assert bb.frozen and not bb.training and bb.weights_id.startswith("file-")
    torch.testing.assert_close(bb.trunk[6].branch0[0].weight, full.features[6].branch0[0].weight)
    # a cut state dict (of this module) loads as well
    cut = tmp_path / "cut.pth"
    torch.save(bb.state_dict(), cut)
    torch.testing.assert_close(get_backbone("s3d", weights=cut).trunk[0][0][0].weight,
                               full.features[0][0][0].weight)


def test_missing_weights_file_names_the_path(tmp_path):
    missing = tmp_path / "nowhere" / "s3d.pth"
    with pytest.raises(WeightsUnavailableError, match=str(missing)) as err:
        get_backbone("s3d", weights=missing)
    assert "--backbone-weights none for random initialisation" in str(err.value)
    assert "weights=None" not in str(err.value)  # the flag's value, as the command takes it
    bad = tmp_path / "bad.pth"
    bad.write_text("not a checkpoint")
    with pytest.raises(WeightsUnavailableError, match="cannot read weights file"):
        get_backbone("small", weights=bad)


def test_kinetics_offline_says_where_to_put_the_file(monkeypatch, tmp_path):
    def offline(*args, **kwargs):
        raise urllib.error.URLError("no network")

    monkeypatch.setattr(torch.hub, "load_state_dict_from_url", offline)
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path))
    with pytest.raises(WeightsUnavailableError) as err:
        get_backbone("s3d", weights="kinetics")
    msg = str(err.value)
    assert "s3d-d76dad2f.pth" in msg and str(tmp_path / "checkpoints") in msg
    assert "--backbone-weights PATH" in msg and "or --backbone-weights none for random" in msg


def test_bad_inputs_give_clear_errors():
    bb = SmallVideoCNN()
    with pytest.raises(ValueError, match=r"frames: expected normalised float \(B, 3, T, H, W\)"):
        bb(torch.zeros(1, 4, 64, 112, 3))
    with pytest.raises(ValueError, match=r"frames: expected uint8 \(B, T, H, W, 3\)"):
        bb.preprocess(torch.zeros(1, 3, 4, 64, 112, dtype=torch.uint8))
    floats = torch.full((1, 2, 8, 8, 3), 0.5)
    with pytest.raises(ValueError, match=r"expected uint8 .* got dtype torch.float32"):
        bb.preprocess(floats)
    assert bool((floats == 0.5).all())  # the caller's tensor is left as it was
    with pytest.raises(ValueError, match="unknown name 'i3d'"):
        get_backbone("i3d")
    with pytest.raises(ValueError, match="boxes"):
        pool_features(torch.zeros(1, 2, 2, 8, 8), torch.zeros(1, 3, 4), torch.ones(1, 3),
                      spatial_stride=8)


def test_folded_batch_norm_equals_the_plain_trunk():
    bb = SmallVideoCNN(seed=3)
    for module in bb.trunk.modules():  # batch norms with statistics, not the init's 0 and 1
        if isinstance(module, torch.nn.BatchNorm3d):
            gen = torch.Generator().manual_seed(module.num_features)
            module.running_mean.copy_(torch.randn(module.num_features, generator=gen))
            module.running_var.copy_(torch.rand(module.num_features, generator=gen) + 0.5)
            module.weight.data.copy_(torch.rand(module.num_features, generator=gen) + 0.5)
    bb.freeze()
    x = bb.preprocess(torch.from_numpy(random_clip(T=4, seed=5).frames)[None])
    with torch.no_grad():
        folded = bb(x)
        bb.fold_batch_norm = False
        plain = bb(x)
    torch.testing.assert_close(folded, plain, rtol=1e-5, atol=1e-5)
    assert bb.compute_id == "plain"
    bb.fold_batch_norm = True
    assert bb.compute_id == "bn-folded"


def test_the_cache_keeps_folded_and_plain_features_apart():
    from raist.features.cache import FeatureExtractor

    folded = FeatureExtractor(SmallVideoCNN(seed=0).freeze())
    plain = FeatureExtractor(SmallVideoCNN(seed=0, fold_batch_norm=False).freeze())
    assert folded.backbone_key != plain.backbone_key


@pytest.mark.parametrize("name", ["small", "s3d"])
def test_weights_of_another_network_name_the_file(tmp_path, name):
    # another network's file (keys outside the layout) and a file of the right layout with
    # other widths are both refused with the path and the expected layout, never a traceback
    other = tmp_path / "resnet18.pth"
    torch.save(torchvision.models.resnet18().state_dict(), other)
    wide = tmp_path / "wide.pth"
    torch.save((SmallVideoCNN(channels=(8, 16, 32)).state_dict() if name == "small"
                else {k: torch.zeros(1) for k in s3d().state_dict()}), wide)
    for path in (other, wide):
        with pytest.raises(WeightsUnavailableError, match=rf"weights file {path}\b.*expected"):
            get_backbone(name, weights=path)
