"""Simulation worker process: makes the clips it is given and reports one JSON line per clip.

Run as ``python -m raist.sim.worker``; reads a JSON job (``{"config": ..., "indices": [...]}``)
from stdin. The worker imports only numpy, SUMO and raist.sim (never torch), because every
attempt is a forked copy of it (see ``raist.sim.forking``).
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from raist.data.clip import save_clip
from raist.data.vocab import CATEGORIES
from raist.sim import camera
from raist.sim.config import SCENARIOS, SimConfig
from raist.sim.forking import ForkError, fork_call
from raist.sim.netinfo import NetInfo
from raist.sim.network import FAMILIES, NetworkSpec, build_network
from raist.sim.scenarios import NoFit
from raist.sim.traffic import types_file


def _hash(*parts: object) -> int:
    return int(hashlib.sha256(repr(parts).encode()).hexdigest()[:15], 16)


def clip_plan(cfg: SimConfig, index: int) -> tuple[str, int, str]:
    """(family, network seed, template) of clip ``index``: a pure function of (seed, index)."""
    rng = np.random.default_rng(_hash("plan", cfg.seed, index))
    fams = sorted(set(cfg.families or FAMILIES) | set(cfg.test_families))
    fam = fams[int(rng.integers(len(fams)))]
    net_seed = int(rng.integers(cfg.networks_per_family))
    names = [s for s in SCENARIOS if cfg.mix.get(s, 0.0) > 0]
    w = np.asarray([cfg.mix[s] for s in names], float)
    return fam, net_seed, names[int(rng.choice(len(names), p=w / w.sum()))]


def clip_id(cfg: SimConfig, index: int) -> str:
    """Id of clip ``index`` of the run with ``cfg.seed``."""
    return f"s{cfg.seed}-{index:06d}"


class Worker:
    """Makes clips; caches networks, their geometry and renderers per process."""

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self.out = Path(cfg.out)
        self.net_dir = self.out / "networks"
        self.types = str(types_file(self.net_dir))
        self.K = camera.default_intrinsics(cfg.width, cfg.height, cfg.hfov_deg)
        self._nets: dict[str, tuple[NetInfo, Any]] = {}

    def network(self, spec: NetworkSpec) -> tuple[NetInfo, Any]:
        """NetInfo and renderer (None without rendering) of a network."""
        if spec.name not in self._nets:
            info = NetInfo.load(build_network(spec, self.net_dir))
            renderer = None
            if self.cfg.render:
                from raist.sim.render import Renderer

                renderer = Renderer(info.geometry, self.K, self.cfg.width, self.cfg.height,
                                    seed=spec.seed)
            self._nets[spec.name] = (info, renderer)
        return self._nets[spec.name]

    def make(self, index: int) -> dict[str, Any]:
        """Make, save and describe clip ``index`` (its manifest row)."""
        cfg = self.cfg
        fam, net_seed, template = clip_plan(cfg, index)
        spec = NetworkSpec(fam, net_seed)
        info, renderer = self.network(spec)
        cid = clip_id(cfg, index)
        failures: list[str] = []
        tries = [template] * cfg.max_attempts + ["go"] * cfg.max_attempts
        for attempt, name in enumerate(tries):
            seed = _hash("clip", cfg.seed, index, attempt)
            try:
                row = fork_call(lambda: self._attempt(cid, info, renderer, name, seed, {
                    "family": fam, "network": spec.name, "index": index, "attempt": attempt,
                    "template": template, "seed": cfg.seed}))
            except ForkError as err:
                failures.append(f"{name}: {str(err).strip().splitlines()[-1][:200]}")
                continue
            if isinstance(row, str):
                failures.append(f"{name}: {row}")
                continue
            row["failed_attempts"] = len(failures)
            return row
        raise RuntimeError(f"clip {cid}: every attempt failed: {failures[-3:]}")

    def _attempt(self, cid: str, info: NetInfo, renderer: Any, name: str, seed: int,
                 meta: dict[str, Any]) -> dict[str, Any] | str:
        from raist.sim.capture import capture
        from raist.sim.episode import run_episode
        from raist.sim.labels import Unresolved, build_clip

        cfg = self.cfg
        try:
            ep = run_episode(info, self.types, name, cfg, seed)
        except NoFit as err:
            return f"no fit ({err})"
        if ep is None:
            return "template did not happen"
        cap = capture(ep.frames, self.K, cfg.width, cfg.height, renderer, cfg.track_range)
        try:
            clip = build_clip(cid, ep, cap, self.K, cfg, {**meta, "sim_seed": seed})
        except Unresolved as err:
            return str(err)
        rel = f"clips/{cid}.npz"
        save_clip(clip, self.out / rel)
        lab = clip.labels
        assert lab is not None
        classes = Counter(CATEGORIES[c] for c in clip.tracks.category.tolist())
        return {
            "clip_id": cid, "index": meta["index"], "family": meta["family"],
            "seed": meta["seed"], "network": meta["network"], "scenario": name,
            "template": meta["template"], "cause": lab.cause, "goal": lab.goal,
            "stop": bool(lab.is_stop), "stimulus": ["go", "stop", "deviate"][int(
                lab.stimulus[lab.key_frame])],
            "num_agents": clip.num_agents, "risk_ids": list(lab.risk_ids),
            "risk_groups": [list(g) for g in lab.risk_groups],
            "risk_out_of_view": len(clip.meta["risk_out_of_view"]),
            "classes": dict(sorted(classes.items())), "path": rel,
        }


def main() -> int:
    """Entry point: read the job from stdin, print one JSON line per clip."""
    job = json.loads(sys.stdin.read())
    c = job["config"]
    cfg = SimConfig(**{**c, "families": tuple(c["families"]),
                       "test_families": tuple(c["test_families"]), "shard": tuple(c["shard"])})
    worker = Worker(cfg)
    for index in job["indices"]:
        try:
            row = worker.make(int(index))
            line = json.dumps({"ok": True, "row": row})
        except Exception as err:  # noqa: BLE001 - reported to the parent, which stops the run
            line = json.dumps({"ok": False, "index": index, "error": f"{type(err).__name__}: {err}"})
        sys.stdout.write(line + "\n")
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
