import json
import zipfile

import numpy as np
import pytest

from raist.cli import main
from raist.data.clip import Clip, Labels, Tracks, save_clip
from raist.data.vocab import STIMULI
from raist.risk.baselines import BASELINES, run_baseline
from raist.risk.supervised import (
    ClipScores,
    SupervisedTracksConfig,
    decide,
    fit_supervised_tracks,
    load_model,
)
from raist.risk.trees import TreeEnsemble

K = np.array([[178, 0, 178], [0, 178, 100], [0, 0, 1]], np.float32)
T, DT = 6, 1 / 3
FAST = SupervisedTracksConfig(iterations=(10, 30), min_samples_leaf=5)


def scene(clip_id: str, rng: np.random.Generator, *, stop: bool) -> Clip:
    """A Stop clip: one car crosses the ego's path 8-14 m ahead (the risk object), while 2-3
    parked cars stand nearer, beside the path. A Go clip: only the parked cars."""
    n_parked = int(rng.integers(2, 4))
    rows = []
    for _ in range(n_parked):  # static, 3-6 m ahead, 3-5 m to a side
        side = rng.choice([-1.0, 1.0])
        rows.append(np.tile([side * rng.uniform(3, 5), 0.5, rng.uniform(3, 6)], (T, 1)))
    if stop:
        z, speed, x_key = rng.uniform(8, 14), rng.uniform(1.5, 4), rng.uniform(-5, -1)
        t = np.arange(T) * DT
        cross = np.stack([x_key - speed * (t[-1] - t), np.full(T, 0.5), np.full(T, z)], 1)
        at = int(rng.integers(0, n_parked + 1))
        rows.insert(at, cross)
    N = len(rows)
    ids = np.arange(N) + 100
    position = np.stack(rows).astype(np.float32)
    boxes = np.tile(np.array([10, 10, 40, 40], np.float32), (N, T, 1))
    boxes[:, :, 0] += np.arange(N)[:, None]  # a distinct box per track
    tracks = Tracks(ids, np.full(N, 2), boxes, np.ones((N, T), bool), position)
    stim = np.full(T, STIMULI.index("stop" if stop else "go"))
    risk = (int(ids[at]),) if stop else ()
    labels = Labels(stim, cause="crossing_vehicle" if stop else None, risk_ids=risk)
    speed = np.linspace(6, 0.5, T) if stop else np.full(T, 6.0)
    poses = [[0.0, 0.0, 0.0]] * T  # ego held still: world = camera frame
    return Clip(clip_id, K, tracks, speed.astype(np.float32), labels,
                meta={"frame_interval_s": DT, "ego_xy": poses})


def dataset(n: int, seed: int, prefix: str) -> list[Clip]:
    rng = np.random.default_rng(seed)
    return [scene(f"{prefix}{i}", rng, stop=i % 3 != 0) for i in range(n)]


@pytest.fixture(scope="module")
def fitted():
    train, val = dataset(45, 0, "tr"), dataset(12, 1, "va")
    return fit_supervised_tracks(train, val, FAST)


def test_the_classifier_names_the_crossing_track_on_held_out_clips(fitted):
    test = dataset(15, 2, "te")
    preds = fitted.predict(test, delta=0.0, epsilon=0.0)
    for clip, p in zip(test, preds, strict=True):
        if clip.labels.risk_ids:
            assert p.risk_id == clip.labels.risk_ids[0]
            nearest = int(np.argmin(np.linalg.norm(clip.tracks.position[:, -1], axis=1)))
            assert p.risk_id != clip.tracks.track_ids[nearest]  # range would be wrong
            row = clip.tracks.index_of(p.risk_id)
            assert p.risk_box == tuple(clip.tracks.boxes[row, -1].tolist())
        assert p.method == "supervised-tracks" and set(p.scores) == set(
            clip.tracks.track_ids.tolist())
    # at the thresholds chosen on validation, Go clips neither fire nor name anyone
    chosen = fitted.predict(test)
    assert all(p.fired == c.labels.is_stop for c, p in zip(test, chosen, strict=True))
    assert all((p.risk_id is not None) == c.labels.is_stop
               for c, p in zip(test, chosen, strict=True))
    assert fitted.record["iterations_tracks"] in (10, 30)


def test_fitting_is_deterministic(fitted):
    again = fit_supervised_tracks(dataset(45, 0, "tr"), dataset(12, 1, "va"), FAST)
    test = dataset(6, 3, "te")
    assert again.predict(test) == fitted.predict(test)


