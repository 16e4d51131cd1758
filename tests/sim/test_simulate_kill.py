"""`raist simulate` killed (SIGKILL, whole process group) at random moments and resumed gives
the bytes of an uninterrupted run: ``benchmarks/fault_simulate_kill.py`` with a few kills."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_three_kills_and_resumes_give_the_uninterrupted_bytes(tmp_path: Path) -> None:
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, str(ROOT / "benchmarks" / "fault_simulate_kill.py"), "--kills", "3",
           "--clips", "8", "--workers", "2", "--kill-seed", "1", "--out", str(tmp_path)]
    res = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    report = json.loads(res.stdout)
    assert report["kills_that_interrupted_a_run"] >= 1
    assert report["identical"] == 8 + 3  # clips, dataset.json, manifest, splits.json
    assert not (report["different"] or report["missing"] or report["extra"])
