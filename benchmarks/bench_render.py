"""Rendering speed: milliseconds per 356x200 frame with 0 / 10 / 30 agents, on one core.

Builds a real SUMO network (netconvert), puts the ego on a lane and agents on lanes and sidewalks
around it, and times ``Renderer.render`` (OpenCV limited to one thread). Also times building the
renderer (painting the road raster) once per network.

    .venv/bin/python benchmarks/bench_render.py [--family grid_large] [--frames 100] [--png F]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from raist.data.vocab import CATEGORIES
from raist.sim.camera import default_intrinsics
from raist.sim.netinfo import road_geometry
from raist.sim.network import NetworkSpec, build_network
from raist.sim.render import CLASS_DIMENSIONS, Renderer, sample_agent_color
from raist.sim.scene import AgentState, EgoState, FrameScene, TrafficLight

Pose = tuple[float, float, float]


def lane_points(net: object) -> tuple[list[Pose], list[Pose]]:
    """(x, y, heading) samples every 2 m along driving lanes and along sidewalks."""
    drive, walk = [], []
    for e in net.getEdges(withInternal=False):  # type: ignore[attr-defined]
        for ln in e.getLanes():
            shape = np.asarray(ln.getShape(), float)
            for a, b in zip(shape[:-1], shape[1:], strict=False):
                d = b - a
                n = max(1, int(np.hypot(*d) // 2.0))
                h = math.atan2(d[1], d[0])
                for k in range(n):
                    p = a + d * (k / n)
                    (drive if ln.allows("passenger") else walk).append((p[0], p[1], h))
    return drive, walk


def _ahead_and_range(p: np.ndarray, ex: float, ey: float, eh: float) -> tuple[np.ndarray, ...]:
    ahead = (p[:, 0] - ex) * math.cos(eh) + (p[:, 1] - ey) * math.sin(eh)
    return ahead, np.hypot(p[:, 0] - ex, p[:, 1] - ey)


def make_scenes(drive: list[Pose], walk: list[Pose], n_agents: int, count: int,
                rng: np.random.Generator) -> list[FrameScene]:
    """Scenes with the ego on a random lane point and agents within 70 m ahead of it."""
    scenes = []
    dp, wp = np.array(drive), np.array(walk)
    while len(scenes) < count:
        ex, ey, eh = dp[rng.integers(len(dp))]
        fd, rd = _ahead_and_range(dp, ex, ey, eh)
        fw, rw = _ahead_and_range(wp, ex, ey, eh)
        near_d = np.flatnonzero((fd > 3) & (rd < 70))
        near_w = np.flatnonzero((fw > 2) & (rw < 50))
        if near_d.size < n_agents or near_w.size < n_agents:
            continue
        agents = []
        for i in range(n_agents):
            cat = int(rng.choice(6, p=[0.25, 0.1, 0.45, 0.05, 0.05, 0.1]))
            pool, pts = (near_w, wp) if CATEGORIES[cat] == "person" else (near_d, dp)
            x, y, h = pts[pool[rng.integers(pool.size)]]
            L, W, H = CLASS_DIMENSIONS[CATEGORIES[cat]]
            agents.append(AgentState(i, cat, float(x), float(y), float(h), L, W, H,
                                     sample_agent_color(cat, rng)))
        lights = [TrafficLight(float(ex + 30 * math.cos(eh) + 4 * math.sin(eh)),
                               float(ey + 30 * math.sin(eh) - 4 * math.cos(eh)), "r")]
        scenes.append(FrameScene(EgoState(float(ex), float(ey), float(eh), 8.0), agents, lights))
    return scenes


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--family", default="grid_large")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--frames", type=int, default=100, help="timed frames per agent count")
    ap.add_argument("--png", type=Path, default=None, help="write a sample frame strip here")
    args = ap.parse_args()
    cv2.setNumThreads(1)
    import sumolib

    with tempfile.TemporaryDirectory() as tmp:
        path = build_network(NetworkSpec(args.family, args.seed), tmp)
        net = sumolib.net.readNet(str(path), withInternal=True, withPedestrianConnections=True)
        geo = road_geometry(net)
        drive, walk = lane_points(net)
    K = default_intrinsics()
    t0, c0 = time.perf_counter(), time.process_time()
    renderer = Renderer(geo, K, seed=0)
    init_s, init_cpu = time.perf_counter() - t0, time.process_time() - c0
    print(f"network {args.family}-{args.seed}: bounds {geo.bounds}, raster "
          f"{renderer._road.image.shape[1]}x{renderer._road.image.shape[0]} px; "
          f"Renderer() {init_cpu * 1e3:.0f} ms CPU, {init_s * 1e3:.0f} ms wall")
    rng = np.random.default_rng(0)
    results = {}
    for n in (0, 10, 30):
        scenes = make_scenes(drive, walk, n, 20, rng)
        for s in scenes[:3]:
            renderer.render(s)
        wall, cpu = [], []
        for k in range(args.frames):
            t, c = time.perf_counter(), time.process_time()
            renderer.render(scenes[k % len(scenes)])
            wall.append(time.perf_counter() - t)
            cpu.append(time.process_time() - c)
        results[n] = np.array(cpu) * 1e3
        cover = np.mean([(renderer.render(s).instance > 0).mean() for s in scenes])
        print(f"{n:3d} agents: CPU median {np.median(results[n]):.2f} ms/frame, wall median "
              f"{np.median(wall) * 1e3:.2f} ms (p90 {np.percentile(wall, 90) * 1e3:.2f}); "
              f"agents cover {cover:.0%} of the pixels")
    ratio = np.median(results[30]) / np.median(results[0])
    print(f"ratio 30 agents / 0 agents (CPU medians): {ratio:.2f}; a 20-frame clip with 30 "
          f"agents: {20 * np.median(results[30]):.0f} ms CPU")
    if args.png is not None:
        scene = make_scenes(drive, walk, 30, 1, np.random.default_rng(5))[0]
        fr = renderer.render(scene)
        inst = cv2.applyColorMap((fr.instance * 37 % 256).astype(np.uint8), cv2.COLORMAP_HSV)
        inst[fr.instance == 0] = 0
        dep = cv2.applyColorMap((255 - np.clip(fr.depth, 0, 80) * 3.18).astype(np.uint8),
                                cv2.COLORMAP_INFERNO)
        for b, ok in zip(fr.boxes, fr.in_view, strict=True):
            if ok:
                p1, p2 = (int(b[0]), int(b[1])), (int(b[2]), int(b[3]))
                cv2.rectangle(inst, p1, p2, (255, 255, 255), 1)
        strip = np.concatenate([cv2.cvtColor(fr.rgb, cv2.COLOR_RGB2BGR), inst, dep], axis=0)
        cv2.imwrite(str(args.png), strip)
        print(f"sample frame written to {args.png}")


if __name__ == "__main__":
    main()
