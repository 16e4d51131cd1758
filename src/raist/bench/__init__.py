"""raist.bench: the comparison of record, ``raist benchmark`` (the paper's Table I in one harness).

Every method of ``raist.methods.METHODS`` and every ablation of RAIST (``ABLATIONS``), trained
with the same budget on the same features for several seeds, identified on the validation and
test splits, thresholds chosen on validation, test evaluated once; one table with the mean ±
std over seeds and bootstrap intervals, paired comparisons against RAIST, one plot per cause.

- ``config``: ``BenchmarkConfig``, the ablations, the rows and runs, the ``raist train`` flags;
- ``train``: the trainings, one process each, several at once, resumable;
- ``predict``: every run's predictions at delta = 0;
- ``aggregate``: thresholds, evaluation, the seed means and comparisons;
- ``report``: ``results.md`` and the plots;
- ``run``: ``run_benchmark``, all of it.
"""

from typing import Any

from raist.bench.config import ABLATIONS, QUICK, BenchmarkConfig
from raist.bench.train import BenchmarkError

__all__ = ["ABLATIONS", "QUICK", "BenchmarkConfig", "BenchmarkError", "run_benchmark"]


def __getattr__(name: str) -> Any:
    """``run_benchmark``, imported on first use (it imports torch; the CLI's help does not)."""
    if name == "run_benchmark":
        from raist.bench.run import run_benchmark

        return run_benchmark
    raise AttributeError(f"module 'raist.bench' has no attribute {name!r}")
