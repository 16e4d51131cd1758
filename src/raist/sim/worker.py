"""Simulation worker process: makes the clips it is given and reports one JSON line per clip.

Run as ``python -m raist.sim.worker``; reads a JSON job (``{"config": ..., "indices": [...]}``)
from stdin. The worker imports only numpy, SUMO and raist.sim (never torch), because every
attempt is a forked copy of it (see ``raist.sim.forking``).
"""

from __future__ import annotations

import json
import os
import pickle
import struct
import sys
from collections import Counter, OrderedDict
from pathlib import Path
from typing import Any

from raist.data.clip import Clip, save_clip
from raist.data.vocab import AGENT_CAUSES, CATEGORIES, STIMULI
from raist.sim import camera
from raist.sim.config import SimConfig
from raist.sim.episode import run_episode, start_sumo, warm_up
from raist.sim.forking import ForkError, fork_call
from raist.sim.netinfo import NetInfo
from raist.sim.network import NetworkSpec, build_network
from raist.sim.plan import clip_id, clip_plan, stable_hash
from raist.sim.record import SignalHeads, signal_heads
from raist.sim.scenarios import NoFitError
from raist.sim.traffic import types_file
from raist.sim.visibility import visible_agents


def _hash(*parts: object) -> int:
    return stable_hash(*parts)


def _send(fd: int, obj: object) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(struct.pack("<Q", len(data)) + data)
    while view:
        view = view[os.write(fd, view):]


def _recv(handle: Any) -> Any:
    head = handle.read(8)
    if len(head) < 8:
        return None
    (size,) = struct.unpack("<Q", head)
    return pickle.loads(handle.read(size))


class RenderServer:
    """A forked child that renders, labels and saves episodes and prints their manifest rows.

    It runs beside the simulation so that rendering one clip overlaps simulating the next, and
    so that the simulation process (forked for every branch) stays small: fork time grows with
    the memory of the process forked, and a renderer holds large road rasters.
    """

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        read_fd, self._fd = os.pipe()
        self.pid = os.fork()
        if self.pid == 0:
            os.close(self._fd)
            code = 0
            try:
                self._serve(os.fdopen(read_fd, "rb"))
            except BaseException:  # noqa: BLE001 - the parent sees the exit status
                code = 1
            finally:
                try:
                    sys.stdout.flush()
                except OSError:  # the run stopped and nobody reads the rows
                    code = 1
                os._exit(code)  # never past here: the fork must not run on as a worker
        os.close(read_fd)

    def submit(self, job: tuple[str, NetworkSpec, Any, dict[str, Any]]) -> None:
        """Queue (clip id, network, episode, meta) for rendering."""
        _send(self._fd, job)

    def close(self) -> int:
        """Finish the queued clips; return the child's exit status."""
        _send(self._fd, None)
        os.close(self._fd)
        _, status = os.waitpid(self.pid, 0)
        return os.waitstatus_to_exitcode(status)

    def _serve(self, handle: Any) -> None:
        import cv2

        from raist.sim.capture import capture
        from raist.sim.labels import build_clip

        cv2.setNumThreads(1)  # one render server per simulation worker already fills the cores
        cfg = self.cfg
        out = Path(cfg.out)
        K = camera.default_intrinsics(cfg.width, cfg.height, cfg.hfov_deg)
        nets: OrderedDict[str, tuple[NetInfo, Any]] = OrderedDict()
        while True:
            job = _recv(handle)
            if job is None:
                return
            cid, spec, ep, meta = job
            try:
                if spec.name not in nets:
                    info = NetInfo.load_cached(build_network(spec, out / "networks"))
                    renderer = None
                    if cfg.render:
                        from raist.sim.render import Renderer

                        renderer = Renderer(info.geometry, K, cfg.width, cfg.height,
                                            seed=spec.seed)
                    nets[spec.name] = (info, renderer)
                    while len(nets) > 3:  # renderers are large: keep the last three
                        nets.popitem(last=False)
                nets.move_to_end(spec.name)
                info, renderer = nets[spec.name]
                ep.scenario.info = info
                cap = capture(ep.frames, K, cfg.width, cfg.height, renderer, cfg.track_range)
                clip = build_clip(cid, ep, cap, K, cfg, meta)
                save_clip(clip, out / f"clips/{cid}.npz")
                line = json.dumps({"ok": True, "row": _row(clip, meta)})
            except Exception as err:  # noqa: BLE001 - reported to the parent
                line = json.dumps({"ok": False, "index": meta["index"],
                                   "error": f"{type(err).__name__}: {err}"})
            sys.stdout.write(line + "\n")
            sys.stdout.flush()


def _row(clip: Clip, meta: dict[str, Any]) -> dict[str, Any]:
    lab = clip.labels
    assert lab is not None
    classes = Counter(CATEGORIES[c] for c in clip.tracks.category.tolist())
    return {
        "clip_id": clip.clip_id, "index": meta["index"], "family": meta["family"],
        "seed": meta["seed"], "network": meta["network"], "scenario": meta["scenario"],
        "template": meta["template"], "cause": lab.cause, "goal": lab.goal,
        "stop": bool(lab.is_stop), "stimulus": STIMULI[int(lab.stimulus[lab.key_frame])],
        "num_agents": clip.num_agents, "risk_ids": list(lab.risk_ids),
        "risk_groups": [list(g) for g in lab.risk_groups],
        "risk_out_of_view": len(clip.meta["risk_out_of_view"]),
        "classes": dict(sorted(classes.items())), "failed_attempts": meta["failed_attempts"],
        "path": f"clips/{clip.clip_id}.npz",
    }


