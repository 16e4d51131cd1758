import json

import pytest

from raist.risk.predictions import (
    PredictionFormatError,
    RiskGroup,
    RiskPrediction,
    read_predictions,
    write_predictions,
)

FULL = RiskPrediction(
    clip_id="c0", method="raist", fired=True, p_stop=0.75, scores={10: 0.9, 11: 0.1},
    risk_id=10, risk_box=(1.0, 2.0, 30.0, 40.0),
    groups=(RiskGroup((10, 11), 0.95),), key_frame=19, extra={"delta": 0.5},
)


def test_round_trip(tmp_path):
    path = tmp_path / "pred.jsonl"
    empty = RiskPrediction("c1", "raist", fired=False, key_frame=3)
    assert write_predictions(path, [FULL, empty]) == 2
    assert read_predictions(path) == [FULL, empty]
    line = json.loads(path.read_text().splitlines()[0])
    assert line["scores"] == {"10": 0.9, "11": 0.1}
    assert line["groups"] == [{"track_ids": [10, 11], "score": 0.95}]
    assert not list(tmp_path.glob(".*.tmp"))


def test_missing_optional_fields_default(tmp_path):
    path = tmp_path / "p.jsonl"
    path.write_text('{"clip_id": "a", "method": "m", "fired": false}\n\n')
    (p,) = read_predictions(path)
    assert p.risk_id is None and p.scores == {} and p.groups == () and p.key_frame == -1


@pytest.mark.parametrize(
    ("line", "field"),
    [
        ('{"clip_id": "a", "method": "m"}', "fired"),
        ('{"clip_id": "a", "method": "m", "fired": 1}', "fired"),
        ('{"clip_id": "a", "method": "m", "fired": true, "p_stop": 1.5}', "p_stop"),
        ('{"clip_id": "a", "method": "m", "fired": true, "risk_box": [0, 0, 1]}', "risk_box"),
        ('{"clip_id": "a", "method": "m", "fired": true, "risk_box": [5, 0, 1, 1]}', "risk_box"),
        ('{"clip_id": "a", "method": "m", "fired": true, "scores": {"x": 1}}', "scores"),
        ('{"clip_id": "a", "method": "m", "fired": true, "risk_id": "3"}', "risk_id"),
        ('{"clip_id": "a", "method": "m", "fired": true, "risk_id": 3, "scores": {"4": 0.5}}',
         "risk_id"),
        ('{"clip_id": "a", "method": "m", "fired": true, "groups": [{"score": 1}]}', "groups"),
        ('{"clip_id": "", "method": "m", "fired": true}', "clip_id"),
    ],
)
def test_bad_line_names_file_line_and_field(tmp_path, line, field):
    path = tmp_path / "bad.jsonl"
    good = json.dumps(FULL.to_dict())
    path.write_text(good + "\n" + line + "\n")
    with pytest.raises(PredictionFormatError, match=rf"bad\.jsonl:2: field '{field}' expected"):
        read_predictions(path)


def test_a_named_track_without_scores_is_read():
    line = {"clip_id": "a", "method": "m", "fired": True, "risk_id": 3}
    assert RiskPrediction.from_dict(line).risk_id == 3
    named = RiskPrediction.from_dict({**line, "scores": {"4": 0.2, "3": 0.1}})
    assert named.risk_id == 3 and named.scores == {4: 0.2, 3: 0.1}


def test_invalid_json_and_duplicates(tmp_path):
    path = tmp_path / "bad.jsonl"
    path.write_text('{"clip_id": "a", "method": "m", "fired": true\n')
    with pytest.raises(PredictionFormatError, match=r"bad\.jsonl:1: not valid JSON"):
        read_predictions(path)
    good = json.dumps(FULL.to_dict())
    path.write_text(good + "\n" + good + "\n")
    with pytest.raises(PredictionFormatError, match=r"bad\.jsonl:2: .*already predicted at line 1"):
        read_predictions(path)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        read_predictions(tmp_path / "none.jsonl")


@pytest.mark.parametrize(
    ("value", "field"),
    [('"scores": false', "scores"), ('"scores": []', "scores"), ('"scores": 0', "scores"),
     ('"groups": 0', "groups"), ('"groups": {}', "groups"), ('"groups": false', "groups")],
)
def test_a_field_of_the_wrong_type_is_refused_even_when_empty(tmp_path, value, field):
    path = tmp_path / "bad.jsonl"
    path.write_text('{"clip_id": "a", "method": "m", "fired": true, ' + value + "}\n")
    with pytest.raises(PredictionFormatError, match=rf"bad\.jsonl:1: field '{field}' expected"):
        read_predictions(path)


@pytest.mark.parametrize(
    ("record", "field"),
    [
        (RiskPrediction("c1", "m", True, p_stop=float("nan")), "p_stop"),  # a diverged model
        (RiskPrediction("c1", "m", True, scores={3: float("nan")}, risk_id=3), "scores"),
        (RiskPrediction("c1", "m", True, p_stop=1.5), "p_stop"),
        (RiskPrediction("c1", "m", True, scores={3: 0.5}, risk_id=4), "risk_id"),
        (RiskPrediction("c1", "m", True, risk_box=(10.0, 0.0, 5.0, 5.0)), "risk_box"),
    ],
)
def test_a_record_that_cannot_be_read_back_is_not_written(tmp_path, record, field):
    path = tmp_path / "pred.jsonl"
    with pytest.raises(PredictionFormatError,
                       match=rf"record 2 \(clip 'c1', method 'm'\): field '{field}' expected"):
        write_predictions(path, [FULL, record])
    assert not path.exists() and not list(tmp_path.iterdir())


def test_a_clip_written_twice_and_a_non_json_extra_are_named(tmp_path):
    path = tmp_path / "pred.jsonl"
    again = RiskPrediction("c0", "raist", fired=False)
    with pytest.raises(PredictionFormatError, match=r"record 2 \(clip 'c0', method 'raist'\): "
                                                    r"already given as record 1"):
        write_predictions(path, [FULL, again])
    odd = RiskPrediction("c1", "raist", fired=False, extra={"delta": float("inf")})
    with pytest.raises(PredictionFormatError, match=r"record 2 \(clip 'c1', .*not JSON"):
        write_predictions(path, [FULL, odd])
    assert not path.exists()
    assert write_predictions(path, [FULL, RiskPrediction("c0", "range", fired=False)]) == 2


def test_an_extra_field_may_not_overwrite_a_field_of_the_record(tmp_path):
    odd = RiskPrediction("c1", "raist", fired=False, extra={"fired": True, "delta": 0.5})
    with pytest.raises(ValueError, match=r"extra fields \['fired'\] would overwrite"):
        write_predictions(tmp_path / "pred.jsonl", [odd])
    assert not (tmp_path / "pred.jsonl").exists()
