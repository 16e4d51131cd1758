"""What syncing the folder costs ``raist.io.atomic_write``: seconds per file, with and without.

Each round writes ``--files`` files of ``--kilobytes`` KB into a fresh folder, once with
``atomic_write`` as it is (the file synced, renamed, then its folder synced) and once with the
folder sync left out, interleaved so that both see the same disk load. The ratio within a run is
the figure to read; the machine and its disk may be shared.

    .venv/bin/python benchmarks/bench_atomic_write.py --rounds 5 --files 200 --kilobytes 256
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path
from unittest import mock

import raist.io
from raist.io import atomic_write


def write_files(folder: Path, files: int, payload: bytes) -> float:
    """Seconds to write ``files`` copies of ``payload`` into ``folder``."""
    start = time.perf_counter()
    for i in range(files):
        with atomic_write(folder / f"clip_{i:05d}.npz") as handle:
            handle.write(payload)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--files", type=int, default=200)
    parser.add_argument("--kilobytes", type=int, default=256, help="size of each file [KB]")
    parser.add_argument("--dir", default=None, help="where to write (default: the temp folder)")
    args = parser.parse_args()
    payload = os.urandom(args.kilobytes * 1024)
    times: dict[str, list[float]] = {"synced folder": [], "no folder sync": []}
    with tempfile.TemporaryDirectory(dir=args.dir) as root:
        for r in range(args.rounds):
            for name in times:
                folder = Path(root) / f"{r}-{name.replace(' ', '-')}"
                folder.mkdir()
                if name == "no folder sync":
                    with mock.patch.object(raist.io, "_sync_folder", lambda folder: None):
                        times[name].append(write_files(folder, args.files, payload))
                else:
                    times[name].append(write_files(folder, args.files, payload))
    base = statistics.median(times["no folder sync"])
    print(f"{args.files} files of {args.kilobytes} KB, {args.rounds} rounds (median)")
    for name, values in times.items():
        t = statistics.median(values)
        print(f"{name:>15}: {1e3 * t / args.files:7.3f} ms/file  x{t / base:.2f}")


if __name__ == "__main__":
    main()
