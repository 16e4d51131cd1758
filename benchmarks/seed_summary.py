"""Mean ± std over training seeds and the learning curve, from standard_comparison's results.

Reads ``OUT/results.json`` of ``benchmarks/standard_comparison.py`` (run names
``<variant>/s<seed>`` and ``<variant>-n<clips>/s<seed>``, or ``<variant>-s<seed>`` in the
files it wrote before it ran through ``raist benchmark``), prints per variant and split the mean
± std over seeds of every cause's mAcc, F1 and false alarm (plain rows and ``@f1`` rows), and
draws ``OUT/learning_curve.png``: test mAcc per cause against the number of training clips, one
line per variant, with the 95 % bootstrap interval of each run as a band.

    python benchmarks/seed_summary.py --out runs/standard --full-clips 2481
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

#: A run's name: ``raist benchmark``'s (``raist-cf-n1000@f1/s1``), or the one of
#: standard_comparison before it ran through ``raist benchmark`` (``raist-cf-n1000-s1@f1``).
RUN = re.compile(r"^(?P<variant>.+?)(?:-n(?P<clips>\d+))?(?:(?P<f1>@f1)?/s(?P<seed>\d+)"
                 r"|-s(?P<old_seed>\d+)(?P<old_f1>@f1)?)$")


def _match(name: str) -> dict[str, str | None] | None:
    """``{"variant", "clips", "seed", "f1"}`` of a run's name, None for other rows."""
    m = RUN.match(name)
    if m is None:
        return None
    return {"variant": m["variant"], "clips": m["clips"], "seed": m["seed"] or m["old_seed"],
            "f1": m["f1"] or m["old_f1"]}


def _split(results: dict[str, Any], split: str) -> dict[str, Any]:
    """One split's evaluation: test is the top level of ``raist benchmark``'s results, val its
    ``validation``; the older files had ``val`` and ``test``."""
    if split in results:
        return results[split]
    return results if split == "test" else results["validation"]


def _cells(method: dict[str, Any]) -> dict[str, float]:
    out = {cause: v for cause, v in method["mAcc"].items() if v is not None}
    out["F1"] = method["f1"]
    out["false alarm"] = method["false_alarm"]
    return out


def seed_table(results: dict[str, Any], split: str) -> str:
    """Markdown rows: variant (and @f1), mean ± std over its full-data seeds, per column."""
    groups: dict[str, list[dict[str, float]]] = defaultdict(list)
    for name, method in _split(results, split)["methods"].items():
        m = _match(name)
        if m is None or m["clips"] is not None:
            continue
        groups[m["variant"] + (m["f1"] or "")].append(_cells(method))
    if not groups:
        return ""
    columns = list(next(iter(groups.values()))[0])
    lines = ["| Variant | seeds | " + " | ".join(columns) + " |",
             "|---|:-:|" + ":-:|" * len(columns)]
    for name, rows in sorted(groups.items()):
        cells = []
        for c in columns:
            values = np.array([r[c] for r in rows if c in r], dtype=np.float64)
            cells.append(f"{values.mean():.1f} ± {values.std(ddof=1):.1f}" if len(values) > 1
                         else f"{values.mean():.1f}")
        lines.append(f"| {name} | {len(rows)} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def learning_curve(results: dict[str, Any], full_clips: int, out: Path) -> str:
    """Plot test mAcc per cause against training clips (seed 1); return the markdown rows."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points: dict[str, dict[int, dict[str, Any]]] = defaultdict(dict)
    for name, method in _split(results, "test")["methods"].items():
        m = _match(name)
        if m is None or m["f1"] or m["seed"] != "1":
            continue
        points[m["variant"]][int(m["clips"]) if m["clips"] else full_clips] = method
    points = {v: p for v, p in points.items() if len(p) > 1}
    if not points:
        return ""
    causes = [c for c, n in _split(results, "test")["n_samples"].items() if n]
    fig, axes = plt.subplots(1, len(causes), figsize=(3.2 * len(causes), 3.2), sharey=True)
    lines = ["| Variant | training clips | " + " | ".join(causes) + " |",
             "|---|:-:|" + ":-:|" * len(causes)]
    for variant, by_size in sorted(points.items()):
        sizes = sorted(by_size)
        for size in sizes:
            row = by_size[size]
            lines.append(f"| {variant} | {size} | " + " | ".join(
                f"{row['mAcc'][c]:.1f} [{row['mAcc_ci'][c][0]:.1f}, {row['mAcc_ci'][c][1]:.1f}]"
                for c in causes) + " |")
        for ax, cause in zip(np.atleast_1d(axes), causes, strict=True):
            ys = [by_size[s]["mAcc"][cause] for s in sizes]
            lo = [by_size[s]["mAcc_ci"][cause][0] for s in sizes]
            hi = [by_size[s]["mAcc_ci"][cause][1] for s in sizes]
            (line,) = ax.plot(sizes, ys, marker="o", label=variant)
            ax.fill_between(sizes, lo, hi, alpha=0.15, color=line.get_color())
            ax.set_title(cause.replace("_", " "), fontsize=9)
            ax.set_xscale("log")
            ax.set_xlabel("training clips")
            ax.grid(alpha=0.3)
    np.atleast_1d(axes)[0].set_ylabel("test mAcc (%)")
    np.atleast_1d(axes)[-1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Print the tables (module docstring) and draw the learning curve."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, required=True, help="standard_comparison's folder")
    p.add_argument("--full-clips", type=int, required=True,
                   help="training clips of the runs without -n<clips>")
    args = p.parse_args(argv)
    results = json.loads((args.out / "results.json").read_text())
    for split in ("val", "test"):
        print(f"## {split}: mean ± std over training seeds\n\n{seed_table(results, split)}\n")
    curve = learning_curve(results, args.full_clips, args.out / "learning_curve.png")
    if curve:
        print(f"## test mAcc against training clips (seed 1)\n\n{curve}\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
