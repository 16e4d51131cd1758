"""Plots of a run: loss curves (the paper's Fig. 3), mAcc against the IoU threshold, per cause.

``plot_methods_for_cause`` draws one cause across the methods of ``raist benchmark``.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from raist.io import atomic_write  # noqa: E402

MetricsFiles = str | os.PathLike[str] | Sequence[str | os.PathLike[str]]


def read_epoch_metrics(metrics_csv: MetricsFiles) -> dict[str, dict[int, float]]:
    """Per-epoch values of each column of Lightning ``metrics.csv`` files.

    Several files (the fits of a resumed run, in order) are merged; later files win.

    Returns:
        ``{column: {epoch: value}}`` for every numeric column except ``epoch`` and ``step``.
    """
    paths = ([Path(metrics_csv)] if isinstance(metrics_csv, str | os.PathLike)
             else [Path(p) for p in metrics_csv])
    out: dict[str, dict[int, float]] = defaultdict(dict)
    for path in paths:
        if not path.is_file():
            raise FileNotFoundError(f"metrics file {path} does not exist; was the run trained?")
        with path.open(newline="") as handle:
            for row in csv.DictReader(handle):
                if not row.get("epoch"):
                    continue
                epoch = int(float(row["epoch"]))
                for key, value in row.items():
                    if key in ("epoch", "step") or value in ("", None):
                        continue
                    out[key][epoch] = float(value)
    return dict(out)


def fit_logs(run: str | os.PathLike[str]) -> list[Path]:
    """The ``metrics.csv`` of every fit of a run folder (``logs/fit-K``), in the order of K.

    A resumed run logs each session as the next ``fit-K``, and ``read_epoch_metrics`` lets the
    later files win; sorted as text, ``fit-10`` would come before ``fit-2``.
    """
    found = []
    for path in Path(run, "logs").glob("fit-*/metrics.csv"):
        number = path.parent.name.removeprefix("fit-")
        if number.isdigit():
            found.append((int(number), path))
    return [path for _, path in sorted(found)]


def _save(fig: plt.Figure, path: str | os.PathLike[str]) -> None:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120, bbox_inches="tight")
    plt.close(fig)
    with atomic_write(path) as handle:
        handle.write(buffer.getvalue())


def plot_loss_curves(metrics_csv: MetricsFiles, out: str | os.PathLike[str]) -> None:
    """Training and validation loss per epoch, side by side (as the paper's Fig. 3)."""
    metrics = read_epoch_metrics(metrics_csv)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    for ax, split in zip(axes, ("train", "val"), strict=True):
        for key, style in ((f"{split}/loss", "-"), (f"{split}/stop_loss", "--"),
                           (f"{split}/goal_loss", ":"), (f"{split}/cause_loss", "-.")):
            series = metrics.get(key)
            if series:
                epochs = sorted(series)
                ax.plot(epochs, [series[e] for e in epochs], style, label=key.split("/")[1])
        ax.set_title("training loss" if split == "train" else "validation loss")
        ax.set_xlabel("epoch")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    _save(fig, out)


def plot_macc_vs_iou(
    curves: Mapping[str, Mapping[str, Mapping[str, float]]], out: str | os.PathLike[str]
) -> None:
    """Accuracy against the IoU threshold, one panel per cause, one line per method.

    Args:
        curves: ``{method: {cause: {"0.50": percent, ...}}}``.
        out: PNG path.
    """
    causes = sorted({c for per in curves.values() for c in per})
    if not causes:
        raise ValueError("no accuracy curves to plot")
    cols = min(4, len(causes))
    rows = math.ceil(len(causes) / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 2.8 * rows), squeeze=False)
    for ax, cause in zip(axes.flat, causes, strict=False):
        for method, per in curves.items():
            if cause in per:
                ths = sorted(per[cause], key=float)
                ax.plot([float(t) for t in ths], [per[cause][t] for t in ths], marker="o",
                        ms=3, label=method)
        ax.set_title(cause.replace("_", " "))
        ax.set_xlabel("IoU threshold")
        ax.set_ylabel("accuracy (%)")
        ax.set_ylim(0, 100)
        ax.grid(alpha=0.3)
    for ax in list(axes.flat)[len(causes):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=8)
    fig.tight_layout()
    _save(fig, out)


