"""Fault injection: `raist simulate` killed with SIGKILL at random moments, then resumed.

Usage:
    .venv/bin/python benchmarks/fault_simulate_kill.py --kills 20 --clips 40 --workers 2

Makes one dataset without interruption (the reference), then the same dataset into a second
folder, killing the whole run (its process group: the parent, the simulation workers and their
forks, the render servers) with SIGKILL ``--kills`` times, each time starting it again on the
same folder; a last start runs to the end. Every third kill comes early, a random 0.1-3 s after
the start (while the run starts up, builds networks, starts SUMO); the others come a random
0-2 s after the run has appended its first manifest row, so that every start makes progress and
the kills fall all along the run. Then it compares every file
of the two folders byte for byte and prints what it found as JSON:

- ``identical``: the dataset files (``dataset.json``, the manifest, ``splits.json``, every clip)
  that are byte-identical to the reference's; ``different`` and ``missing`` list the others.
- ``networks``: the cached SUMO networks compared from their ``<net>`` element on (netconvert's
  header comment holds the time it ran and the paths of its temporary input files); the
  ``.info.pkl`` caches beside them hold their absolute path and are not compared.
- ``leftover_temporary``: ``.<name>.*.tmp`` files that killed atomic writes left behind (no
  reader takes them for data).
- per kill: its kind, the seconds from the start, how many manifest rows the folder had before
  and after that start, and how many clip files (a clip is saved before its manifest row, and
  rows are appended in index order, so files beyond the rows are work the next start redoes).

Rendering is on at a tiny size (64 x 36 pixels), so clips hold frames, depth and instance maps.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SRC = str(Path(__file__).resolve().parents[1] / "src")


def _config(out: str, clips: int, workers: int, seed: int) -> dict[str, Any]:
    return {"out": out, "clips": clips, "seed": seed, "workers": workers, "render": True,
            "width": 64, "height": 36, "families": ["grid_small"], "networks_per_family": 2}


def _child(config: str) -> None:
    """Run one simulation (the process that the benchmark kills)."""
    from raist.sim.config import SimConfig
    from raist.sim.generate import generate_dataset

    cfg = json.loads(config)
    generate_dataset(SimConfig(**{**cfg, "families": tuple(cfg["families"])}), progress=False)


def _start(cfg: dict[str, Any]) -> subprocess.Popen[bytes]:
    env = {**os.environ, "PYTHONPATH": SRC, "OMP_NUM_THREADS": "1"}
    return subprocess.Popen([sys.executable, __file__, "--child", json.dumps(cfg)], env=env,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)


def _wait(proc: subprocess.Popen[bytes], seconds: float) -> bool:
    """Whether ``proc`` ended within ``seconds``."""
    try:
        proc.wait(timeout=seconds)
        return True
    except subprocess.TimeoutExpired:
        return False


def _rows(out: Path) -> int:
    manifest = out / "manifest.jsonl"
    return manifest.read_bytes().count(b"\n") if manifest.is_file() else 0


def _files(root: Path) -> dict[str, Path]:
    return {str(p.relative_to(root)): p for p in sorted(root.rglob("*")) if p.is_file()}


def _net_body(data: bytes) -> bytes:
    """A net file from its ``<net`` element on: netconvert's header holds the time it ran and
    the paths of its (temporary) input files."""
    start = data.find(b"<net ")
    return data[start:] if start >= 0 else data


def compare(ref: Path, run: Path) -> dict[str, Any]:
    """Byte comparison of the two dataset folders (see the module docstring)."""
    a, b = _files(ref), _files(run)
    temporary = sorted(k for k in b if re.search(r"(^|/)\.[^/]*\.tmp$", k)
                       or re.search(r"(^|/)\.[^/]*\.\d+\.(nod|edg|con|net)\.xml$", k))
    out: dict[str, Any] = {"identical": 0, "different": [], "missing": [], "extra": [],
                           "networks_identical": 0, "networks_different": [],
                           "leftover_temporary": temporary}
    for name, path in a.items():
        if name.endswith(".info.pkl"):
            continue
        if name not in b:
            out["missing"].append(name)
        elif name.startswith("networks/"):
            same = _net_body(path.read_bytes()) == _net_body(b[name].read_bytes())
            out["networks_identical" if same else "networks_different"] = (
                out["networks_identical"] + 1 if same else [*out["networks_different"], name])
        elif path.read_bytes() == b[name].read_bytes():
            out["identical"] += 1
        else:
            out["different"].append(name)
    out["extra"] = sorted(k for k in set(b) - set(a) if k not in temporary)
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=20, help="SIGKILLs to inject (default 20)")
    parser.add_argument("--clips", type=int, default=40, help="clips in the dataset")
    parser.add_argument("--workers", type=int, default=2, help="simulation processes")
    parser.add_argument("--seed", type=int, default=5, help="master seed of the dataset")
    parser.add_argument("--kill-seed", type=int, default=0, help="seed of the kill delays")
    parser.add_argument("--out", default=None, help="keep the two folders here (default: tmp)")
    parser.add_argument("--child", default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child is not None:
        _child(args.child)
        return 0
    import random

    base = Path(args.out or tempfile.mkdtemp(prefix="fault_sim_"))
    ref, run = base / "reference", base / "killed"
    t0 = time.perf_counter()
    proc = _start(_config(str(ref), args.clips, args.workers, args.seed))
    _, err = proc.communicate()
    if proc.returncode != 0:
        print(err.decode()[-2000:], file=sys.stderr)
        return 1
    reference_s = time.perf_counter() - t0
    rng = random.Random(args.kill_seed)
    kills = []
    t1 = time.perf_counter()
    for k in range(args.kills):
        before = _rows(run)
        early = k % 3 == 0
        start = time.time()
        proc = _start(_config(str(run), args.clips, args.workers, args.seed))
        if early:
            finished = _wait(proc, rng.uniform(0.1, 3.0))
        else:  # after the first manifest row this start appends
            while (proc.poll() is None and time.time() - start < 2 * reference_s + 30
                   and _rows(run) <= before):
                time.sleep(0.05)
            finished = _wait(proc, rng.uniform(0.0, 2.0))
        if not finished:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        kills.append({"kind": "early" if early else "after a row",
                      "seconds": round(time.time() - start, 2), "rows_before": before,
                      "rows_after": _rows(run),
                      "clip_files_after": len(list((run / "clips").glob("*.npz"))),
                      "finished_before_kill": finished})
    proc = _start(_config(str(run), args.clips, args.workers, args.seed))
    _, err = proc.communicate()
    if proc.returncode != 0:
        print(err.decode()[-2000:], file=sys.stderr)
        return 1
    report = {
        "clips": args.clips, "workers": args.workers, "kills": kills,
        "kills_that_interrupted_a_run": sum(not k["finished_before_kill"] for k in kills),
        "reference_seconds": round(reference_s, 1),
        "killed_and_resumed_seconds": round(time.perf_counter() - t1, 1),
        **compare(ref, run), "folders": str(base),
    }
    print(json.dumps(report, indent=1))
    ok = not (report["different"] or report["missing"] or report["extra"]
              or report["networks_different"])
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
