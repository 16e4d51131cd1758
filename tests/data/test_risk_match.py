"""Matching annotated risk boxes to tracks: hand-built boxes with exact expected matches."""

from __future__ import annotations

import numpy as np
import pytest

from raist.data.clip import ClipValidationError, Labels
from raist.data.risk_match import (
    BoxMatch,
    MatchConfig,
    MatchCounts,
    annotate_clip,
    match_boxes,
    pairwise_iou,
)
from tests.conftest import make_clip

SQUARE = [0.0, 0.0, 10.0, 10.0]


def test_pairwise_iou_by_hand() -> None:
    got = pairwise_iou(np.array([SQUARE]), np.array([[0, 0, 10, 5], [5, 0, 15, 10],
                                                     [20, 20, 30, 30], [3, 3, 3, 9]]))
    np.testing.assert_allclose(got, [[0.5, 1 / 3, 0.0, 0.0]])


def test_threshold_is_inclusive_and_a_miss_keeps_its_best_iou() -> None:
    tracks = np.array([[0, 0, 10, 5], [0, 0, 10, 4.9]], np.float32)
    got = match_boxes(np.array([SQUARE]), np.array([4, 9]), tracks, np.array([True, True]))
    assert got == [BoxMatch(4, 0.5)]
    got = match_boxes(np.array([SQUARE]), np.array([9]), tracks[1:], np.array([True]))
    assert got[0].track_id is None and got[0].reason == "below_threshold"
    assert got[0].iou == pytest.approx(0.49)
    lower = match_boxes(np.array([SQUARE]), np.array([9]), tracks[1:], np.array([True]),
                        MatchConfig(iou_threshold=0.45))
    assert lower[0].track_id == 9


def test_absent_tracks_are_not_candidates() -> None:
    tracks = np.array([SQUARE, [0, 0, 10, 6]], np.float32)
    got = match_boxes(np.array([SQUARE]), np.array([1, 2]), tracks, np.array([False, True]))
    assert got == [BoxMatch(2, 0.6)]
    none = match_boxes(np.array([SQUARE]), np.array([1, 2]), tracks, np.array([False, False]))
    assert none == [BoxMatch(None, 0.0, "no_track_at_frame")]


def test_best_overlap_first_then_the_next_candidate() -> None:
    # box A overlaps track 1 by 0.8; box B overlaps track 1 by 0.6 and track 2 by 0.55
    a = [0, 0, 10, 10]
    b = [0, 0, 10, 10.0 * 0.8 / 0.6]  # track 1 = [0, 0, 10, 8]: IoU(A) 0.8, IoU(B) 0.6
    t1 = [0, 0, 10, 8]
    t2 = [0, 0, 10, 10.0 * 0.8 / 0.6 * 0.55]  # inside B: IoU(B) 0.55
    boxes = np.array([b, a], np.float64)  # B listed first: the order must not decide here
    got = match_boxes(boxes, np.array([1, 2]), np.array([t1, t2]), np.array([True, True]))
    assert [m.track_id for m in got] == [2, 1]
    assert got[0].iou == pytest.approx(0.55) and got[1].iou == pytest.approx(0.8)
    # without track 2, B's only candidate is taken by A
    alone = match_boxes(boxes, np.array([1]), np.array([t1]), np.array([True]))
    assert alone[1] == BoxMatch(1, pytest.approx(0.8))
    assert alone[0].track_id is None and alone[0].reason == "taken"
    assert alone[0].iou == pytest.approx(0.6)


def test_ties_go_to_the_first_box_then_the_smaller_track_id() -> None:
    # one box, two tracks with the same IoU (0.5): the smaller id wins, whatever the row order
    tracks = np.array([[0, 5, 10, 10], [0, 0, 10, 5]], np.float32)
    got = match_boxes(np.array([SQUARE]), np.array([8, 3]), tracks, np.array([True, True]))
    assert got == [BoxMatch(3, 0.5)]
    # two equal boxes, one track: the box listed first wins, the second is "taken"
    got = match_boxes(np.array([SQUARE, SQUARE]), np.array([5]), np.array([SQUARE]),
                      np.array([True]))
    assert got == [BoxMatch(5, 1.0), BoxMatch(None, 1.0, "taken")]


def test_annotate_clip_fills_risk_ids_and_keeps_every_box() -> None:
    clip = make_clip(num_agents=3, num_frames=4, seed=1)
    assert clip.labels is not None
    clip.tracks.present[:, 3] = [True, True, False]
    key_boxes = clip.tracks.boxes[:, 3].astype(np.float64)
    far = [340.0, 190.0, 350.0, 198.0]  # overlaps nobody
    boxes = np.array([key_boxes[1], far, key_boxes[2]])  # track 12 is absent at the key frame
    out, matches = annotate_clip(clip, boxes)
    assert out.labels is not None and out.labels.risk_ids == (11,)
    assert [m.track_id for m in matches] == [11, None, None]
    assert out.meta["risk_box_track_ids"] == [11, None, None]
    assert out.meta["risk_box_frame"] == 3 and len(out.meta["risk_boxes"]) == 3
    assert out.meta["risk_box_iou"][0] == pytest.approx(1.0)
    assert clip.labels.risk_ids == (10,)  # the input clip is not changed
    counts = MatchCounts()
    counts.update(matches)
    assert counts.compute() == {"boxes": 3, "matched": 1, "missed": 2, "no_track_at_frame": 0,
                                "below_threshold": 2, "taken": 0}


def test_annotate_clip_errors_name_the_field() -> None:
    clip = make_clip(labels=False)
    with pytest.raises(ClipValidationError, match="'labels'"):
        annotate_clip(clip, np.array([SQUARE]))
    clip.labels = Labels(np.zeros(clip.num_frames, np.int64))
    with pytest.raises(ClipValidationError, match="frame expected in"):
        annotate_clip(clip, np.array([SQUARE]), frame=99)
    with pytest.raises(ValueError, match="iou_threshold"):
        MatchConfig(iou_threshold=0.0)


@pytest.mark.parametrize("box", [[0.0, np.nan, 10.0, 10.0], [0.0, 0.0, np.inf, 10.0],
                                 [10.0, 0.0, 0.0, 10.0]])
def test_a_box_that_is_no_box_is_named(box: list[float]) -> None:
    with pytest.raises(ValueError, match=r"annotated box 1 expected finite x1, y1, x2, y2"):
        match_boxes(np.array([SQUARE, box]), np.array([1]), np.array([SQUARE]),
                    np.array([True]))