def plot_macc_per_cause(results: Mapping[str, Any], out: str | os.PathLike[str]) -> None:
    """Grouped bars of mAcc per cause, one bar per method, its 95 % interval as the error bar.

    A cause without samples is left empty; a cell without an interval has no error bar.

    Args:
        results: ``evaluate_predictions``'s output (``methods``, ``n_samples``).
        out: PNG path.

    Raises:
        ValueError: when ``results`` holds no method.
    """
    from raist.metrics.evaluate import CAUSE_TITLES, METHOD_TITLES

    methods = results["methods"]
    if not methods:
        raise ValueError("plot_macc_per_cause: results['methods'] is empty; evaluate a method")
    causes = list(next(iter(methods.values()))["mAcc"])
    n = results.get("n_samples", {})
    x = np.arange(len(causes), dtype=np.float64)
    width = 0.8 / len(methods)
    fig, ax = plt.subplots(figsize=(max(6.0, 1.9 * len(causes)), 3.6))
    for k, (name, m) in enumerate(methods.items()):
        values = [m["mAcc"].get(c) for c in causes]
        cis = [(m.get("mAcc_ci") or {}).get(c) for c in causes]
        heights = np.array([np.nan if v is None else v for v in values])
        err = np.array([[0.0, 0.0] if v is None or ci is None else [v - ci[0], ci[1] - v]
                        for v, ci in zip(values, cis, strict=True)]).T.clip(0.0)  # (2, causes)
        ax.bar(x - 0.4 + width * (k + 0.5), heights, width, yerr=err, capsize=3,
               label=METHOD_TITLES.get(name, name), error_kw={"elinewidth": 1})
    ax.set_xticks(x, [f"{CAUSE_TITLES.get(c, c)}\n(n = {n.get(c, 0)})" for c in causes])
    ax.set_ylabel("mAcc (%)")
    ax.set_ylim(0, 105)
    ax.grid(axis="y", alpha=0.3)
    ax.set_title("mAcc per cause, 95 % bootstrap intervals", fontsize=10)
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    _save(fig, out)


def plot_methods_for_cause(
    bars: Sequence[tuple[str, float | None, Sequence[float] | None, Sequence[float]]],
    title: str,
    out: str | os.PathLike[str],
) -> None:
    """One horizontal bar per method for one cause: its mean over seeds, interval, each seed.

    Args:
        bars: ``(method title, mean mAcc, 95 % interval [lo, hi] or None, per-seed values)``
            in table order (top to bottom); a method without a value has no bar.
        title: the plot's title (the cause and its sample count).
        out: PNG path.

    Raises:
        ValueError: when ``bars`` is empty.
    """
    if not bars:
        raise ValueError("plot_methods_for_cause: no method to plot; give one bar per method")
    y = np.arange(len(bars), dtype=np.float64)
    means = np.array([np.nan if m is None else m for _, m, _, _ in bars])
    err = np.array([[0.0, 0.0] if m is None or ci is None else [m - ci[0], ci[1] - m]
                    for _, m, ci, _ in bars]).T.clip(0.0)  # (2, methods)
    fig, ax = plt.subplots(figsize=(7.0, 0.9 + 0.32 * len(bars)))
    ax.barh(y, means, 0.7, xerr=err, capsize=3, color="#8fb3d9", error_kw={"elinewidth": 1})
    for k, (_, mean, _, values) in enumerate(bars):
        if len(values) > 1:
            ax.plot(values, np.full(len(values), y[k] + 0.18), "o", ms=3, color="#d9822b")
        if mean is not None:
            ax.text(1.0, y[k], f"{mean:.1f}", va="center", fontsize=7)
    ax.set_yticks(y, [name for name, _, _, _ in bars], fontsize=8)
    ax.invert_yaxis()
    ax.set_xlim(0, 102)
    ax.set_xlabel("mAcc (%): mean over seeds (bar), each seed (dots), 95 % interval")
    ax.grid(axis="x", alpha=0.3)
    ax.set_title(title, fontsize=10)
    _save(fig, out)


def _bin_label(low: float, high: float, unit: str, integer: bool) -> str:
    if integer:
        low_i, high_i = int(math.ceil(low)), int(math.ceil(high)) - 1
        return f"{low_i}" if high_i <= low_i else f"{low_i}-{high_i}"
    return f"{low:g}-{high:g}{unit}"


def plot_macc_by_bins(
    breakdown: Mapping[str, Any],
    out: str | os.PathLike[str],
    *,
    xlabel: str,
    unit: str = "",
    integer: bool = False,
    titles: Mapping[str, str] | None = None,
) -> None:
    """The mAcc per bin of a clip property, one line per method (``raist.metrics.breakdown``).

    Args:
        breakdown: the result of ``macc_by_bins``: ``{"edges", "n", "methods"}``.
        out: PNG path.
        xlabel: what was binned (the axis title).
        unit: appended to the bin labels (e.g. " m").
        integer: the property is a count; bins [a, b) are labelled ``a-(b-1)``.
        titles: display names of the methods.
    """
    edges = list(breakdown["edges"])
    counts = list(breakdown["n"])
    methods = dict(breakdown["methods"])
    if len(edges) < 2 or not methods:
        raise ValueError("no bins or no methods to plot")
    x = list(range(len(edges) - 1))
    labels = [f"{_bin_label(a, b, unit, integer)}\nn={n}"
              for a, b, n in zip(edges, edges[1:], counts, strict=False)]
    fig, ax = plt.subplots(figsize=(1.2 * len(x) + 3.0, 3.4))
    for method, values in methods.items():
        ys = [math.nan if v is None else v for v in values]
        ax.plot(x, ys, marker="o", ms=4, label=(titles or {}).get(method, method))
    ax.set_xticks(x, labels, fontsize=8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("mAcc (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    _save(fig, out)
