import json

import numpy as np
import pytest

from raist.cli import main
from raist.data import store
from raist.data.clip import Clip, Labels, Tracks, save_clip
from raist.data.vocab import STIMULI

K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)


def two_agent_clip(clip_id: str, cause: str | None, risk: int | None, near: int) -> Clip:
    """Tracks 1 and 2 with fixed boxes; ``near`` is the one nearer the camera."""
    T = 3
    boxes = np.zeros((2, T, 4), np.float32)
    boxes[0] = [0, 0, 50, 50]
    boxes[1] = [100, 0, 150, 50]
    position = np.zeros((2, T, 3), np.float32)
    position[:, :, 2] = 20.0
    position[near - 1, :, 2] = 5.0
    tracks = Tracks(np.array([1, 2]), np.array([2, 2]), boxes, np.ones((2, T), bool), position)
    stim = np.full(T, STIMULI.index("stop" if cause else "go"), np.int64)
    labels = Labels(stim, cause=cause, risk_ids=() if risk is None else (risk,))
    return Clip(clip_id, K, tracks, np.zeros(T, np.float32), labels)


def write_dataset(root) -> None:
    """Range is right on the crossing-vehicle and congestion clips, wrong on the pedestrian one."""
    clips = [
        two_agent_clip("a", "crossing_vehicle", 1, near=1),
        two_agent_clip("b", "crossing_pedestrian", 2, near=1),
        two_agent_clip("c", "congestion", 2, near=2),
        two_agent_clip("d", None, None, near=1),
    ]
    for c in clips:
        save_clip(c, root / "test" / f"{c.clip_id}.npz")
    save_clip(two_agent_clip("z", "parked_vehicle", 1, near=1), root / "train" / "z.npz")


def test_baseline_then_evaluate(tmp_path, capsys):
    data = tmp_path / "data"
    write_dataset(data)
    for method in ("range", "random"):
        rc = main(["baseline", "--data", str(data), "--split", "test", "--method", method,
                   "--out", str(tmp_path / f"{method}.jsonl"), "--seed", "1"])
        assert rc == 0
    out_json, out_md = tmp_path / "res.json", tmp_path / "res.md"
    rc = main(["evaluate", "--data", str(data), "--predictions", str(tmp_path / "range.jsonl"),
               str(tmp_path / "random.jsonl"), "--json", str(out_json), "--md", str(out_md),
               "--iou-plot", str(tmp_path / "iou.png")])
    assert rc == 0
    assert (tmp_path / "iou.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = json.loads(out_json.read_text())
    assert list(res["methods"]) == ["range", "random"]
    assert res["n_samples"] == {"crossing_vehicle": 1, "crossing_pedestrian": 1,
                                "parked_vehicle": 0, "congestion": 1}
    rng = res["methods"]["range"]
    assert rng["mAcc"] == {"crossing_vehicle": 100.0, "crossing_pedestrian": 0.0,
                           "parked_vehicle": None, "congestion": 100.0}
    assert rng["mAcc_by_threshold"]["crossing_vehicle"]["0.95"] == 100.0
    assert rng["precision"] == pytest.approx(50.0)  # 2 of 4 fired predictions are right
    assert rng["recall"] == pytest.approx(200 / 3)
    assert rng["false_alarm"] == 100.0  # fires on the Go clip
    assert rng["stop_accuracy"] is None
    # random picks one of two agents per clip: each mAcc is 0 or 100
    assert all(v in (0.0, 100.0) for k, v in res["methods"]["random"]["mAcc"].items()
               if k != "parked_vehicle")
    printed = capsys.readouterr().out
    assert "| Range | 100.0 [100.0, 100.0] | 0.0 [0.0, 0.0] | – | 100.0 [100.0, 100.0] |" in printed
    assert rng["mAcc_ci"]["crossing_pedestrian"] == [0.0, 0.0]
    assert res["bootstrap"]["resamples"] == 1000 and "comparison" not in res
    assert out_md.read_text().splitlines()[0].startswith("| Method | Crossing Vehicle")


def test_evaluate_compare(tmp_path, capsys):
    data = tmp_path / "data"
    write_dataset(data)
    pred = tmp_path / "range.jsonl"
    assert main(["baseline", "--data", str(data), "--method", "range", "--out", str(pred)]) == 0
    out_json, out_md = tmp_path / "res.json", tmp_path / "res.md"
    args = ["evaluate", "--data", str(data), "--predictions", str(pred), "--json", str(out_json),
            "--md", str(out_md), "--resamples", "200", "--seed", "3"]
    capsys.readouterr()
    assert main([*args, "--compare", "range", "range"]) == 0
    printed = capsys.readouterr().out
    # one sample per cause: an interval, but no verdict
    assert ("| Crossing Vehicle (n=1) | 100.0 | 100.0 | +0.0 [+0.0, +0.0] | too few samples "
            "(< 10) |") in printed
    assert printed.rstrip().splitlines()[-1].startswith(
        "Range has too few samples for a verdict against Range (fewer than 10) on Crossing")
    res = json.loads(out_json.read_text())
    assert res["bootstrap"] == {"resamples": 200, "seed": 3, "confidence": 0.95}
    assert (res["comparison"]["a"], res["comparison"]["resamples"]) == ("range", 200)
    assert res["comparison"]["cells"]["congestion"]["ci"] == [0.0, 0.0]
    assert res["comparison"]["cells"]["congestion"]["winner"] is None
    assert "| Verdict |" in out_md.read_text()
    assert main([*args, "--compare", "range", "raist"]) == 2
    assert "--compare: no predictions of method(s) ['raist']; the predictions files hold " \
           "['range']" in capsys.readouterr().err
    assert main([*args[:-4], "--resamples", "0", "--compare", "range", "range"]) == 2
    assert "--compare needs them" in capsys.readouterr().err


def test_evaluate_errors(tmp_path, capsys):
    data = tmp_path / "data"
    write_dataset(data)
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"clip_id": "a", "method": "m", "fired": "yes"}\n')
    assert main(["evaluate", "--data", str(data), "--predictions", str(bad)]) == 2
    assert "bad.jsonl:1: field 'fired'" in capsys.readouterr().err
    main(["baseline", "--data", str(data), "--split", "train", "--method", "range",
          "--out", str(tmp_path / "train.jsonl")])
    capsys.readouterr()
    assert main(["evaluate", "--data", str(tmp_path / "nope"), "--predictions",
                 str(tmp_path / "train.jsonl")]) == 2
    assert "no such folder" in capsys.readouterr().err
    assert main(["evaluate", "--data", str(data), "--predictions",
                 str(tmp_path / "train.jsonl")]) == 2
    assert "another split" in capsys.readouterr().err