def test_the_third_stage_names_no_one_below_epsilon():
    clip = scene("s", np.random.default_rng(5), stop=True)
    probs = np.linspace(0.1, 0.3, clip.num_agents)
    s = ClipScores(p_stop=0.9, track_p=probs, world_frame=True)
    named = decide(clip, s, delta=0.5, epsilon=0.3)
    assert named.fired and named.risk_id == int(clip.tracks.track_ids[-1])
    nobody = decide(clip, s, delta=0.5, epsilon=0.35)
    assert nobody.fired and nobody.risk_id is None and nobody.risk_box is None
    assert nobody.scores[int(clip.tracks.track_ids[0])] == pytest.approx(0.1)
    quiet = decide(clip, s, delta=0.95, epsilon=0.0)
    assert not quiet.fired and quiet.risk_id is None and quiet.p_stop == 0.9


def test_tree_arrays_equal_sklearn_and_survive_a_file(tmp_path, fitted):
    from sklearn.ensemble import HistGradientBoostingClassifier

    rng = np.random.default_rng(0)
    X = rng.normal(size=(300, 4))
    y = (X[:, 0] + X[:, 1] ** 2 > 1).astype(int)
    X[rng.random(X.shape) < 0.1] = np.nan
    clf = HistGradientBoostingClassifier(max_iter=20, max_leaf_nodes=7).fit(X, y)
    trees = TreeEnsemble.from_sklearn(clf)
    Xt = rng.normal(size=(50, 4))
    Xt[rng.random(Xt.shape) < 0.2] = np.nan
    assert np.allclose(trees.predict_proba(Xt), clf.predict_proba(Xt)[:, 1], rtol=0, atol=1e-12)
    staged = list(clf.staged_predict_proba(Xt))
    assert np.allclose(trees.head(5).predict_proba(Xt), staged[4][:, 1], atol=1e-12)

    path = tmp_path / "model.npz"
    fitted.save(path)
    back = load_model(path)
    test = dataset(5, 4, "te")
    assert back.predict(test) == fitted.predict(test)
    assert (back.delta, back.epsilon) == (fitted.delta, fitted.epsilon)


def test_a_model_of_another_version_is_refused(tmp_path, fitted):
    path, bad = tmp_path / "model.npz", tmp_path / "bad.npz"
    fitted.save(path)
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.namelist():
            data = src.read(item)
            if item == "header.npy":
                header = json.loads(bytes(np.load(src.open(item))).decode())
                header["version"] = 99
                with dst.open(item, "w") as out:
                    np.lib.format.write_array(
                        out, np.frombuffer(json.dumps(header).encode(), np.uint8))
                continue
            dst.writestr(item, data)
    with pytest.raises(ValueError, match="'version' expected 1, got 99"):
        load_model(bad)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        load_model(tmp_path / "none.npz")


def test_registry_and_cli(tmp_path, capsys):
    assert list(BASELINES) == ["random", "range", "supervised-tracks"]
    with pytest.raises(ValueError, match="needs the training and validation clips"):
        run_baseline(dataset(2, 0, "x"), "supervised-tracks")
    data = tmp_path / "data"
    for split, clips in (("train", dataset(45, 0, "tr")), ("val", dataset(12, 1, "va")),
                         ("test", dataset(9, 2, "te"))):
        for c in clips:
            save_clip(c, data / split / f"{c.clip_id}.npz")
    pred, model = tmp_path / "sup.jsonl", tmp_path / "sup.npz"
    assert main(["baseline", "--data", str(data), "--method", "supervised-tracks",
                 "--out", str(pred), "--save", str(model)]) == 0
    assert "thresholds: delta =" in capsys.readouterr().out
    assert main(["baseline", "--data", str(data), "--method", "supervised-tracks",
                 "--load", str(model), "--delta", "0", "--epsilon", "0", "--name", "sup@0",
                 "--out", str(tmp_path / "sup0.jsonl")]) == 0
    out_json = tmp_path / "res.json"
    assert main(["evaluate", "--data", str(data), "--predictions", str(pred),
                 str(tmp_path / "sup0.jsonl"), "--json", str(out_json)]) == 0
    assert "| Supervised tracks (reference) | 100.0" in capsys.readouterr().out
    res = json.loads(out_json.read_text())["methods"]
    assert res["supervised-tracks"]["mAcc"]["crossing_vehicle"] == 100.0
    assert res["supervised-tracks"]["false_alarm"] == 0.0
    assert res["sup@0"]["false_alarm"] == 100.0  # delta = epsilon = 0 names someone everywhere
    assert main(["baseline", "--data", str(data), "--method", "supervised-tracks",
                 "--load", str(tmp_path / "none.npz"), "--out", str(pred)]) == 2


