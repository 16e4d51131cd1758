"""Mirrored training clips: geometry, labels, recomputed cues, and the per-epoch draws."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from raist.data.egomotion import clip_ego_pose
from raist.features.cues import CUE_DIM, cue_rows, with_track_cues
from raist.risk.track_features import FEATURE_NAMES, track_features
from raist.train.mirror import MirrorDataset, mirrored
from tests.conftest import make_clip


def _turning_clip(goal: str = "left_turn"):
    clip = make_clip("t", num_agents=3, seed=4, context=False)
    heading = np.linspace(0.2, 0.9, clip.num_frames)  # turning left
    step = np.cumsum(np.stack([np.cos(heading), np.sin(heading)], 1) * 2.0, axis=0)
    clip.meta["ego_xy"] = np.column_stack([step + [100.0, -40.0], heading]).tolist()
    assert clip.labels is not None
    clip.labels = dataclasses.replace(clip.labels, goal=goal, risk_groups=((11, 12),))
    return clip


def test_geometry_is_reflected_and_twice_is_the_original():
    clip = _turning_clip()
    once = mirrored(clip)
    cx = float(clip.intrinsics[0, 2])
    np.testing.assert_array_equal(once.tracks.position[..., 0], -clip.tracks.position[..., 0])
    np.testing.assert_array_equal(once.tracks.position[..., 1:], clip.tracks.position[..., 1:])
    np.testing.assert_allclose(once.tracks.boxes[..., 0], 2 * cx - clip.tracks.boxes[..., 2])
    np.testing.assert_allclose(once.tracks.boxes[..., 2], 2 * cx - clip.tracks.boxes[..., 0])
    assert (once.tracks.boxes[..., 2] > once.tracks.boxes[..., 0]).all()
    pose, mirror_pose = clip_ego_pose(clip), clip_ego_pose(once)  # (x, z, yaw) per frame
    np.testing.assert_allclose(mirror_pose[:, 0], -pose[:, 0], atol=1e-9)
    np.testing.assert_allclose(mirror_pose[:, 1:2], pose[:, 1:2], atol=1e-9)
    np.testing.assert_allclose(mirror_pose[:, 2], -pose[:, 2], atol=1e-9)
    twice = mirrored(once)
    np.testing.assert_array_equal(twice.tracks.position, clip.tracks.position)
    np.testing.assert_allclose(twice.tracks.boxes, clip.tracks.boxes, atol=1e-4)
    world, back = np.array(clip.meta["ego_xy"]), np.array(twice.meta["ego_xy"])
    np.testing.assert_allclose(back[:, :2], world[:, :2])
    np.testing.assert_allclose(np.cos(back[:, 2] - world[:, 2]), 1.0)


@pytest.mark.parametrize(("goal", "other"), [
    ("left_turn", "right_turn"), ("right_lane_change", "left_lane_change"),
    ("cruising", "cruising"), ("intersection_passing", "intersection_passing"),
])
def test_left_and_right_swap_and_the_risk_labels_hold(goal, other):
    clip = _turning_clip(goal)
    out = mirrored(clip)
    assert clip.labels is not None and out.labels is not None
    assert out.labels.goal == other
    assert out.labels.risk_ids == clip.labels.risk_ids == (10,)
    assert out.labels.risk_groups == ((11, 12),) and out.labels.cause == clip.labels.cause
    np.testing.assert_array_equal(out.labels.stimulus, clip.labels.stimulus)
    assert out.clip_id == "t~mirrored" and clip.labels.goal == goal  # the original is untouched


def test_cues_are_recomputed_and_appearance_kept():
    clip = _turning_clip()
    appearance = clip.features
    clip.features = with_track_cues(clip, appearance)
    out = mirrored(clip, track_cues=True)
    agent, ego = cue_rows(out)
    np.testing.assert_allclose(out.features.agent[..., -CUE_DIM:],
                               np.broadcast_to(agent[:, None], out.features.agent[..., -CUE_DIM:]
                                               .shape))
    np.testing.assert_allclose(out.features.ego[..., -CUE_DIM:], np.broadcast_to(
        ego, out.features.ego[..., -CUE_DIM:].shape))
    np.testing.assert_array_equal(out.features.agent[..., :-CUE_DIM], appearance.agent)
    col = {n: k for k, n in enumerate(FEATURE_NAMES)}
    a, b = track_features(clip).values, track_features(out).values
    for name in ("x", "vx_world", "path_offset"):  # sideways numbers change sign
        np.testing.assert_allclose(b[:, col[name]], -a[:, col[name]], atol=1e-6)
    for name in ("z", "distance", "speed_world", "dca", "tca"):  # the others stay
        np.testing.assert_allclose(b[:, col[name]], a[:, col[name]], atol=1e-6)
    np.testing.assert_allclose(b[:, col["ego_yaw_rate"]], -a[:, col["ego_yaw_rate"]], atol=1e-6)
    plain = mirrored(clip)  # without track_cues the features are the original's
    assert plain.features is clip.features


def test_dataset_draws_per_epoch_and_passes_the_epoch_on():
    clips = [make_clip(f"c{i}", num_agents=2, seed=i) for i in range(40)]

    class Epochs(list):
        epoch = -1

        def set_epoch(self, epoch):
            self.epoch = epoch

    base = Epochs(clips)
    data = MirrorDataset(base, 0.5, seed=3)
    first = [data[i].clip_id.endswith("~mirrored") for i in range(len(data))]
    assert first == [data[i].clip_id.endswith("~mirrored") for i in range(len(data))]
    assert 10 < sum(first) < 30
    data.set_epoch(1)
    assert base.epoch == 1
    assert first != [data[i].clip_id.endswith("~mirrored") for i in range(len(data))]
    assert all(not MirrorDataset(clips, 0.0)[i].clip_id.endswith("~mirrored") for i in range(9))
    assert all(MirrorDataset(clips, 1.0)[i].clip_id.endswith("~mirrored") for i in range(9))
    assert data.item_agents(0) == 2 and len(data) == 40


def test_heading_is_wrapped():
    clip = _turning_clip()
    clip.meta["ego_xy"] = [[0.0, 0.0, math.pi - 0.01 * k] for k in range(clip.num_frames)]
    out = mirrored(clip)
    assert all(-math.pi <= h < math.pi for _, _, h in out.meta["ego_xy"])


def test_the_mirror_draws_apart_from_the_early_exits():
    from raist.train.module import HiddenFramesDataset

    clips = [make_clip(f"c{i}", num_agents=1, seed=i) for i in range(300)]
    data = MirrorDataset(HiddenFramesDataset(clips, early_exit=0.3, seed=0), 0.5, seed=0)
    exited = mirrored_too = 0
    for i, clip in enumerate(clips):
        out = data[i]
        if not np.array_equal(out.tracks.present, clip.tracks.present):
            exited += 1
            mirrored_too += out.clip_id.endswith("~mirrored")
    # one shared draw mirrored every clip whose track exits early; independent, about half
    assert exited > 60 and 0.3 < mirrored_too / exited < 0.7
