"""``raist hdd prepare`` on the rendered HDD-shaped fixture: clips, matches, resuming, shards."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from raist.cli import main
from raist.data.egomotion import clip_ego_pose, pose_source
from raist.data.risk_match import pairwise_iou
from raist.data.store import ClipStore
from raist.data.vocab import STIMULI
from raist.methods import identify
from raist.metrics.evaluate import evaluate_predictions
from tests.perception.hdd_fixture import (
    KEY_FRAME,
    TEST,
    TRAIN,
    VAL,
    Fixture,
    ego_speed,
    ego_x,
    write_hdd_tree,
)


def prepare_args(fx: Fixture, out: Path, *extra: str) -> list[str]:
    """A quick run on the fixture: its detections, random depth, histogram embedder, T = 8."""
    return ["hdd", "prepare", "--root", str(fx.root), "--out", str(out), "--layout",
            str(fx.layout), "--val-sessions", "1", "--detections", str(fx.detections),
            "--random-weights", "--profile", "cpu", "--embedder", "histogram", "--clip-len", "8",
            "--stride", "8", "--quick", *extra]


@pytest.fixture(scope="module")
def prepared(tmp_path_factory: pytest.TempPathFactory) -> tuple[Fixture, Path]:
    base = tmp_path_factory.mktemp("hdd")
    fx = write_hdd_tree(base / "hdd", broken_session=True)
    assert main(prepare_args(fx, base / "out")) == 0
    return fx, base / "out"


def _ids(session: str, causes: tuple[str, ...]) -> list[str]:
    return [f"{session}_{s:06d}" for s in (0, 8, 16)] + [
        f"{session}_risk_000021_{c}" for c in causes]


def test_clips_splits_and_labels(prepared: tuple[Fixture, Path]) -> None:
    fx, out = prepared
    store = ClipStore(out)
    assert store.info["source"] == "hdd" and store.info["format_version"] == 2
    assert store.ids("train") == _ids(TRAIN, ("parked_vehicle",))
    assert store.ids("val") == _ids(VAL, ("crossing_pedestrian",))
    assert store.ids("test") == _ids(TEST, ("congestion", "crossing_vehicle"))
    go = store.load(f"{TEST}_000000", images=False)
    assert go.labels is not None and not go.labels.is_stop and go.labels.cause is None
    stop = store.load(f"{TEST}_000008", images=False)  # ticks 8 .. 15: stopped from 4.25 s
    assert stop.labels is not None and stop.labels.cause == "congestion"
    assert stop.labels.stimulus.tolist() == [0] * 5 + [STIMULI.index("stop")] * 3
    assert stop.labels.risk_ids == () and stop.meta["kind"] == "grid"
    np.testing.assert_allclose(stop.ego_speed, ego_speed(np.arange(8, 16) / 3), atol=1e-4)
    assert stop.meta["source"] == "hdd" and stop.meta["session"] == TEST
    assert stop.meta["frame_interval_s"] == pytest.approx(1 / 3)
    # the CAN's speed and yaw rate (0: a straight road) are the ego's odometry
    assert pose_source(stop) == "odometry" and stop.meta["yaw_rate"] == [0.0] * 8
    t = np.arange(8, 16) / 3
    np.testing.assert_allclose(clip_ego_pose(stop), np.stack(
        [np.zeros(8), ego_x(t) - ego_x(t[-1]), np.zeros(8)], axis=1), atol=1e-4)


def test_risk_boxes_are_matched_to_the_tracks_at_the_annotated_frame(
        prepared: tuple[Fixture, Path]) -> None:
    fx, out = prepared
    store = ClipStore(out)
    for session, cause in ((TRAIN, "parked_vehicle"), (VAL, "crossing_pedestrian"),
                           (TEST, "congestion")):
        clip = store.load(f"{session}_risk_000021_{cause}", images=False)
        assert clip.labels is not None and clip.labels.cause == cause
        assert clip.meta["source_frames"][-1] == KEY_FRAME  # the annotated image is the key
        tr = clip.tracks
        # the track whose key-frame box is the risk agent's detection (row 0 of the detections)
        det = fx.key_detections[session][0]
        row = int(np.argmax(pairwise_iou(det[None], tr.boxes[:, -1])[0] * tr.present[:, -1]))
        np.testing.assert_allclose(tr.boxes[row, -1], det, atol=1e-3)
        assert clip.labels.risk_ids == (int(tr.track_ids[row]),)
        # the annotated box is the rendered box shrunk by 1 px on every side: IoU < 1
        expected = float(pairwise_iou(fx.key_boxes[session][None], det[None])[0, 0])
        assert 0.5 < expected < 0.99
        assert clip.meta["risk_box_iou"] == [pytest.approx(expected, rel=1e-3)]
        assert clip.meta["risk_box_track_ids"] == [int(tr.track_ids[row])]
        np.testing.assert_allclose(clip.meta["risk_boxes"][0], fx.key_boxes[session], atol=1e-3)
    miss = store.load(f"{TEST}_risk_000021_crossing_vehicle", images=False)
    assert miss.labels is not None and miss.labels.risk_ids == ()
    assert miss.meta["risk_box_track_ids"] == [None]


def test_report_names_what_could_not_be_used(prepared: tuple[Fixture, Path]) -> None:
    _, out = prepared
    report = json.loads((out / "report.json").read_text())
    assert report["made"] == [TRAIN, VAL, TEST] and report["failed"] == ["201703021200"]
    assert report["matches"] == {"boxes": 4, "matched": 3, "missed": 1, "no_track_at_frame": 0,
                                 "below_threshold": 1, "taken": 0}
    reasons = {(u["what"], u["item"].split()[0]): u["reason"] for u in report["unused"]}
    assert "timestamps.csv" in reasons[("session", "201703021200")]
    assert "in no split" in reasons[("risk sample", "209912310000")]


def test_rerun_resumes_and_other_settings_are_refused(prepared: tuple[Fixture, Path],
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    fx, out = prepared
    before = {p.name: p.stat().st_mtime_ns for p in (out / "clips").glob("*.npz")}
    manifest = (out / "manifest.jsonl").read_text()
    capsys.readouterr()
    assert main(prepare_args(fx, out)) == 0
    assert "0 sessions made, 3 resumed, 1 could not be used" in capsys.readouterr().out
    assert {p.name: p.stat().st_mtime_ns for p in (out / "clips").glob("*.npz")} == before
    assert (out / "manifest.jsonl").read_text() == manifest
    assert main(prepare_args(fx, out, "--match-iou", "0.6")) == 2
    assert "match.iou_threshold" in capsys.readouterr().err


def test_shards_make_disjoint_sessions_and_together_the_whole_set(
        prepared: tuple[Fixture, Path], tmp_path: Path) -> None:
    fx, whole = prepared
    out = tmp_path / "sharded"
    for i in range(2):
        assert main(prepare_args(fx, out, "--shard", f"{i}/2")) == 0
    rows = [[json.loads(x)["clip_id"] for x in (out / f"manifest.shard-{i}-of-2.jsonl")
             .read_text().splitlines()] for i in range(2)]
    assert not set(rows[0]) & set(rows[1])
    assert json.loads((out / "splits.json").read_text()) == json.loads(
        (whole / "splits.json").read_text())
    assert sorted(ClipStore(out).ids()) == sorted(ClipStore(whole).ids())


def test_missing_weights_say_what_is_missing_and_how_to_supply_it(
        prepared: tuple[Fixture, Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        capsys: pytest.CaptureFixture[str]) -> None:
    fx, _ = prepared
    monkeypatch.setenv("TORCH_HOME", str(tmp_path / "torch"))
    base = ["hdd", "prepare", "--root", str(fx.root), "--layout", str(fx.layout), "--profile",
            "cpu", "--embedder", "histogram", "--quick"]
    assert main([*base, "--out", str(tmp_path / "a")]) == 2
    assert "--depth-weights" in capsys.readouterr().err
    from raist.perception.depth import tiny_dpt

    tiny_dpt().save_pretrained(tmp_path / "dpt")
    assert main([*base, "--out", str(tmp_path / "b"), "--depth-weights",
                 str(tmp_path / "dpt")]) == 2
    err = capsys.readouterr().err
    assert "fasterrcnn_mobilenet_v3_large_320_fpn" in err and "--detector-weights" in err
    assert str(tmp_path / "torch") in err
    shutil.rmtree(tmp_path / "dpt")


def test_prepare_train_identify_evaluate_gives_table_one(prepared: tuple[Fixture, Path],
                                                         tmp_path: Path) -> None:
    """The whole path on the fixture, random weights: Table I scored on the annotated boxes."""
    fx, data = prepared
    run, preds, table, res = (tmp_path / x for x in ("run", "p.jsonl", "t1.md", "t1.json"))
    assert main(["train", "--data", str(data), "--out", str(run), "--backbone", "small",
                 "--backbone-weights", "none", "--no-context", "--hidden-dim", "8", "--layers",
                 "1", "--epochs", "1", "--batch-size", "4", "--size-pool", "0",
                 "--accelerator", "cpu", "--devices", "1"]) == 0
    assert main(["identify", "--ckpt", str(run / "best.pt"), "--data", str(data), "--split",
                 "test", "--out", str(preds)]) == 0
    assert main(["evaluate", "--data", str(data), "--predictions", str(preds), "--split", "test",
                 "--md", str(table), "--json", str(res), "--resamples", "20"]) == 0
    md = table.read_text()
    assert md.startswith("| Method | Crossing Vehicle | Crossing Pedestrian | Parked Vehicle | "
                         "Congestion | F1 (%) | False alarm (%) |")
    assert "| *n samples* | 1 | 0 | 0 | 1 |" in md
    out = json.loads(res.read_text())
    assert out["n_unscorable"] == 2  # the stopped grid clips of the test session: no risk list
    # mAcc is the IoU of the named track's box with the *annotated* box, by Li et al.'s rule
    store = ClipStore(data)
    by_clip = {json.loads(x)["clip_id"]: json.loads(x) for x in preds.read_text().splitlines()}
    assert sorted(by_clip) == sorted(store.ids("test"))
    for cause in ("congestion", "crossing_vehicle"):
        clip = store.load(f"{TEST}_risk_000021_{cause}", images=False)
        p = by_clip[clip.clip_id]
        iou = 0.0
        if p["fired"] and p.get("risk_box") is not None:
            iou = float(pairwise_iou(np.array([p["risk_box"]]),
                                     np.array(clip.meta["risk_boxes"]))[0].max())
        thresholds = [0.5 + 0.05 * k for k in range(10)]  # the paper's 0.50:0.05:0.95
        expected = 100 * float(np.mean([iou > t for t in thresholds]))
        got = out["methods"][p["method"]]["mAcc"][cause]
        assert got == pytest.approx(expected)


def test_benchmark_on_the_prepared_fixture_gives_table_one(prepared: tuple[Fixture, Path],
                                                           tmp_path: Path) -> None:
    """``raist benchmark --data`` on an HDD dataset: the Table I layout, scored by box IoU."""
    _, data = prepared
    out = tmp_path / "bench"
    assert main(["benchmark", "--quick", "--data", str(data), "--out", str(out),
                 "--methods", "range", "raist", "--ablations", "--seeds", "1",
                 "--backbone-weights", "none", "--accelerator", "cpu"]) == 0
    md = (out / "results.md").read_text()
    assert "| Method | Crossing Vehicle | Crossing Pedestrian | Parked Vehicle | Congestion |" in md
    for title in ("Range", "RAIST (ours)"):
        assert f"| {title} |" in md, title
    results = json.loads((out / "results.json").read_text())
    assert {"range", "raist/s1"} <= set(results["methods"])
    # range is scored on the annotated boxes as raist evaluate scores it
    store = ClipStore(data)
    test = [store.load(i, images=False) for i in store.ids("test")]
    by_hand = evaluate_predictions(test, identify("range", None, test), resamples=200, seed=0)
    assert results["methods"]["range"] == by_hand["methods"]["range"]


@pytest.mark.parametrize(("flag", "value"), [("--max-sessions", "0"), ("--max-sessions", "-1"),
                                             ("--val-sessions", "-2")])
def test_session_counts_below_their_least_are_refused(tmp_path: Path, flag: str, value: str,
                                                      capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    (tmp_path / "hdd").mkdir()
    assert main(["hdd", "prepare", "--root", str(tmp_path / "hdd"), "--out",
                 str(tmp_path / "out"), flag, value]) == 2
    err = capsys.readouterr().err
    assert flag in err and value in err
    assert not (tmp_path / "out").exists()


def test_a_bad_intrinsics_file_is_refused_before_any_session(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    # it was read after the first session's frames, by then minutes into a run
    (tmp_path / "hdd").mkdir()
    bad = tmp_path / "K.txt"
    bad.write_text("1 0 0\n0 1\n")
    assert main(["hdd", "prepare", "--root", str(tmp_path / "hdd"), "--out",
                 str(tmp_path / "out"), "--intrinsics", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "cannot read intrinsics file" in err and str(bad) in err
    assert not (tmp_path / "out").exists()