def test_evaluate_reads_a_clip_store(tmp_path, capsys):
    data = tmp_path / "store"
    clips = [two_agent_clip("a", "crossing_vehicle", 1, near=2),
             two_agent_clip("b", "parked_vehicle", 2, near=2),
             two_agent_clip("t", "congestion", 1, near=1)]
    rows = []
    for n, c in enumerate(clips):
        save_clip(c, data / "clips" / f"{c.clip_id}.npz")
        rows.append(json.dumps({"clip_id": c.clip_id, "path": f"clips/{c.clip_id}.npz",
                                "index": n}))
    (data / "dataset.json").write_text(json.dumps({"format_version": store.DATASET_FORMAT_VERSION}))
    (data / "manifest.jsonl").write_text("\n".join(rows) + "\n")
    (data / "splits.json").write_text(json.dumps({"train": ["t"], "test": ["a", "b"]}))
    pred = tmp_path / "range.jsonl"
    assert main(["baseline", "--data", str(data), "--method", "range", "--out", str(pred)]) == 0
    assert len(pred.read_text().splitlines()) == 2  # the test split only
    out = tmp_path / "res.json"
    assert main(["evaluate", "--data", str(data), "--predictions", str(pred),
                 "--json", str(out)]) == 0
    res = json.loads(out.read_text())
    assert res["n_samples"] == {"crossing_vehicle": 1, "crossing_pedestrian": 0,
                                "parked_vehicle": 1, "congestion": 0}
    assert res["methods"]["range"]["mAcc"]["crossing_vehicle"] == 0.0
    assert res["methods"]["range"]["mAcc"]["parked_vehicle"] == 100.0
    capsys.readouterr()
    assert main(["evaluate", "--data", str(data), "--split", "val", "--predictions",
                 str(pred)]) == 2
    assert "split 'val'" in capsys.readouterr().err
