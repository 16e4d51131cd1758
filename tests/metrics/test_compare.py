import pytest

from raist.data.vocab import AGENT_CAUSES
from raist.metrics.compare import compare_methods, describe_comparison, format_comparison
from tests.metrics.helpers import always_right, always_wrong, name, two_agent_set

CELLS = (*AGENT_CAUSES, "f1", "false_alarm")


#: Ten no-agent clips: Go, sign and red light.
NO_AGENT = (None, "sign", "red_light") * 3 + (None,)


def test_a_method_against_itself_ties_with_a_zero_interval():
    clips = two_agent_set(per_cause=(10, 12, 11, 10), no_agent=NO_AGENT)
    preds = [name(c, "m", 1 + k % 2) for k, c in enumerate(clips)]
    cmp = compare_methods(clips, preds, "m", "m", seed=2, resamples=300)
    assert (cmp["a"], cmp["b"], cmp["resamples"], cmp["seed"]) == ("m", "m", 300, 2)
    assert list(cmp["cells"]) == list(CELLS)
    for cell in cmp["cells"].values():
        assert cell["diff"] == 0.0 and cell["ci"] == [0.0, 0.0] and cell["winner"] == "tie"
    assert describe_comparison(cmp).startswith(
        "m ties with m on Crossing Vehicle (+0.0 [+0.0, +0.0]), Crossing Pedestrian")


def test_always_right_beats_always_wrong():
    clips = two_agent_set(per_cause=(10, 11, 0, 12), no_agent=NO_AGENT)
    preds = always_right(clips, "raist") + always_wrong(clips, "range")
    cmp = compare_methods(clips, preds, "raist", "range")
    cells = cmp["cells"]
    for cause in ("crossing_vehicle", "crossing_pedestrian", "congestion"):
        assert cells[cause]["diff"] == 100.0 and cells[cause]["ci"] == [100.0, 100.0]
        assert cells[cause]["winner"] == "a"
    assert cells["parked_vehicle"]["ci"] is None and cells["parked_vehicle"]["n"] == 0
    assert cells["f1"]["winner"] == "a" and cells["f1"]["diff"] == 100.0
    # false alarms: raist never names an object on the 10 no-agent clips, range always does
    assert cells["false_alarm"]["diff"] == -100.0 and cells["false_alarm"]["winner"] == "a"
    assert cells["false_alarm"]["n"] == 10 and cells["f1"]["n"] == 43
    assert describe_comparison(cmp) == (
        "RAIST (ours) beats Range on Crossing Vehicle (+100.0 [+100.0, +100.0]), Crossing "
        "Pedestrian (+100.0 [+100.0, +100.0]) and Congestion (+100.0 [+100.0, +100.0]) and "
        "cannot be compared on Parked Vehicle (no samples) (mAcc difference in points, paired "
        "95 % bootstrap intervals over 1000 resamples; a win needs an interval that excludes "
        "zero).")
    back = compare_methods(clips, preds, "range", "raist")
    assert back["cells"]["congestion"]["winner"] == "b"
    assert back["cells"]["false_alarm"]["winner"] == "b"
    assert describe_comparison(back, cells=("congestion",)) == (
        "Range loses to RAIST (ours) on Congestion (-100.0 [-100.0, -100.0]) (mAcc difference "
        "in points, paired 95 % bootstrap intervals over 1000 resamples; a win needs an "
        "interval that excludes zero).")
    table = format_comparison(back).splitlines()
    assert table[0] == ("| Cell | range | raist | range − raist [95 % paired interval] | "
                        "Verdict |")
    assert table[2] == ("| Crossing Vehicle (n=10) | 0.0 | 100.0 | -100.0 [-100.0, -100.0] | "
                        "raist beats range |")
    assert table[4] == "| Parked Vehicle (n=0) | – | – | – | no samples |"
    assert table[7] == ("| False alarm (lower is better) (n=10) | 100.0 | 0.0 | "
                        "+100.0 [+100.0, +100.0] | raist beats range |")


