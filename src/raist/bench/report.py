"""``OUT/results.md`` and the plots of ``raist benchmark``, from its results dictionary.

The markdown holds the paper's Table I layout twice (every clip fires; the validation-F1
thresholds): rows = methods and ablations, one column per cause's mAcc, then F1 and false
alarm, each cell ``mean ± std [lo, hi]`` over the seeds (``raist.bench.aggregate``), then each
method's training time and identification time per clip. Then the paired comparisons of RAIST
against each other row, the validation table where the thresholds were chosen, how it was
made, and one bar chart per cause (``macc_<cause>.png``).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from raist.bench.aggregate import row_label
from raist.data.vocab import AGENT_CAUSES
from raist.metrics.compare import describe_comparison
from raist.metrics.evaluate import CAUSE_TITLES


def _cell(c: dict[str, Any]) -> str:
    """``61.2 ± 3.1 [55.0, 67.3]``; ``–`` where undefined."""
    if c["mean"] is None:
        return "–"
    text = f"{c['mean']:.1f}" + ("" if c["std"] is None else f" ± {c['std']:.1f}")
    return text + ("" if c.get("ci") is None else f" [{c['ci'][0]:.1f}, {c['ci'][1]:.1f}]")


def _duration(c: dict[str, Any]) -> str:
    """Seconds as ``42 s`` / ``12.3 min`` / ``1.20 h``, with the std over seeds."""
    if c["mean"] is None:
        return "–"
    mean, std = c["mean"], c["std"]
    scale, unit, digits = ((1.0, "s", 0) if mean < 120 else (60.0, "min", 1) if mean < 7200
                           else (3600.0, "h", 2))
    text = f"{mean / scale:.{digits}f}"
    return text + ("" if std is None else f" ± {std / scale:.{digits}f}") + f" {unit}"


def _per_clip(c: dict[str, Any]) -> str:
    if c["mean"] is None:
        return "–"
    return f"{c['mean']:.1f}" + ("" if c["std"] is None else f" ± {c['std']:.1f}") + " ms"


def _table(aggregate: dict[str, Any], keys: Sequence[str], n_samples: dict[str, int],
           n_no_risk: int, extra: dict[str, tuple[str, dict[str, str]]]) -> str:
    """One markdown table: rows ``keys`` of ``aggregate``, the extra columns ``extra``."""
    header = ["Method", *(CAUSE_TITLES[c] for c in AGENT_CAUSES), "F1 (%)", "False alarm (%)",
              *(title for title, _ in extra.values())]
    lines = ["| " + " | ".join(header) + " |",
             "|---|" + "|".join([":-:"] * (len(header) - 1)) + "|"]
    for key in keys:
        a = aggregate[key]
        cells = [row_label(a),
                 *(_cell(a["mAcc"][c]) for c in AGENT_CAUSES), _cell(a["f1"]),
                 _cell(a["false_alarm"]), *(values.get(key, "–") for _, values in extra.values())]
        lines.append("| " + " | ".join(cells) + " |")
    lines.append("| " + " | ".join(["*n samples*", *(str(n_samples[c]) for c in AGENT_CAUSES),
                                    "", str(n_no_risk)] + [""] * len(extra)) + " |")
    return "\n".join(lines) + "\n"


def _family_table(by_family: dict[str, Any]) -> str:
    """Rows: each family's methods; cells: seed-mean test mAcc (Table I's rule)."""
    header = ["Family", "Method", *(CAUSE_TITLES[c] for c in AGENT_CAUSES)]
    lines = ["| " + " | ".join(header) + " |",
             "|---|---|" + "|".join([":-:"] * len(AGENT_CAUSES)) + "|"]
    for family in by_family["families"]:
        for k, row in enumerate(by_family["rows"].values()):
            cells = ["–" if row["mAcc"][family][c] is None else f"{row['mAcc'][family][c]:.1f}"
                     for c in AGENT_CAUSES]
            lines.append("| " + " | ".join([family if k == 0 else "", row["title"], *cells])
                         + " |")
        counts = by_family["n_samples"][family]
        lines.append("| " + " | ".join(["", "*n samples*", *(str(counts[c]) for c in
                                                             AGENT_CAUSES)]) + " |")
    return "\n".join(lines) + "\n"


def _thresholds(aggregate: dict[str, Any], thresholds: dict[str, Any]) -> dict[str, str]:
    out = {}
    for key, a in aggregate.items():
        if a["rule"] != "every clip":
            base = [r.replace("@f1", "") for r in a["runs"]]
            out[key] = ", ".join(
                f"{thresholds[r]['delta']:.2f} / {thresholds[r]['epsilon']:.2f} / "
                f"{thresholds[r].get('tau', 0.0):.2f}" for r in base
                if "delta" in thresholds.get(r, {}))
    return out


def _cap(max_false_alarm: float | None) -> str:
    """The false-alarm cap of the thresholds, in words ('' without one)."""
    if max_false_alarm is None:
        return ""
    return (f" among the thresholds with at most {max_false_alarm:g} % false alarms there "
            "(where none gets there, the one with the fewest)")


def _head_weights(thresholds: dict[str, Any]) -> str:
    """The sentence on the blends chosen for the runs with a removal head ('' without)."""
    chosen = [f"{name} {t['head_weight']:.2f}" for name, t in thresholds.items()
              if "head_weight" in t]
    if not chosen:
        return ""
    return ("Runs with a removal head score s_i = (1 - w) P(Go | clip without i) + "
            "w (P(Go) + P(Stop) f_i), w chosen for the best validation mean mAcc at delta = 0 "
            "(`raist.risk.threshold.choose_head_weight`): " + ", ".join(chosen) + ".\n")


def machine() -> str:
    """The machine, in words: CPU cores, and the GPU where torch sees one."""
    import torch

    gpu = (f", GPU {torch.cuda.get_device_name(0)}" if torch.cuda.is_available()
           else ", no GPU")
    return f"{os.cpu_count()} CPU cores{gpu}"


def results_markdown(results: dict[str, Any], info: dict[str, Any]) -> str:
    """The whole ``results.md`` (see the module docstring).

    Args:
        results: ``raist.bench.aggregate.evaluate_benchmark``'s output with ``"timing"``:
            ``{row key: {"train_s": cell, "identify_ms": cell}}``.
        info: ``{"command", "machine", "data", "settings", "notes": [str], "plots": [file]}``.
    """
    agg, timing = results["aggregate"], results["timing"]
    every = [k for k, a in agg.items() if a["rule"] == "every clip"]
    at_f1 = [k for k, a in agg.items() if a["rule"] != "every clip"]
    extra = {"train": ("Training", {k: _duration(t["train_s"]) for k, t in timing.items()}),
             "identify": ("Identification / clip",
                          {k: _per_clip(t["identify_ms"]) for k, t in timing.items()})}
    n, n_no = results["n_samples"], results["n_no_risk"]
    boot = results["bootstrap"]
    parts = [
        "# Methods and ablations on the simulated benchmark\n",
        f"Made by `{info['command']}` ({info['machine']}). Test split of `{info['data']}`: "
        f"{results['n_clips']} clips, never seen in training nor in any choice. "
        f"{info['settings']}\n",
        f"Each cell: mean ± std over the seeds (std: ddof 1; one run for methods that do "
        f"not depend on the seed), then [lo, hi], the 95 % bootstrap interval of that mean "
        f"({boot['resamples']} resamples of the test clips, stratified by cause, seed "
        f"{boot['seed']}, one draw for all seeds). mAcc (%): mean accuracy over IoU thresholds "
        "0.50:0.05:0.95 per cause (no firing = wrong); F1 over (clip, agent) pairs; false alarm "
        "= clips whose label blames no agent (Go, sign, red light) where the method named one. "
        "Training: wall time of each network's `raist train` process (mean over seeds); "
        "identification: the test split's identification time over its clips, one torch "
        "thread.\n",
        "## Table I: every clip fires (delta = 0)\n",
        "mAcc never penalises firing, so this rule compares which object each method names; "
        "the false-alarm column shows what firing everywhere costs.\n",
        _table(agg, every, n, n_no, extra),
    ]
    if _head_weights(results.get("thresholds", {})):
        parts.append(_head_weights(results["thresholds"]))
    if results.get("by_family"):
        parts += ["## Table I per network family (test)\n",
                  "Each cell: the mean over the seeds of the row's test mAcc on the clips of one "
                  "network family, every clip firing, without intervals (see the sample counts). "
                  "A family that no training or validation clip uses (the standard preset's "
                  "`suburb`) shows what the validation split cannot.\n",
                  _family_table(results["by_family"])]
    if at_f1:
        thresholds = _thresholds(agg, results["thresholds"])
        parts += ["## At the thresholds chosen on validation F1"
                  + (f" (at most {results['max_false_alarm']:g} % false alarms)"
                     if results.get("max_false_alarm") is not None else "") + "\n",
                  "Each run's delta, epsilon (the least rise of P(Go) under removal that "
                  "names an object; 0 for methods without removal scores) and tau (the least "
                  "probability that its cause head gives the agent causes, below which it "
                  "names nobody: a stop at a sign or a red light; 0 for methods without a "
                  "cause head) are chosen for the best F1 on the validation split"
                  + _cap(results.get("max_false_alarm")) + ", then applied to test.\n",
                  _table(agg, at_f1, n, n_no,
                         {"thr": ("delta / epsilon / tau per seed", thresholds)})]
    comparisons = results.get("comparisons") or {}
    if comparisons:
        parts.append("## Paired comparisons on test\n")
        for cmp in comparisons.values():
            cells = AGENT_CAUSES if cmp["rule"] == "every clip" else ("f1", "false_alarm")
            parts.append("- " + describe_comparison(cmp, cells))
        parts.append("")
    val = results["validation"]
    parts += ["## Validation (delta = 0), where the thresholds were chosen\n",
              _table(val["aggregate"], list(val["aggregate"]), val["n_samples"],
                     val["n_no_risk"], {})]
    if info["notes"]:
        parts += ["## Notes\n", "\n".join(f"- {note}" for note in info["notes"]) + "\n"]
    if info["plots"]:
        parts += ["## mAcc per cause\n",
                  "\n".join(f"![{name}]({name})" for name in info["plots"]) + "\n"]
    return "\n".join(parts)


def plot_causes(results: dict[str, Any], out: Path) -> list[str]:
    """One bar chart per cause across the rows of Table I (every clip fires); the files."""
    from raist.viz.plots import plot_methods_for_cause

    agg = results["aggregate"]
    rows = [a for a in agg.values() if a["rule"] == "every clip"]
    files = []
    for cause in AGENT_CAUSES:
        bars = [(a["title"], a["mAcc"][cause]["mean"], a["mAcc"][cause]["ci"],
                 [v for v in a["mAcc"][cause]["values"] if v is not None]) for a in rows]
        if all(mean is None for _, mean, _, _ in bars):
            continue  # no sample of this cause
        name = f"macc_{cause}.png"
        plot_methods_for_cause(
            bars, f"{CAUSE_TITLES[cause]} (n = {results['n_samples'][cause]})", out / name)
        files.append(name)
    return files
