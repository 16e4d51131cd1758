"""Wall time of ``raist demo`` per stage, and of ``make demo`` from a fresh clone.

Runs the demo in its own process, as a user would, into a new temporary folder, then reads the
stage times the demo writes (``OUT/timings.json``: simulate, features, train, identify,
evaluate, pictures) and prints them as a markdown table with the total wall time, the CPU time
of the demo's processes and the machine's load average (a shared machine inflates the wall
time; the CPU time says by how much).

    .venv/bin/python benchmarks/bench_demo.py --quick          # raist demo --quick
    .venv/bin/python benchmarks/bench_demo.py                  # raist demo
    .venv/bin/python benchmarks/bench_demo.py --fresh-clone    # git clone + make demo

``--fresh-clone`` clones the repository's committed HEAD into the temporary folder and times
``make demo`` there: the virtual environment is created and the pinned dependencies are
installed (pip's cache, if any, is used) before the demo runs; the venv's share is the total
minus the stages.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
STAGES = ("simulate", "features", "train", "identify", "evaluate", "pictures")


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run(command: list[str], cwd: Path, env: dict[str, str], log: Path) -> tuple[float, float]:
    """Run ``command``; returns (wall s, CPU s of it and its children). Output goes to ``log``."""
    cpu, start = _children_cpu(), time.perf_counter()
    with log.open("w") as handle:
        done = subprocess.run(command, cwd=cwd, env=env, stdout=handle, stderr=subprocess.STDOUT)
    wall = time.perf_counter() - start
    if done.returncode != 0:
        sys.exit(f"{' '.join(command)} failed ({done.returncode}); see {log}")
    return wall, _children_cpu() - cpu


def table(timings: dict[str, float], wall: float, cpu: float, label: str) -> str:
    """The stage times as markdown rows."""
    rows = ["| stage | wall (s) | share |", "|---|---:|---:|"]
    for stage in STAGES:
        if stage in timings:
            rows.append(f"| {stage} | {timings[stage]:.1f} | {timings[stage] / wall:.0%} |")
    rest = wall - sum(timings.values())
    rows.append(f"| {label} | {rest:.1f} | {rest / wall:.0%} |")
    rows.append(f"| **total** | **{wall:.1f}** ({wall / 60:.1f} min) | |")
    rows.append(f"| CPU time of all processes | {cpu:.1f} | {cpu / wall:.2f} cores busy |")
    return "\n".join(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="time raist demo --quick")
    parser.add_argument("--fresh-clone", action="store_true",
                        help="time make demo in a fresh clone (venv included)")
    parser.add_argument("--keep", default=None,
                        help="work in this folder (kept) instead of a temporary one")
    args = parser.parse_args()
    work = Path(args.keep or tempfile.mkdtemp(prefix="bench-demo-"))
    work.mkdir(parents=True, exist_ok=True)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "OMP_NUM_THREADS")}
    load_before = os.getloadavg()[0]
    if args.fresh_clone:
        clone = work / "raist"
        subprocess.run(["git", "clone", "--quiet", str(ROOT), str(clone)], check=True)
        make = ["make", "demo"] if not args.quick else ["make", "demo", "DEMO_ARGS=--quick"]
        wall, cpu = run(make, clone, env, work / "make-demo.log")
        out = clone / "runs" / "demo"
        label, what = "venv and imports", f"`make demo` in a fresh clone of {clone}"
    else:
        out = work / "demo"
        src = str(ROOT / "src")
        env["PYTHONPATH"] = src
        command = [sys.executable, "-c", "import sys; from raist.cli import main; "
                   "sys.exit(main())", "demo", "--out", str(out)]
        if args.quick:
            command.append("--quick")
        wall, cpu = run(command, ROOT, env, work / "demo.log")
        label, what = "imports and start-up", f"`raist demo{' --quick' if args.quick else ''}`"
    timings = json.loads((out / "timings.json").read_text())
    print(f"{what}: {os.cpu_count()} CPUs, load average {load_before:.1f} before and "
          f"{os.getloadavg()[0]:.1f} after; log in {work}")
    print(table(timings, wall, cpu, label))


if __name__ == "__main__":
    main()