class Worker:
    """Simulates clips; keeps one started SUMO (of the last network) to fork attempts from."""

    def __init__(self, cfg: SimConfig) -> None:
        self.cfg = cfg
        self.net_dir = Path(cfg.out) / "networks"
        self.types = str(types_file(self.net_dir))
        self._infos: dict[str, NetInfo] = {}
        self._started: str | None = None
        self._ts: Any = None
        self._signals: SignalHeads | None = None  # of the started network

    def sumo(self, spec: NetworkSpec) -> tuple[NetInfo, Any]:
        """NetInfo of a network and libsumo started on it (at time 0)."""
        if spec.name not in self._infos:
            self._infos[spec.name] = NetInfo.load_cached(build_network(spec, self.net_dir))
        info = self._infos[spec.name]
        if self._started != spec.name:
            if self._ts is not None:
                self._ts.close()
            self._ts = start_sumo(info.path, self.types, self.cfg, _hash("sumo", spec.name) % 2**31)
            warm_up(self._ts, info)
            self._signals = signal_heads(self._ts)
            self._started = spec.name
        return info, self._ts

    def close(self) -> None:
        """Close the started SUMO."""
        if self._ts is not None:
            self._ts.close()
            self._ts, self._started = None, None

    def simulate(self, index: int) -> tuple[str, NetworkSpec, Any, dict[str, Any]]:
        """Simulate clip ``index``: (clip id, network, episode, meta) ready to render.

        The template is tried ``max_attempts`` times (new seeds), then a Go clip. A failed scene
        is retried; a code error in the scenario (``forking.CODE_ERRORS``) is raised at once.
        """
        from raist.sim.labels import UnresolvedError, causal_agents, cause_and_risk

        cfg = self.cfg
        fam, net_seed, template = clip_plan(cfg, index)
        spec = NetworkSpec(fam, net_seed)
        info, ts = self.sumo(spec)
        cid = clip_id(cfg, index)
        K = camera.default_intrinsics(cfg.width, cfg.height, cfg.hfov_deg)
        failures: list[str] = []
        tries = [template] * cfg.max_attempts + ["go"] * cfg.max_attempts
        for attempt, name in enumerate(tries):
            seed = _hash("clip", cfg.seed, index, attempt)

            def body(name: str = name, seed: int = seed) -> Any:
                try:
                    ep = run_episode(ts, info, name, cfg, seed, self._signals)
                except NoFitError as err:
                    return f"no fit ({err})"
                if ep is None:
                    return "template did not happen"
                try:
                    cause, _, _ = cause_and_risk(ep)
                except UnresolvedError as err:
                    return str(err)
                if cause in AGENT_CAUSES and not visible_agents(
                        ep.frames, causal_agents(ep), K, cfg.width, cfg.height, cfg.track_range):
                    return "every causal agent is out of view"
                return ep

            try:
                ep = fork_call(body)
            except ForkError as err:
                last = str(err).strip().splitlines()[-1][:200]
                if err.code_error:  # a bug in the scenario code: every retry would repeat it
                    raise RuntimeError(
                        f"clip {cid}: scenario {name!r} raised a code error, not a failed scene: "
                        f"{last}. Fix the scenario code (raist.sim.scenarios); the traceback "
                        f"of the attempt follows:\n{err}") from None
                failures.append(f"{name}: {last}")
                continue
            if isinstance(ep, str):
                failures.append(f"{name}: {ep}")
                continue
            meta = {"family": fam, "network": spec.name, "index": index, "attempt": attempt,
                    "template": template, "scenario": name, "seed": cfg.seed, "sim_seed": seed,
                    "failed_attempts": len(failures), "failures": failures}
            return cid, spec, ep, meta
        raise RuntimeError(f"clip {cid}: every attempt failed: {failures[-3:]}")


def main() -> int:
    """Entry point: read the job from stdin, print one JSON line per clip."""
    job = json.loads(sys.stdin.read())
    c = job["config"]
    cfg = SimConfig(**{**c, "families": tuple(c["families"]),
                       "test_families": tuple(c["test_families"]), "shard": tuple(c["shard"])})
    server = RenderServer(cfg)
    worker = Worker(cfg)
    # network by network: each network's SUMO is started and its renderer built once (the
    # parent appends rows as they come, so a kill redoes only the clips in flight)
    order = sorted((int(i) for i in job["indices"]), key=lambda i: (clip_plan(cfg, i)[:2], i))
    try:
        for index in order:
            try:
                server.submit(worker.simulate(int(index)))
            except Exception as err:  # noqa: BLE001 - reported to the parent, which stops
                msg = {"ok": False, "index": index, "error": f"{type(err).__name__}: {err}"}
                sys.stdout.write(json.dumps(msg) + "\n")
                sys.stdout.flush()
    finally:
        worker.close()
        status = server.close()
    return status


def run() -> int:
    """``main``, quiet when the run that started the worker has stopped.

    A stopped ``raist simulate`` closes the pipe its workers print to: their clips in flight
    are made again by the next run, so there is nothing to report.
    """
    try:
        return main()
    except BrokenPipeError:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's last flush must not fail
        return 1


if __name__ == "__main__":
    sys.exit(run())
