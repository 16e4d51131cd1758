"""The ego's intended manoeuvre: where it comes from, how a batch carries it, the mirror."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from raist.data.batch import collate
from raist.data.clip import ClipValidationError
from raist.data.intent import (
    GOAL_COLUMNS,
    INTENT_DIM,
    INTENTS,
    clip_intent,
    intent_from_goal,
    intent_vector,
    with_ego_intent,
)
from raist.data.vocab import GOALS
from raist.train.mirror import mirrored
from tests.conftest import make_clip


def _with_goal(goal: str, clip_id: str = "c0", **meta: object):
    clip = make_clip(clip_id, context=False)
    assert clip.labels is not None
    clip = dataclasses.replace(clip, labels=dataclasses.replace(clip.labels, goal=goal))
    clip.meta.update(meta)
    return clip


def test_turns_are_left_and_right_and_every_other_behaviour_is_straight():
    assert {g: intent_from_goal(g) for g in GOALS} == {
        "cruising": "straight", "intersection_passing": "straight", "left_turn": "left",
        "right_turn": "right", "left_lane_change": "straight",
        "right_lane_change": "straight", "crosswalk_passing": "straight"}
    assert GOAL_COLUMNS == ((2,), (3,), (0, 1, 4, 5, 6))
    with pytest.raises(ValueError, match="unknown tactical behaviour 'u_turn'"):
        intent_from_goal("u_turn")


def test_a_given_intent_wins_over_the_label_and_an_unlabelled_clip_has_none():
    assert clip_intent(_with_goal("left_turn")) == "left"
    assert clip_intent(_with_goal("left_turn", ego_intent="right")) == "right"
    assert clip_intent(make_clip(labels=False)) is None
    with pytest.raises(ClipValidationError, match="'ego_intent' expected one of"):
        clip_intent(_with_goal("cruising", ego_intent="north"))


def test_vectors_are_one_hot_with_an_unknown_flag():
    assert INTENT_DIM == len(INTENTS) + 1 == 4
    np.testing.assert_array_equal(intent_vector("left"), [1, 0, 0, 0])
    np.testing.assert_array_equal(intent_vector("straight"), [0, 0, 1, 0])
    np.testing.assert_array_equal(intent_vector(None), [0, 0, 0, 1])
    with pytest.raises(ValueError, match="unknown intent 'up'"):
        intent_vector("up")


def test_a_batch_carries_each_clips_intent():
    clips = [_with_goal("right_turn", "a"), make_clip("b", labels=False),
             _with_goal("cruising", "c", ego_intent="left")]
    batch = collate(clips)
    assert batch.intent is not None
    np.testing.assert_array_equal(batch.intent.numpy(),
                                  [[0, 1, 0, 0], [0, 0, 0, 1], [1, 0, 0, 0]])


def test_the_mirror_swaps_a_given_intent():
    for given, back in (("left", "right"), ("right", "left"), ("straight", "straight")):
        out = mirrored(_with_goal("cruising", ego_intent=given))
        assert out.meta["ego_intent"] == back
        assert clip_intent(out) == back
    # without a given intent it follows the mirrored label
    assert clip_intent(mirrored(_with_goal("left_turn"))) == "right"


def test_a_known_manoeuvre_is_given_to_every_clip_of_a_drive():
    clips = [make_clip("a", labels=False), _with_goal("left_turn", "b")]
    given = with_ego_intent(clips, "right")
    assert [clip_intent(c) for c in given] == ["right", "right"]
    assert [clip_intent(c) for c in clips] == [None, "left"]  # the inputs are kept
    with pytest.raises(ValueError, match="unknown intent 'back'"):
        with_ego_intent(clips, "back")
