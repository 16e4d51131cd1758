import io

import pytest

from raist.train.progress import EpochEnd, FitStart, TrainingBar, format_epoch


def test_format_epoch_names_the_run_and_its_metrics():
    event = EpochEnd("seed 2", 2, 25, {"train/loss": 1.23456, "val/stop_loss": 0.5,
                                       "val/macc": 61.25}, 12.34)
    assert format_epoch(event) == ("seed 2 epoch  3/25  train loss 1.235  val stop loss 0.500"
                                   "  val mAcc 61.2 %  (12.3 s)")


def test_training_bar_counts_the_epochs_left_of_every_run():
    out = io.StringIO()
    with TrainingBar(["a", "b"], 3, file=out) as bar:
        bar(FitStart("a", 0, 3))
        bar(FitStart("b", 2, 3))  # resumed: one epoch left
        assert bar.bar.total == 4
        for name, epoch in (("a", 0), ("b", 2), ("a", 1), ("a", 2)):
            bar(EpochEnd(name, epoch, 3, {"val/stop_loss": 0.25}, 1.0))
        assert bar.bar.n == 4
    lines = [line for line in out.getvalue().replace("\r", "\n").splitlines()
             if " epoch " in line and "|" not in line]
    assert lines == [f"{n} epoch {e}/3  val stop loss 0.250  (1.0 s)"
                     for n, e in (("a", 1), ("b", 3), ("a", 2), ("a", 3))]


def test_a_finished_bar_shrinks_to_what_ran_but_not_after_an_error():
    with TrainingBar(["a"], 5, file=io.StringIO()) as bar:
        bar(EpochEnd("a", 0, 5, {}, 1.0))
    assert bar.bar.total == 1
    with pytest.raises(RuntimeError), TrainingBar(["a"], 5, file=io.StringIO()) as broken:
        raise RuntimeError("stop")
    assert broken.bar.total == 5
