import dataclasses
import hashlib

import numpy as np
import pytest

from raist.features import (
    ContextEncoder,
    FeatureConfig,
    FeatureExtractor,
    SmallVideoCNN,
    WeightsUnavailableError,
    build_extractor,
    clip_fingerprint,
)
from tests.features.helpers import random_clip, video_clip


class Counter:
    """Counts real forward passes of a module through a forward hook."""

    def __init__(self, module):
        self.calls = 0
        module.register_forward_hook(self._hook)

    def _hook(self, module, args, output):
        self.calls += 1


def _extractor(cache_dir, seed: int = 0, context: bool = True, **kw) -> FeatureExtractor:
    bb = SmallVideoCNN(seed=seed, channels=(8, 16, 32)).freeze()
    ctx = ContextEncoder(out_dim=32, seed=seed) if context else None
    return FeatureExtractor(bb, ctx, cache_dir, progress=False, **kw)


def test_cache_hit_returns_identical_arrays_without_recomputation(tmp_path):
    ex = _extractor(tmp_path)
    calls, ctx_calls = Counter(ex.backbone), Counter(ex.context_encoder)
    clip = random_clip("clip/a", T=4)
    first = ex.features(clip)
    path = tmp_path / ex.backbone_key / f"clip_a-{hashlib.sha1(b'clip/a').hexdigest()[:8]}.npz"
    assert ex.cache_path(clip) == path and path.is_file()
    assert (calls.calls, ctx_calls.calls) == (1, 1)
    again = ex.features(clip)
    fresh = _extractor(tmp_path).features(clip)  # another extractor, same backbone: same folder
    assert (calls.calls, ctx_calls.calls, ex.computed) == (1, 1, 1)
    for other in (again, fresh):
        np.testing.assert_array_equal(other.agent, first.agent)
        np.testing.assert_array_equal(other.ego, first.ego)
        np.testing.assert_array_equal(other.context, first.context)
    assert first.agent.shape == (2, 4, 32) and first.context.shape == (4, 32)
    assert not list(path.parent.glob(".*.tmp"))  # atomic writes leave no temporary files


def test_changed_clip_invalidates(tmp_path):
    ex = _extractor(tmp_path)
    clip = random_clip("c", T=4)
    base = ex.features(clip)
    frames = clip.frames.copy()
    frames[0, 0, 0] ^= 1
    moved = clip.tracks.boxes.copy()
    moved[0, 2] += 8.0
    absent = clip.tracks.present.copy()
    absent[0, 3] = False
    changes = [
        dataclasses.replace(clip, frames=frames),
        dataclasses.replace(clip, tracks=dataclasses.replace(clip.tracks, boxes=moved)),
        dataclasses.replace(clip, tracks=dataclasses.replace(clip.tracks, present=absent)),
    ]
    for n, changed in enumerate(changes, start=2):
        assert clip_fingerprint(changed) != clip_fingerprint(clip)
        ex.features(changed)
        assert ex.computed == n
    # one entry per clip id: the last version is a hit, an earlier one is recomputed
    np.testing.assert_array_equal(ex.features(changes[2]).agent[0, 3], 0.0)
    assert ex.computed == 4
    assert not np.array_equal(ex.features(changes[1]).agent[0, 2], base.agent[0, 2])
    assert ex.computed == 5


def test_instance_map_counts_only_for_the_extractor_that_reads_it(tmp_path):
    clip = random_clip("c", T=4)
    instance = np.zeros(clip.frames.shape[:3], np.int32)
    instance[:, 10:20, 10:30] = 1
    loaded = dataclasses.replace(clip, instance=instance)  # every image field loaded
    other = instance.copy()
    other[:, 10:20, 10:30] = 2
    # without the context no instance map is read: a clip loaded with or without it is a hit
    plain = _extractor(tmp_path / "plain", context=False)
    assert plain.image_fields == ("frames",)
    first = plain.features(loaded)
    np.testing.assert_array_equal(plain.features(clip).agent, first.agent)
    plain.features(dataclasses.replace(clip, instance=other))
    assert plain.computed == 1
    # with the context the masks come from the instance map, so a changed map recomputes
    masked = _extractor(tmp_path / "masked", context=True)
    masked.features(loaded)
    masked.features(loaded)
    assert masked.computed == 1
    masked.features(dataclasses.replace(clip, instance=other))
    assert masked.computed == 2
    assert clip_fingerprint(loaded) != clip_fingerprint(clip)
    assert clip_fingerprint(loaded, instance=False) == clip_fingerprint(clip)


