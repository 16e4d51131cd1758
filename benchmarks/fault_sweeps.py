"""Fault injection by sweeps: every cut and bit flip of a clip file, a model file and an mp4.

Usage:
    .venv/bin/python benchmarks/fault_sweeps.py [--stride 1]

For each file (a small rendered-size clip ``.npz``, a tiny ``best.pt``, a 40-frame 64 x 48 mp4)
it cuts the file after every ``--stride``-th byte and (not the mp4, whose codec has no checksum:
a flipped bit there is a changed picture) flips one bit (bit ``k % 8``) of every ``--stride``-th
byte, reads each result with the project's reader and counts the outcomes:

- ``refused``: the project's error (ClipValidationError, CheckpointError, VideoError);
- ``unchanged``: read, and equal to the original (for an mp4 cut: a prefix of its frames);
- ``other content``: read without an error but different from the original (silent corruption);
- ``leaked <Type>``: any other exception (a bug).

Prints one JSON object of counts per file and fault.
"""

from __future__ import annotations

import argparse
import collections
import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]


def _sweep(raw: bytes, path: Path, read: Callable[[Path], Any], same: Callable[[Any], bool],
           errors: tuple[type[BaseException], ...], stride: int,
           faults: tuple[str, ...] = ("cut", "flip")) -> dict[str, dict[str, int]]:
    out: dict[str, dict[str, int]] = {}
    for fault in faults:
        counts: collections.Counter[str] = collections.Counter()
        for k in range(0, len(raw), stride):
            if fault == "cut":
                data = raw[:k]
            else:
                buf = bytearray(raw)
                buf[k] ^= 1 << (k % 8)
                data = bytes(buf)
            path.write_bytes(data)
            try:
                value = read(path)
            except errors:
                counts["refused"] += 1
                continue
            except Exception as err:  # noqa: BLE001 - what the sweep looks for
                counts[f"leaked {type(err).__name__}"] += 1
                continue
            counts["unchanged" if same(value) else "other content"] += 1
        out[fault] = dict(sorted(counts.items()))
    return out


def clip_sweep(tmp: Path, stride: int) -> dict[str, Any]:
    import dataclasses

    from raist.data.clip import ClipValidationError, load_clip, save_clip

    sys.path.insert(0, str(ROOT))
    from tests.conftest import make_clip

    rng = np.random.default_rng(0)
    clip = make_clip("sweep", num_agents=3, num_frames=4, dim=8)
    clip = dataclasses.replace(clip, frames=rng.integers(0, 256, (4, 12, 16, 3), dtype=np.uint8),
                               depth=rng.uniform(1, 80, (4, 12, 16)).astype(np.float32),
                               meta={"family": "grid_small"})
    save_clip(clip, tmp / "clip.npz")
    raw = (tmp / "clip.npz").read_bytes()
    ref = load_clip(tmp / "clip.npz")

    def same(back: Any) -> bool:
        return (back.clip_id == ref.clip_id and back.meta == ref.meta
                and all(np.array_equal(getattr(back.tracks, n), getattr(ref.tracks, n),
                                       equal_nan=True) for n in ("boxes", "position", "present"))
                and np.array_equal(back.frames, ref.frames)
                and np.array_equal(back.depth, ref.depth)
                and back.features is not None
                and np.array_equal(back.features.agent, ref.features.agent))

    return {"bytes": len(raw), **_sweep(raw, tmp / "bad.npz", load_clip, same,
                                        (ClipValidationError,), stride)}


def checkpoint_sweep(tmp: Path, stride: int) -> dict[str, Any]:
    from raist.config import ModelConfig
    from raist.model import RAIST
    from raist.train.checkpoint import CheckpointError, load_model, save_model

    cfg = ModelConfig(input_dim=4, hidden_dim=4, num_layers=1, fourier_features=3)
    torch.manual_seed(0)
    state = RAIST(cfg).state_dict()
    save_model(tmp / "m.pt", state, cfg, {"trained_on": "sweep"})
    raw = (tmp / "m.pt").read_bytes()

    def same(value: Any) -> bool:
        model, record = value
        got = model.state_dict()
        return record == {"trained_on": "sweep"} and all(torch.equal(got[k], v)
                                                         for k, v in state.items())

    return {"bytes": len(raw), **_sweep(raw, tmp / "bad.pt", load_model, same,
                                        (CheckpointError,), stride)}


def video_sweep(tmp: Path, stride: int) -> dict[str, Any]:
    from raist.perception.errors import VideoError
    from raist.perception.video import read_video

    sys.path.insert(0, str(ROOT))
    from tests.perception.synth import write_video

    frames = np.stack([np.full((48, 64, 3), 5 * i, np.uint8) for i in range(40)])
    good = write_video(tmp / "ramp.mp4", frames, 10, "libx264")
    raw, full = good.read_bytes(), read_video(good, progress=False)

    def same(video: Any) -> bool:
        return bool(video.num_frames <= full.num_frames
                    and np.array_equal(video.frames, full.frames[: video.num_frames]))

    return {"bytes": len(raw), **_sweep(raw, tmp / "bad.mp4",
                                        lambda p: read_video(p, progress=False), same,
                                        (VideoError,), stride, faults=("cut",))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--stride", type=int, default=1, help="try every n-th byte (default 1)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    tmp = Path(tempfile.mkdtemp(prefix="fault_sweeps_"))
    report = {"clip .npz": clip_sweep(tmp, args.stride),
              "model .pt": checkpoint_sweep(tmp, args.stride),
              "video .mp4": video_sweep(tmp, args.stride)}
    print(json.dumps(report, indent=1))
    bad = [k for r in report.values() for f in ("cut", "flip") for k in r.get(f, {})
           if k.startswith("leaked") or k == "other content"]
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
