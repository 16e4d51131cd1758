from pathlib import Path

import matplotlib.image
import numpy as np
import pytest

from raist.metrics.evaluate import evaluate_predictions
from raist.viz.plots import fit_logs, plot_macc_per_cause, read_epoch_metrics
from tests.metrics.helpers import always_right, always_wrong, name, two_agent_set


def test_macc_per_cause_bars(tmp_path):
    clips = two_agent_set(per_cause=(6, 4, 0, 5))  # no parked vehicle: an empty group
    half = [name(c, "half", 1 + k % 2) for k, c in enumerate(clips)]
    res = evaluate_predictions(clips, always_right(clips, "raist") + always_wrong(clips, "range")
                               + half, resamples=100)
    out = tmp_path / "macc_per_cause.png"
    plot_macc_per_cause(res, out)
    image = matplotlib.image.imread(out)
    assert image.ndim == 3 and image.shape[0] > 100 and image.shape[1] > 300
    assert np.unique(image.reshape(-1, image.shape[-1]), axis=0).shape[0] > 3  # bars drawn
    res["methods"]["half"]["mAcc_ci"] = None  # results without intervals still plot
    plot_macc_per_cause(res, out)
    with pytest.raises(ValueError, match="empty"):
        plot_macc_per_cause({"methods": {}}, out)


def test_fit_logs_come_in_the_order_of_the_fits(tmp_path: Path) -> None:
    # the eleventh session of a resumed run logs fit-10, which re-logs epoch 4 of fit-2
    for k, loss in ((2, 0.9), (10, 0.5), (1, 0.7)):
        folder = tmp_path / "logs" / f"fit-{k}"
        folder.mkdir(parents=True)
        (folder / "metrics.csv").write_text(f"epoch,step,val/loss\n4,10,{loss}\n")
    (tmp_path / "logs" / "fit-x").mkdir()
    (tmp_path / "logs" / "fit-x" / "metrics.csv").write_text("epoch,step,val/loss\n4,10,9.0\n")
    logs = fit_logs(tmp_path)
    assert [p.parent.name for p in logs] == ["fit-1", "fit-2", "fit-10"]
    assert read_epoch_metrics(logs)["val/loss"] == {4: 0.5}
