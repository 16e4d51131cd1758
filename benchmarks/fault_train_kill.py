"""Fault injection: `raist train` killed with SIGKILL at random moments, then resumed.

Usage:
    .venv/bin/python benchmarks/fault_train_kill.py --kills 5 --epochs 6

Writes a tiny dataset (14 clips with random frames, features from the ``small`` backbone with
random weights, no context), trains on it once without interruption (the reference), then trains
the same run into a second folder, killing it (its whole process group) with SIGKILL ``--kills``
times, each time starting it again on the same folder (``raist train`` resumes from
``checkpoints/last.ckpt``); a last start runs to the end. Every third kill comes early, a random
0.5-8 s after the start (imports, feature extraction, the first epoch); the others a random
0-1.5 s after the run has written a ``last.ckpt`` (so within the next epoch, or while the run
picks its threshold and writes ``best.pt`` after the last one). Every run has one thread
(``OMP_NUM_THREADS=1``) and dropout 0.3, counterfactual training, late entries and the
removal-ranking loss on, so every random draw of training is exercised.

Prints a JSON report: per kill its kind, the seconds from the start and the epochs checkpointed
before and after, and whether the
two ``best.pt`` files hold the same weights, settings and record, and the two ``last.ckpt`` files
the same network and optimiser state, bit for bit.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]


def write_dataset(root: Path) -> None:
    """14 clips with random frames in the ClipStore layout (8 train, 3 val, 3 test)."""
    import numpy as np

    from raist.data import store
    from raist.data.clip import Labels, save_clip

    sys.path.insert(0, str(ROOT))
    from tests.conftest import make_clip

    rows, splits = [], {"train": [], "val": [], "test": []}
    rng = np.random.default_rng(0)
    for i in range(14):
        clip = make_clip(f"c{i}", num_agents=2 + i % 2, seed=i, context=False)
        clip.features = None
        clip.frames = rng.integers(0, 255, (clip.num_frames, 32, 48, 3), dtype=np.uint8)
        if i % 2 == 0:
            clip.labels = Labels(np.zeros(clip.num_frames, np.int64))
        save_clip(clip, root / "clips" / f"{clip.clip_id}.npz")
        rows.append(json.dumps({"clip_id": clip.clip_id, "path": f"clips/{clip.clip_id}.npz",
                                "index": i}))
        splits["train" if i < 8 else "val" if i < 11 else "test"].append(clip.clip_id)
    (root / "dataset.json").write_text(json.dumps({"format_version": store.DATASET_FORMAT_VERSION}))
    (root / "manifest.jsonl").write_text("\n".join(rows) + "\n")
    (root / "splits.json").write_text(json.dumps(splits))


def _start(data: Path, out: Path, epochs: int) -> subprocess.Popen[bytes]:
    args = ["train", "--data", str(data), "--out", str(out), "--backbone", "small",
            "--backbone-weights", "none", "--no-context", "--hidden-dim", "8", "--layers", "1",
            "--epochs", str(epochs), "--batch-size", "4", "--dropout", "0.3",
            "--distance-threshold", "20", "--position-scale", "0.05",
            "--counterfactual-training", "--late-entry", "0.3", "--removal-ranking", "0.5",
            "--ranking-candidates", "2", "--accelerator", "cpu", "--devices", "1"]
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    code = "import sys; from raist.cli import main; sys.exit(main())"
    return subprocess.Popen([sys.executable, "-c", code, *args], env=env,
                            start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)


def _wait(proc: subprocess.Popen[bytes], seconds: float) -> bool:
    """Whether ``proc`` ended within ``seconds``."""
    try:
        proc.wait(timeout=seconds)
        return True
    except subprocess.TimeoutExpired:
        return False


def _epochs_done(out: Path) -> int:
    import torch

    last = out / "checkpoints" / "last.ckpt"
    if not last.is_file():
        return 0
    return int(torch.load(last, map_location="cpu", weights_only=True)["epoch"]) + 1


def compare(ref: Path, run: Path) -> dict[str, Any]:
    """Bit-for-bit comparison of the two runs' best.pt and last.ckpt contents."""
    import torch

    from raist.train.checkpoint import read_checkpoint

    a, b = read_checkpoint(ref / "best.pt"), read_checkpoint(run / "best.pt")
    weights = sorted(k for k in a["state_dict"]
                     if not torch.equal(a["state_dict"][k], b["state_dict"].get(k)))
    la = torch.load(ref / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    lb = torch.load(run / "checkpoints" / "last.ckpt", map_location="cpu", weights_only=True)
    last = sorted(k for k in la["state_dict"] if not torch.equal(la["state_dict"][k],
                                                                 lb["state_dict"][k]))
    opt_a, opt_b = la["optimizer_states"][0]["state"], lb["optimizer_states"][0]["state"]
    optimiser = sorted(f"{k}.{n}" for k in opt_a for n in opt_a[k]
                       if not torch.equal(opt_a[k][n], opt_b[k][n]))
    return {"best_pt_weights_different": weights,
            "best_pt_settings_equal": a["model_config"] == b["model_config"],
            "best_pt_record_equal": a["record"] == b["record"],
            "last_ckpt_weights_different": last, "last_ckpt_optimiser_different": optimiser,
            "tensors_compared": len(a["state_dict"]) + len(la["state_dict"])}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--kills", type=int, default=5, help="SIGKILLs to inject (default 5)")
    parser.add_argument("--epochs", type=int, default=6, help="training epochs (default 6)")
    parser.add_argument("--kill-seed", type=int, default=0, help="seed of the kill delays")
    parser.add_argument("--out", default=None, help="keep the folders here (default: tmp)")
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT / "src"))
    base = Path(args.out or tempfile.mkdtemp(prefix="fault_train_"))
    data, ref, run = base / "data", base / "reference", base / "killed"
    write_dataset(data)
    t0 = time.perf_counter()
    proc = _start(data, ref, args.epochs)
    _, err = proc.communicate()
    if proc.returncode != 0:
        print(err.decode()[-3000:], file=sys.stderr)
        return 1
    reference_s = time.perf_counter() - t0
    rng = random.Random(args.kill_seed)
    kills = []
    last = run / "checkpoints" / "last.ckpt"
    for k in range(args.kills):
        early = k % 3 == 0
        before = _epochs_done(run)
        start = time.time()
        proc = _start(data, run, args.epochs)
        if early:
            finished = _wait(proc, rng.uniform(0.5, 8.0))
        else:  # after the next checkpoint this start writes
            while proc.poll() is None and time.time() - start < 2 * reference_s + 30 and not (
                    last.is_file() and last.stat().st_mtime > start):
                time.sleep(0.05)
            finished = _wait(proc, rng.uniform(0.0, 1.5))
        if not finished:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        kills.append({"kind": "early" if early else "after a checkpoint",
                      "seconds": round(time.time() - start, 2), "epochs_before": before,
                      "epochs_after": _epochs_done(run), "finished_before_kill": finished})
    proc = _start(data, run, args.epochs)
    _, err = proc.communicate()
    if proc.returncode != 0:
        print(err.decode()[-3000:], file=sys.stderr)
        return 1
    report = {"epochs": args.epochs, "kills": kills,
              "kills_that_interrupted_a_run": sum(not k["finished_before_kill"] for k in kills),
              "reference_seconds": round(reference_s, 1), **compare(ref, run),
              "folders": str(base)}
    print(json.dumps(report, indent=1))
    same = not (report["best_pt_weights_different"] or report["last_ckpt_weights_different"]
                or report["last_ckpt_optimiser_different"])
    return 0 if same and report["best_pt_settings_equal"] and report["best_pt_record_equal"] else 1


if __name__ == "__main__":
    sys.exit(main())
