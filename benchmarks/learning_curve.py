"""A learning curve from `raist benchmark` runs that differ only in `--train-clips`.

Reads each run's ``results.json`` and plots, per cause, the test mAcc of a few runs (e.g.
``raist/s1`` and ``raist-paper/s1``) against the number of training clips, with the 95 %
bootstrap interval of each point; prints the table in markdown.

    python benchmarks/learning_curve.py --out docs/img/learning_curve_head.png \
        --point 500=runs/lc-500 --point 1000=runs/lc-1000 --point 2481=runs/benchmark \
        --runs raist/s1 raist-paper/s1
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

CAUSES = ("crossing_vehicle", "crossing_pedestrian", "parked_vehicle", "congestion")


def _point(text: str) -> tuple[int, Path]:
    clips, sep, folder = text.partition("=")
    if not sep or not clips.isdigit():
        raise argparse.ArgumentTypeError(f"expected CLIPS=BENCHMARK_FOLDER, got {text!r}")
    return int(clips), Path(folder)


def main(argv: list[str] | None = None) -> int:
    """Plot the curve and print its table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--point", type=_point, action="append", required=True,
                        metavar="CLIPS=FOLDER", help="a benchmark run and its training clips")
    parser.add_argument("--runs", nargs="+", required=True,
                        help="entries of results.json to plot, e.g. raist/s1")
    parser.add_argument("--out", type=Path, required=True, help="the PNG to write")
    args = parser.parse_args(argv)

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = sorted(args.point)
    table = ["| Run | training clips | " + " | ".join(CAUSES) + " |",
             "|---|:-:|" + ":-:|" * len(CAUSES)]
    curves: dict[str, list[tuple[int, dict[str, float], dict[str, list[float]]]]] = {}
    for clips, folder in points:
        methods = json.loads((folder / "results.json").read_text())["methods"]
        for run in args.runs:
            if run not in methods:
                print(f"{folder}/results.json has no entry {run!r}", file=sys.stderr)
                return 2
            m = methods[run]
            curves.setdefault(run, []).append((clips, m["mAcc"], m["mAcc_ci"]))
            cells = [f"{m['mAcc'][c]:.1f} [{m['mAcc_ci'][c][0]:.1f}, {m['mAcc_ci'][c][1]:.1f}]"
                     for c in CAUSES]
            table.append(f"| {run} | {clips} | " + " | ".join(cells) + " |")
    fig, axes = plt.subplots(1, len(CAUSES), figsize=(4 * len(CAUSES), 3.4), sharey=True)
    for ax, cause in zip(axes, CAUSES, strict=True):
        for run, rows in curves.items():
            x = [r[0] for r in rows]
            y = [r[1][cause] for r in rows]
            lo = [r[1][cause] - r[2][cause][0] for r in rows]
            hi = [r[2][cause][1] - r[1][cause] for r in rows]
            ax.errorbar(x, y, yerr=[lo, hi], marker="o", capsize=3, label=run)
        ax.set_xscale("log")
        ax.set_title(cause.replace("_", " "))
        ax.set_xlabel("training clips")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("test mAcc (%)")
    axes[0].legend(fontsize=8)
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print("\n".join(table))
    return 0


if __name__ == "__main__":
    sys.exit(main())