def test_a_clip_without_tracks_and_a_bad_objective(fitted):
    from raist.risk.supervised import choose_delta_epsilon

    empty = Clip("e", K, Tracks.empty(T), np.zeros(T, np.float32),
                 Labels(np.zeros(T, np.int64)), meta={"frame_interval_s": DT})
    (p,) = fitted.predict([empty], delta=0.0, epsilon=0.0)
    assert p.fired and p.risk_id is None and p.scores == {}
    with pytest.raises(ValueError, match="expected 'f1' or 'macc'"):
        choose_delta_epsilon([empty], fitted.score([empty]), objective="auc")


def test_camera_frame_switch_is_saved_with_the_model(tmp_path):
    cfg = SupervisedTracksConfig(iterations=(10,), min_samples_leaf=5, world_frame=False)
    model = fit_supervised_tracks(dataset(30, 0, "tr"), dataset(9, 1, "va"), cfg)
    model.save(tmp_path / "cam.npz")
    back = load_model(tmp_path / "cam.npz")
    assert back.world_frame is False
    (p,) = back.predict(dataset(1, 2, "te"))
    assert p.extra["world_frame"] is False


def _two_crossing(clip_id: str, rng: np.random.Generator, goal: str, *, stop: bool) -> Clip:
    """Two cars cross 10 m ahead, one on each side; in a Stop clip the one on the side of the
    ego's turn is the risk object (left turn: x < 0; right turn: x > 0). Nothing else tells
    them apart."""
    t = np.arange(T) * DT
    rows, ids = [], np.array([100, 101])
    for side in (-1.0, 1.0):
        x_key, speed = side * rng.uniform(2, 6), rng.uniform(1.5, 4)
        rows.append(np.stack([x_key + side * speed * (t[-1] - t), np.full(T, 0.5),
                              np.full(T, rng.uniform(9, 11))], 1))
    order = rng.permutation(2)
    position = np.stack(rows)[order].astype(np.float32)
    ids = ids[order]
    boxes = np.tile(np.array([10, 10, 40, 40], np.float32), (2, T, 1))
    boxes[1, :, 0] += 1
    tracks = Tracks(ids, np.full(2, 2), boxes, np.ones((2, T), bool), position)
    risk = ((100,) if goal == "left_turn" else (101,)) if stop else ()
    labels = Labels(np.full(T, STIMULI.index("stop" if stop else "go")), goal=goal,
                    cause="crossing_vehicle" if stop else None, risk_ids=risk)
    speed = np.linspace(6, 0.5, T) if stop else np.full(T, 6.0)
    return Clip(clip_id, K, tracks, speed.astype(np.float32), labels,
                meta={"frame_interval_s": DT, "ego_xy": [[0.0, 0.0, 0.0]] * T})


def test_the_intent_tells_which_crossing_car_blocks_and_is_saved_with_the_model(tmp_path):
    rng = np.random.default_rng(0)

    def clips(n: int, prefix: str) -> list[Clip]:
        return [_two_crossing(f"{prefix}{i}", rng, ("left_turn", "right_turn")[i % 2],
                              stop=i % 4 < 2) for i in range(n)]

    train, val, test = clips(80, "tr"), clips(16, "va"), clips(40, "te")
    cfg = SupervisedTracksConfig(iterations=(10, 30), min_samples_leaf=5, ego_intent=True)
    blind = fit_supervised_tracks(train, val, FAST)
    told = fit_supervised_tracks(train, val, cfg)

    def hits(model) -> int:
        return sum(p.risk_id in c.labels.risk_ids
                   for c, p in zip(test, model.predict(test, delta=0.0, epsilon=0.0),
                                   strict=True) if c.labels.risk_ids)

    told_hits, blind_hits = hits(told), hits(blind)
    assert told_hits >= 18, told_hits  # of 20 Stop clips
    assert blind_hits <= 14, blind_hits  # the cars mirror each other: half, without the intent
    told.save(tmp_path / "told.npz")
    back = load_model(tmp_path / "told.npz")
    assert back.ego_intent is True and hits(back) == told_hits


def test_no_clips_to_predict_give_no_predictions(fitted):
    assert fitted.score([]) == [] and fitted.predict([]) == []


def test_training_clips_without_tracks_are_an_error_with_the_fix():
    empty = [Clip(f"e{i}", K, Tracks.empty(T), np.zeros(T, np.float32),
                  Labels(np.zeros(T, np.int64)), meta={"frame_interval_s": DT})
             for i in range(3)]
    with pytest.raises(ValueError, match="supervised-tracks: there are no training rows"):
        fit_supervised_tracks(empty, dataset(9, 1, "va"), FAST)