def test_a_few_samples_give_no_verdict():
    clips = two_agent_set(per_cause=(9, 1, 0, 10), no_agent=())
    preds = always_right(clips, "a") + always_wrong(clips, "b")
    cmp = compare_methods(clips, preds, "a", "b", resamples=100)
    cells = cmp["cells"]
    assert cells["crossing_vehicle"]["ci"] == [100.0, 100.0]  # 9 clips, every one for a
    assert cells["crossing_vehicle"]["winner"] is None and cells["congestion"]["winner"] == "a"
    assert cells["false_alarm"]["ci"] is None and cells["false_alarm"]["winner"] is None
    assert describe_comparison(cmp) == (
        "a beats b on Congestion (+100.0 [+100.0, +100.0]), has too few samples for a verdict "
        "(fewer than 10) on Crossing Vehicle (+100.0 [+100.0, +100.0], 9 samples) and Crossing "
        "Pedestrian (+100.0 [+100.0, +100.0], 1 sample) and cannot be compared on Parked "
        "Vehicle (no samples) (mAcc difference in points, paired 95 % bootstrap intervals over "
        "100 resamples; a win needs an interval that excludes zero).")
    assert describe_comparison(cmp, cells=("crossing_pedestrian",)).startswith(
        "a has too few samples for a verdict against b (fewer than 10) on Crossing Pedestrian")
    assert "| Crossing Vehicle (n=9) | 100.0 | 0.0 | +100.0 [+100.0, +100.0] | too few samples " \
           "(< 10) |" in format_comparison(cmp)


def test_a_one_clip_margin_ties_and_the_pairing_is_reproducible():
    clips = two_agent_set(per_cause=20)
    a = always_right(clips, "a")
    b = [name(c, "b", 2 if c.clip_id == "congestion-0" else 1 if c.labels.risk_ids else None)
         for c in clips]  # wrong on one congestion clip only
    cmp = compare_methods(clips, a + b, "a", "b", seed=5, resamples=500)
    cell = cmp["cells"]["congestion"]
    assert cell["diff"] == pytest.approx(5.0)
    assert cell["ci"][0] == 0.0 and cell["ci"][1] > 0.0 and cell["winner"] == "tie"
    assert cmp["cells"]["crossing_vehicle"]["ci"] == [0.0, 0.0]
    assert compare_methods(clips, a + b, "a", "b", seed=5, resamples=500) == cmp


def test_unknown_methods_are_named():
    clips = two_agent_set(per_cause=1)
    with pytest.raises(ValueError, match=r"method 'nope' has no prediction.*\['right'\]"):
        compare_methods(clips, always_right(clips), "right", "nope")
    other = always_right(two_agent_set(per_cause=1, no_agent=()), "x")
    for p in other:
        p.clip_id = "elsewhere-" + p.clip_id
    with pytest.raises(ValueError, match="another split"):
        compare_methods(clips, always_right(clips) + other, "right", "x")


def test_seed_means_average_each_side_and_one_run_is_compare_methods():
    from raist.metrics.compare import compare_seed_means

    clips = two_agent_set(per_cause=(10, 11, 0, 12), no_agent=NO_AGENT)
    preds = (always_right(clips, "a/s1") + always_wrong(clips, "a/s2")
             + always_wrong(clips, "b"))
    single = compare_seed_means(clips, preds, ["a/s1"], ["b"], seed=3, resamples=200)
    assert single == compare_methods(clips, preds, "a/s1", "b", seed=3, resamples=200)
    cmp = compare_seed_means(clips, preds, ["a/s1", "a/s2"], ["b"], label_a="a", seed=3,
                             resamples=200)
    assert (cmp["a"], cmp["b"]) == ("a", "b")
    cell = cmp["cells"]["congestion"]  # seeds at 100 and 0 against 0: +50 on every resample
    assert (cell["a"], cell["b"], cell["diff"], cell["ci"]) == (50.0, 0.0, 50.0, [50.0, 50.0])
    assert cell["winner"] == "a" and cmp["cells"]["parked_vehicle"]["a"] is None
    # false alarms: a/s1 never names one on the 10 no-agent clips, a/s2 always, b always
    assert cmp["cells"]["false_alarm"]["a"] == 50.0 and cmp["cells"]["false_alarm"]["diff"] == -50.0
    with pytest.raises(ValueError, match="side b names no run"):
        compare_seed_means(clips, preds, ["a/s1"], [])
    with pytest.raises(ValueError, match="method 'a/s3' has no prediction"):
        compare_seed_means(clips, preds, ["a/s1", "a/s3"], ["b"])
