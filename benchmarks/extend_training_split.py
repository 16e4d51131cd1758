"""More training clips, the same held-out clips: the splits of a dataset resumed with more clips.

``raist simulate`` with the same settings and a larger ``--clips`` resumes a dataset: clip ``i``
is a pure function of (seed, i), so the first clips are the bytes of the smaller run, and every
network keeps its split. The resumed run's ``splits.json`` also grows its validation and test
splits. For a learning curve past the size of the benchmark of record, this script rewrites the
larger dataset's ``splits.json`` so that its validation and test splits are the base dataset's,
clip for clip, and its training split holds every training clip of the larger run; the new
validation and test clips are left out of every split. Tables made on it compare with the base's
clip for clip.

    cp -al data/standard/clips data/standard2x/clips   # and the small files, then resume:
    raist simulate --preset standard --clips 9600 --out data/standard2x --workers 2
    python benchmarks/extend_training_split.py --base data/standard --extended data/standard2x
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from raist.io import write_json


def extended_splits(base: dict[str, list[str]],
                    extended: dict[str, list[str]]) -> dict[str, list[str]]:
    """The training split of ``extended`` with the validation and test splits of ``base``.

    Raises:
        ValueError: a base clip that the extended dataset does not hold in the same split
            (the two are not one run at two sizes).
    """
    for name, ids in base.items():
        missing = sorted(set(ids) - set(extended.get(name, [])))
        if missing:
            raise ValueError(f"{len(missing)} clips of the base {name} split (e.g. {missing[0]}) "
                             f"are not in the extended dataset's {name} split: the extended "
                             "dataset must be the base run resumed with more --clips")
    return {"train": list(extended["train"]), "val": list(base["val"]),
            "test": list(base["test"])}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, required=True, help="the benchmark of record")
    parser.add_argument("--extended", type=Path, required=True,
                        help="the same run resumed with more --clips (rewritten in place)")
    args = parser.parse_args(argv)
    try:
        base = json.loads((args.base / "splits.json").read_text())
        ext = json.loads((args.extended / "splits.json").read_text())
        splits = extended_splits(base, ext)
    except (OSError, ValueError) as err:
        print(f"extend_training_split: {err}", file=sys.stderr)
        return 2
    write_json(args.extended / "splits.json", splits)
    print(f"{args.extended}/splits.json: train {len(base['train'])} -> {len(splits['train'])} "
          f"clips; val {len(splits['val'])} and test {len(splits['test'])} as in {args.base} "
          f"({len(ext['val']) + len(ext['test']) - len(base['val']) - len(base['test'])} new "
          "held-out clips left out)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
