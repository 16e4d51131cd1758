import numpy as np
import pytest

from raist.data.clip import Labels
from raist.risk.predictions import RiskPrediction
from raist.risk.threshold import choose_delta, with_threshold
from tests.conftest import make_clip


def _pred(clip_id, p_stop, risk_id):
    return RiskPrediction(clip_id, "raist", fired=True, p_stop=p_stop, scores={risk_id: 0.9},
                          risk_id=risk_id, risk_box=(0.0, 0.0, 1.0, 1.0), key_frame=4)


def test_with_threshold_re_decides_firing():
    p = _pred("a", 0.3, 10)
    low, high = with_threshold([p], 0.2)[0], with_threshold([p], 0.5)[0]
    assert low.fired and low.risk_id == 10
    assert not high.fired and high.risk_id is None and high.risk_box is None
    assert high.scores == p.scores  # the scores stay
    with pytest.raises(ValueError, match="higher delta"):
        with_threshold([RiskPrediction("b", "raist", fired=False, p_stop=0.1, scores={1: 0.2})],
                       0.0)


def test_choose_delta_maximises_f1():
    stop = make_clip("stop", num_agents=2, seed=0)  # Stop, risk object 10
    go = make_clip("go", num_agents=2, seed=1)
    go.labels = Labels(np.zeros(go.num_frames, np.int64))
    preds = [_pred("stop", 0.6, 10), _pred("go", 0.4, 11)]
    delta, f1 = choose_delta([stop, go], preds)
    # delta <= 0.40: the Go clip fires too (precision 1/2, F1 2/3); delta > 0.60: nothing fires
    assert delta == pytest.approx(0.45)
    assert f1 == pytest.approx(100.0)
