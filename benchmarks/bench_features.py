"""Feature extraction throughput on CPU: clips/s per backbone and for the static-scene context.

Paper-size clips (T=20 frames of 200 x 356, N=20 tracks). Stages, timed interleaved over rounds
(the machine may be shared, so compare ratios within one run):

- ``s3d``: S3D cut at Mixed_3c (weights=None: random weights time the same as Kinetics ones)
  + ROIAlign + global pooling, eval, no_grad;
- ``small``: SmallVideoCNN (default widths 16-32-64, D=64) + ROIAlign (eval, no_grad);
- ``small-128``: SmallVideoCNN with widths 32-64-128 (D=128);
- ``small-train``: the default SmallVideoCNN, forward + backward in train mode (end to end);
- ``mobilenetv2``: per-frame ImageNet MobileNetV2 cut at stride 16 (D=96, batch norms folded)
  + ROIAlign + causal mean over 3 frames (``raist.features.mobilenet``), eval, no_grad;
- ``mobilenetv2-plain``: the same with the batch norms run as modules (``fold_batch_norm=False``);
- ``mobilenetv2-whole``: ``mobilenetv2`` with all T frames in one trunk forward
  (``MobileNetV2Trunk.chunk_bytes`` None; the default takes 3 frames per forward);
- ``inpaint``: cv2.inpaint (Telea) of the agents in all T frames;
- ``resnet18``: the context ResNet-18 on the T inpainted frames;
- ``resnet18-whole``: the same with all T frames in one forward (``ContextEncoder.chunk_bytes``
  None; the default takes 5 frames per forward);
- ``mnv2-context``: the context MobileNetV2 (19 blocks, 1280-d) on the T inpainted frames;
- ``mnv2-context-whole``: the same with all T frames in one forward;
- ``context``: inpaint + ResNet-18 (``ContextEncoder.encode``), D=480;
- ``context-0.5``: the same on frames resized by 0.5 (``FeatureConfig.context_scale``).

It also reports the FLOPs of each network per clip (torch FlopCounterMode) and the achieved
GFLOP/s of a 1024^2 float32 matmul loop, so that a time can be set against the machine's rate.

    .venv/bin/python benchmarks/bench_features.py --rounds 3 --batch 1
    .venv/bin/python benchmarks/bench_features.py --rounds 2 --stages small,mobilenetv2

``--stages`` picks a subset (``small`` is always timed: the ratios are against it).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from common import matmul_gflops
from raist.data.clip import Clip, Tracks
from raist.features import (
    ContextEncoder,
    MobileNetV2Backbone,
    SmallVideoCNN,
    agent_masks,
    get_backbone,
    opencv_inpainter,
)
from raist.features.mobilenet import MobileNetV2Trunk


def make_clip(T: int, H: int, W: int, N: int, seed: int = 0) -> Clip:
    """Smooth random frames with N coloured boxes (15-60 px wide), 90 % presence."""
    rng = np.random.default_rng(seed)
    base = rng.integers(60, 200, (T, H // 8 + 1, W // 8 + 1, 3)).astype(np.uint8)
    frames = np.repeat(np.repeat(base, 8, axis=1), 8, axis=2)[:, :H, :W].copy()
    w = rng.uniform(15, 60, (N, 1))
    h = rng.uniform(15, 50, (N, 1))
    x1 = rng.uniform(0, W - 60, (N, 1)) + np.linspace(0, 20, T)[None]
    y1 = rng.uniform(H * 0.3, H - 50, (N, 1)) + np.zeros((1, T))
    boxes = np.stack([x1, y1, x1 + w, y1 + h], axis=-1).astype(np.float32)  # (N, T, 4)
    present = rng.random((N, T)) < 0.9
    present[:, 0] = True
    for n in range(N):
        for t in np.flatnonzero(present[n]):
            a, b, c, d = boxes[n, t].astype(int)
            frames[t, b:d, a:c] = rng.integers(0, 256, 3)
    tracks = Tracks(np.arange(N), np.zeros(N, np.int64), boxes, present,
                    np.zeros((N, T, 3), np.float32))
    K = np.array([[300.0, 0, W / 2], [0, 300.0, H / 2], [0, 0, 1]], np.float32)
    return Clip("bench", K, tracks, np.zeros(T, np.float32), frames=frames)


def count_flops(fn: Callable[[], object]) -> int:
    """FLOPs of one call (torch FlopCounterMode; convolutions and matmuls)."""
    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20, help="T")
    parser.add_argument("--height", type=int, default=200, help="H [px]")
    parser.add_argument("--width", type=int, default=356, help="W [px]")
    parser.add_argument("--agents", type=int, default=20, help="N")
    parser.add_argument("--batch", type=int, default=1, help="clips per backbone forward")
    parser.add_argument("--rounds", type=int, default=3, help="timed rounds per stage")
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0 = default)")
    parser.add_argument("--stages", default="",
                        help="comma-separated stages to time (default: all; small always)")
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)

    B, T = args.batch, args.frames
    clip = make_clip(T, args.height, args.width, args.agents)
    s3d = get_backbone("s3d", weights=None).freeze()
    small = get_backbone("small", weights=None).freeze()
    small128 = SmallVideoCNN(channels=(32, 64, 128)).freeze()
    trainable = SmallVideoCNN().train()
    mobilenet = MobileNetV2Backbone(weights="imagenet")
    mobilenet_plain = MobileNetV2Backbone(weights="imagenet", fold_batch_norm=False)
    mnv2_context = ContextEncoder(out_dim=s3d.out_channels, weights="imagenet",
                                  network="mobilenetv2")
    mobilenet_whole = MobileNetV2Backbone(weights="imagenet")
    mnv2_context_whole = ContextEncoder(out_dim=s3d.out_channels, weights="imagenet",
                                        network="mobilenetv2")
    context_whole = ContextEncoder(out_dim=s3d.out_channels, weights=None)
    context_whole.chunk_bytes = None
    for net in (mobilenet_whole, mnv2_context_whole):
        for trunk in net.modules():
            if isinstance(trunk, MobileNetV2Trunk):
                trunk.chunk_bytes = None  # the reference path: every frame in one forward
    context = ContextEncoder(out_dim=s3d.out_channels, weights=None)
    context_half = ContextEncoder(out_dim=s3d.out_channels, weights=None, scale=0.5)
    inpainter = opencv_inpainter("telea")
    frames = torch.from_numpy(np.stack([clip.frames] * B))  # type: ignore[list-item]
    boxes = torch.from_numpy(np.stack([clip.tracks.boxes] * B))
    present = torch.from_numpy(np.stack([clip.tracks.present] * B))
    scenes = context.static_scenes(clip)
    masks = agent_masks(clip, dilation=2)

    def backbone_stage(bb: torch.nn.Module) -> Callable[[], object]:
        def run() -> object:
            with torch.no_grad():
                return bb.extract(bb.preprocess(frames), boxes, present)  # type: ignore[operator]

        return run

    def train_stage() -> object:
        agent, ego = trainable.extract(trainable.preprocess(frames), boxes, present)
        (agent.square().mean() + ego.mean()).backward()
        return None

    def inpaint_stage() -> object:
        for _ in range(B):
            for rgb, mask in zip(clip.frames, masks, strict=True):  # type: ignore[arg-type]
                inpainter(rgb, mask)
        return None

    stages: dict[str, Callable[[], object]] = {
        "s3d": backbone_stage(s3d),
        "small": backbone_stage(small),
        "small-128": backbone_stage(small128),
        "small-train": train_stage,
        "mobilenetv2": backbone_stage(mobilenet),
        "mobilenetv2-plain": backbone_stage(mobilenet_plain),
        "mobilenetv2-whole": backbone_stage(mobilenet_whole),
        "inpaint": inpaint_stage,
        "resnet18": lambda: [context.encode_frames(scenes) for _ in range(B)],
        "resnet18-whole": lambda: [context_whole.encode_frames(scenes) for _ in range(B)],
        "mnv2-context": lambda: [mnv2_context.encode_frames(scenes) for _ in range(B)],
        "mnv2-context-whole": lambda: [mnv2_context_whole.encode_frames(scenes)
                                       for _ in range(B)],
        "context": lambda: [context.encode(clip) for _ in range(B)],
        "context-0.5": lambda: [context_half.encode(clip) for _ in range(B)],
    }
    if args.stages:
        chosen = {"small", *args.stages.split(",")}
        unknown = sorted(chosen - set(stages))
        if unknown:
            parser.error(f"--stages: unknown {unknown}; choose from {sorted(stages)}")
        stages = {k: v for k, v in stages.items() if k in chosen}
    counted = ("s3d", "small", "small-128", "mobilenetv2", "mobilenetv2-plain", "resnet18",
               "mnv2-context", "mobilenetv2-whole", "resnet18-whole", "mnv2-context-whole")
    flops = {k: count_flops(stages[k]) / B for k in counted if k in stages}
    for fn in stages.values():  # warm-up
        fn()
    times: dict[str, list[float]] = {k: [] for k in stages}
    rates = []
    for _ in range(args.rounds):
        rates.append(matmul_gflops())
        for name, fn in stages.items():
            start = time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - start) / B)
    gflops = statistics.median(rates)
    mask_frac = float((masks > 0).mean())
    print(f"T={T} HxW={args.height}x{args.width} N={args.agents} batch={B} "
          f"threads={torch.get_num_threads()} rounds={args.rounds} "
          f"agent mask = {mask_frac:.0%} of the frame; matmul {gflops:.1f} GFLOP/s")
    print(f"{'stage':<18} {'s/clip':>8} {'clips/s':>8} {'GFLOP/clip':>11} {'GFLOP/s':>8} "
          f"{'vs small':>9}")
    ref = statistics.median(times["small"])
    for name, ts in times.items():
        sec = statistics.median(ts)
        g = flops.get(name)
        gtxt = f"{g / 1e9:11.2f} {g / 1e9 / sec:8.1f}" if g else f"{'-':>11} {'-':>8}"
        print(f"{name:<18} {sec:8.3f} {1 / sec:8.2f} {gtxt} {sec / ref:8.1f}x")


if __name__ == "__main__":
    main()
