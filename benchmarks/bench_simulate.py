"""Throughput of `raist simulate`: rendered, labelled clips per minute, and where the time goes.

Usage:
    .venv/bin/python benchmarks/bench_simulate.py --clips 300 --workers 2 --breakdown 40
    .venv/bin/python benchmarks/bench_simulate.py --clips 300 --baseline ../main --rounds 2

The pipeline run is `generate_dataset` (what `raist simulate` runs: networks built with netconvert,
SUMO episodes with forked counterfactual branches, rendering, labels, `.npz` files, manifest,
splits) into a fresh temporary folder with default settings, seed 1. It prints clips per minute
of wall time, the user and system CPU seconds of the run and everything it forked
(`getrusage`), and the clips per minute those CPU seconds imply on `--workers` idle cores (the
wall clock of a shared machine depends on the other jobs; CPU time much less).

`--breakdown M` then makes the first M clips again in this one process, one phase after the
other, and prints the CPU milliseconds per clip of each phase: network set-up (netconvert,
parsing, SUMO start, renderer), simulation (episodes and all their forks), rendering, labels,
saving. `--baseline DIR` runs the same measurements with the source tree DIR (e.g. a `git
worktree` of main) and with this one, alternating, `--rounds` times, and prints the ratios;
with `--concurrent` both run at the same time, so that both see the same load (their CPU
seconds compare; their wall times do not).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve()


def _usage() -> tuple[float, float]:
    """(user, system) CPU seconds of this process and of all its waited-for descendants."""
    me = resource.getrusage(resource.RUSAGE_SELF)
    kids = resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + kids.ru_utime, me.ru_stime + kids.ru_stime


def _cpu() -> float:
    return sum(_usage())


def _config(out: str, clips: int, seed: int, networks: int, **kw: Any) -> Any:
    from raist.sim.config import SimConfig

    cfg = SimConfig(out=out, clips=clips, seed=seed, **kw)
    if networks:
        cfg.networks_per_family = networks
    return cfg


def pipeline(clips: int, workers: int, render: bool, seed: int, networks: int) -> dict[str, Any]:
    """One `generate_dataset` run into a fresh folder."""
    from raist.sim.generate import generate_dataset

    out = tempfile.mkdtemp(prefix="bench_sim_")
    try:
        cfg = _config(out, clips, seed, networks, workers=workers, render=render)
        load0 = os.getloadavg()[0]
        (u0, s0), t0 = _usage(), time.perf_counter()
        summary = generate_dataset(cfg, progress=False)
        wall = time.perf_counter() - t0
        u1, s1 = _usage()
        size = sum(p.stat().st_size for p in Path(out, "clips").glob("*.npz"))
        return {"clips": clips, "workers": workers, "render": render, "wall_s": wall,
                "networks_per_family": cfg.networks_per_family,
                "user_s": u1 - u0, "sys_s": s1 - s0, "load": [load0, os.getloadavg()[0]],
                "mean_clip_kb": size / clips / 1024, "per_cause": summary["per_cause"]}
    finally:
        shutil.rmtree(out, ignore_errors=True)


def breakdown(clips: int, seed: int, networks: int) -> dict[str, Any]:
    """CPU ms per clip of each phase, the first ``clips`` clips made one after the other."""
    from raist.data.clip import save_clip
    from raist.sim import camera
    from raist.sim.capture import capture
    from raist.sim.labels import build_clip
    from raist.sim.netinfo import NetInfo
    from raist.sim.network import NetworkSpec, build_network
    from raist.sim.render import Renderer
    from raist.sim.worker import Worker, clip_plan

    out = Path(tempfile.mkdtemp(prefix="bench_sim_breakdown_"))
    try:
        cfg = _config(str(out), clips, seed, networks)
        K = camera.default_intrinsics(cfg.width, cfg.height, cfg.hfov_deg)
        order = sorted(range(clips), key=lambda i: (clip_plan(cfg, i)[:2], i))
        phases = dict.fromkeys(("netconvert", "network set-up", "simulate", "render", "labels",
                                "save"), 0.0)
        worker = Worker(cfg)
        nets: dict[str, tuple[Any, Any]] = {}
        attempts = 0
        for i in order:
            spec = NetworkSpec(*clip_plan(cfg, i)[:2])
            c0 = _cpu()
            if spec.name not in nets:
                path = build_network(spec, out / "networks")
                c1 = _cpu()
                phases["netconvert"] += c1 - c0
                info = NetInfo.load_cached(path)
                nets[spec.name] = (info, Renderer(info.geometry, K, cfg.width, cfg.height,
                                                  seed=spec.seed))
                c0 = c1
            worker.sumo(spec)
            c1 = _cpu()
            phases["network set-up"] += c1 - c0
            cid, spec, ep, meta = worker.simulate(i)
            c2 = _cpu()
            attempts += 1 + int(meta["failed_attempts"])
            info, renderer = nets[spec.name]
            ep.scenario.info = info
            cap = capture(ep.frames, K, cfg.width, cfg.height, renderer, cfg.track_range)
            c3 = _cpu()
            clip = build_clip(cid, ep, cap, K, cfg, meta)
            c4 = _cpu()
            save_clip(clip, out / "clips" / f"{cid}.npz")
            c5 = _cpu()
            for name, dt in zip(("simulate", "render", "labels", "save"),
                                (c2 - c1, c3 - c2, c4 - c3, c5 - c4), strict=True):
                phases[name] += dt
        worker.close()
        return {"clips": clips, "networks": len(nets), "attempts": attempts,
                "ms_per_clip": {k: v / clips * 1e3 for k, v in phases.items()}}
    finally:
        shutil.rmtree(out, ignore_errors=True)


def measure(args: argparse.Namespace) -> dict[str, Any]:
    """Every measurement the arguments ask for, in this process."""
    import cv2

    cv2.setNumThreads(1)
    res: dict[str, Any] = {"cores": os.cpu_count(), "runs": []}
    for render in [True, False] if args.no_render_run else [True]:
        res["runs"].append(pipeline(args.clips, args.workers, render, args.seed, args.networks))
    if args.breakdown:
        res["breakdown"] = breakdown(args.breakdown, args.seed, args.networks)
    return res


def _rate(run: dict[str, Any]) -> tuple[float, float, float]:
    """(clips/min wall, CPU s per clip, clips/min implied on `workers` idle cores)."""
    cpu = run["user_s"] + run["sys_s"]
    return (run["clips"] / run["wall_s"] * 60, cpu / run["clips"],
            run["clips"] / cpu * 60 * run["workers"])


def report(res: dict[str, Any], label: str = "") -> None:
    """Print one measurement."""
    tag = f"[{label}] " if label else ""
    for run in res["runs"]:
        wall_rate, per_clip, idle_rate = _rate(run)
        print(f"{tag}render={run['render']}: {run['clips']} clips in {run['wall_s']:.1f} s = "
              f"{wall_rate:.0f} clips/min with {run['workers']} workers (load average "
              f"{run['load'][0]:.1f} -> {run['load'][1]:.1f}); CPU {run['user_s']:.1f} s user + "
              f"{run['sys_s']:.1f} s system = {per_clip:.3f} s per clip, i.e. {idle_rate:.0f} "
              f"clips/min on {run['workers']} idle cores; {run['mean_clip_kb']:.0f} kB per clip; "
              f"{run['networks_per_family']} networks per family")
        print(f"{tag}  per cause {run['per_cause']}")
    if "breakdown" in res:
        b = res["breakdown"]
        parts = ", ".join(f"{k} {v:.1f}" for k, v in b["ms_per_clip"].items())
        total = sum(b["ms_per_clip"].values())
        print(f"{tag}breakdown ({b['clips']} clips, {b['networks']} networks, "
              f"{b['attempts'] / b['clips']:.2f} attempts per clip, one process), CPU ms per "
              f"clip: {parts}; total {total:.1f}")


def compare(args: argparse.Namespace) -> None:
    """Alternate runs of the baseline tree and this tree in subprocesses; print the ratios."""
    trees = {"baseline": Path(args.baseline).resolve(), "this": HERE.parents[1]}
    flags = [f"--clips={args.clips}", f"--workers={args.workers}", f"--seed={args.seed}",
             f"--breakdown={args.breakdown}", f"--networks-per-family={args.networks}", "--json"]
    if args.no_render_run:
        flags.append("--no-render-run")
    results: dict[str, list[dict[str, Any]]] = {k: [] for k in trees}

    def start(tree: Path) -> subprocess.Popen[str]:
        env = {**os.environ, "PYTHONPATH": str(tree / "src"), "OMP_NUM_THREADS": "1"}
        return subprocess.Popen([sys.executable, str(HERE), *flags], env=env, text=True,
                                stdout=subprocess.PIPE)

    def finish(name: str, proc: subprocess.Popen[str], r: int) -> None:
        out, _ = proc.communicate()
        if proc.returncode:
            raise SystemExit(f"the {name} run failed (exit {proc.returncode})")
        res = json.loads(out.strip().splitlines()[-1])
        results[name].append(res)
        report(res, f"round {r + 1}, {name}")

    for r in range(args.rounds):
        if args.concurrent:  # both under the same load; compare CPU, not wall time
            procs = {name: start(tree) for name, tree in trees.items()}
            for name, proc in procs.items():
                finish(name, proc, r)
        else:
            for name, tree in trees.items():
                finish(name, start(tree), r)
    for r in range(args.rounds):
        base, this = results["baseline"][r]["runs"][0], results["this"][r]["runs"][0]
        (bw, bc, _), (tw, tc, _) = _rate(base), _rate(this)
        print(f"round {r + 1}: this / baseline: wall clips/min x{tw / bw:.2f}, CPU per clip "
              f"x{tc / bc:.2f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--clips", type=int, default=300)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--networks-per-family", dest="networks", type=int, default=0,
                   help="override the default networks per family (0 = keep the default)")
    p.add_argument("--no-render-run", action="store_true",
                   help="also time the pipeline without rendering")
    p.add_argument("--breakdown", type=int, default=0, metavar="M",
                   help="also time each phase on M clips in one process")
    p.add_argument("--baseline", metavar="DIR", help="source tree to compare with")
    p.add_argument("--rounds", type=int, default=1, help="with --baseline: alternations")
    p.add_argument("--concurrent", action="store_true",
                   help="with --baseline: run both trees at once (same load; CPU ratios only)")
    p.add_argument("--json", action="store_true", help="print one JSON line (for --baseline)")
    args = p.parse_args()
    if args.baseline:
        compare(args)
        return
    res = measure(args)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"cores: {res['cores']}")
        report(res)


if __name__ == "__main__":
    main()