def test_changed_backbone_or_context_invalidates(tmp_path):
    clip = random_clip("c", T=4)
    a = _extractor(tmp_path, seed=0)
    fa = a.features(clip)
    b = _extractor(tmp_path, seed=1)
    fb = b.features(clip)
    c = _extractor(tmp_path, seed=0, context=False)
    fc = c.features(clip)
    assert (a.computed, b.computed, c.computed) == (1, 1, 1)
    assert len({a.backbone_key, b.backbone_key, c.backbone_key}) == 3
    assert not np.allclose(fa.agent, fb.agent) and fc.context is None
    # a trainable module changed in place (trained further) gets a new key in with_features
    with_ctx = _extractor(tmp_path)
    with_ctx.backbone.unfreeze()
    key = with_ctx.backbone_key
    for p in with_ctx.backbone.parameters():
        p.data.mul_(1.5)
    with_ctx.with_features([clip])
    assert with_ctx.backbone_key != key and with_ctx.computed == 1
    # and in features(), the one-clip call
    for p in with_ctx.backbone.parameters():
        p.data.mul_(1.5)
    again = with_ctx.features(clip)
    assert with_ctx.computed == 2
    np.testing.assert_array_equal(again.agent, with_ctx.backbone.appearance(clip)[0])


def test_batched_extraction_equals_one_clip_at_a_time(tmp_path):
    clips = [random_clip("a", N=3, seed=1), random_clip("b", N=1, seed=2),
             random_clip("c", H=48, W=80, N=2, seed=3), random_clip("d", N=2, seed=4)]
    batched = _extractor(None, batch_size=4)
    calls = Counter(batched.backbone)
    out = batched.with_features(clips)
    assert calls.calls == 2  # one forward per frame shape
    single = _extractor(None, batch_size=1)
    for clip, got in zip(clips, out, strict=True):
        assert clip.features is None and got.clip_id == clip.clip_id  # copies, inputs untouched
        ref = single.features(clip)
        np.testing.assert_allclose(got.features.agent, ref.agent, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got.features.ego, ref.ego, rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(got.features.context, ref.context, rtol=1e-5, atol=1e-6)
        assert got.features.agent.shape == (clip.num_agents, 4, 32)


def test_clip_without_frames_reads_the_cache_or_explains(tmp_path):
    ex = _extractor(tmp_path)
    clip = random_clip("c", T=4)
    cached = ex.features(clip)
    bare = dataclasses.replace(clip, frames=None)
    np.testing.assert_array_equal(ex.features(bare).agent, cached.agent)
    with pytest.raises(ValueError, match="'frames' is None"):
        ex.features(dataclasses.replace(bare, clip_id="other"))


def test_build_extractor_from_config(tmp_path):
    cfg = FeatureConfig(backbone="small", weights=None, context_weights=None, inpaint="ns")
    ex = build_extractor(cfg, tmp_path, progress=False)
    assert ex.backbone.frozen and ex.context_encoder.out_dim == 64
    clip = ex.with_features([random_clip("c", T=4)])[0]
    assert clip.features.dim == 64 and clip.features.context.shape == (4, 64)
    assert build_extractor(dataclasses.replace(cfg, context=False)).context_encoder is None
    with pytest.raises(WeightsUnavailableError, match="missing.pth"):
        build_extractor(dataclasses.replace(cfg, weights=str(tmp_path / "missing.pth")))


def test_mismatched_context_dim_is_refused():
    with pytest.raises(ValueError, match="out_dim=32"):
        FeatureExtractor(SmallVideoCNN(channels=(8, 16, 32)), ContextEncoder(out_dim=64))


def test_clip_with_a_bad_frame_shape_is_refused():
    clip = random_clip("c", T=4)
    object.__setattr__(clip, "frames", clip.frames[..., :2])
    with pytest.raises(ValueError, match=r"frames: expected uint8 \(B, T, H, W, 3\)"):
        _extractor(None).features(clip)
    assert video_clip(random_clip().frames, np.zeros((0, 4, 4))).num_agents == 0
    empty = _extractor(None).features(video_clip(random_clip().frames, np.zeros((0, 4, 4))))
    assert empty.agent.shape == (0, 4, 32) and empty.ego.shape == (4, 32)


def test_extraction_leaves_a_trainable_backbone_in_its_mode(tmp_path):
    bb = SmallVideoCNN(channels=(8, 16, 32)).train()
    ex = FeatureExtractor(bb, None, tmp_path, progress=False)
    clip = random_clip("c", T=4)
    first = ex.features(clip)
    assert bb.training  # still training: its batch norms go on updating their statistics
    bb.eval()
    reference = FeatureExtractor(bb, None, None, progress=False).features(clip)
    assert not bb.training
    np.testing.assert_array_equal(first.agent, reference.agent)  # computed in eval mode
