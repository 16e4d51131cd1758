"""More training clips from another run, the same held-out clips: one dataset out of two.

``raist simulate`` draws every clip of a run from the same families and master seed. To train
on clips of other families (e.g. ``--family varied``, the layout randomisation) while keeping
the validation and test clips of a benchmark of record, this script builds a third dataset
folder whose clips are the base's and the extra run's, hard-linked (copied where links are not
possible): its validation and test splits are the base's, clip for clip, and its training split
is the base's followed by every clip of the extra run (or those listed by ``--extra-ids``). Its
feature caches hold the base's cached features (hard-linked too), so only the extra clips are
extracted again. Tables made on it
compare with the base's clip for clip.

With ``--split NAME`` the extra clips become a split of their own instead (e.g. ``val_family``:
a validation split of a network family that neither training nor test holds, on which a
choice for an unseen family can be made; ``raist identify --split val_family``), and the
base's three splits stay as they are.

    raist simulate --out data/varied --clips 2500 --seed 5 --family varied \
        --test-networks-per-family 0 --mix crossing_vehicle=3,crossing_pedestrian=2,...
    python benchmarks/add_training_clips.py --base data/standard --extra data/varied \
        --out data/standard-varied
    python benchmarks/add_training_clips.py --base data/standard --extra data/varied \
        --out data/standard-valfam --split val_family
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from raist.data.store import all_manifests, read_manifest
from raist.io import atomic_write, link_or_copy, write_json


def _rows(folder: Path) -> list[dict[str, Any]]:
    manifests = all_manifests(folder)
    if not manifests:
        raise ValueError(f"{folder} has no manifest.jsonl; is it a dataset folder written by "
                         "`raist simulate --out`?")
    return [row for m in manifests for row in read_manifest(m)]


def merged_splits(base: dict[str, list[str]], extra_ids: list[str],
                  split: str = "train") -> dict[str, list[str]]:
    """The base's splits with ``extra_ids`` appended to its training split, or as ``split``.

    Raises:
        ValueError: an extra clip id that the base already holds (the two runs share a master
            seed: give the extra run another ``--seed``).
    """
    held = {cid for ids in base.values() for cid in ids}
    clash = sorted(set(extra_ids) & held)
    if clash:
        raise ValueError(f"{len(clash)} clip ids of the extra run (e.g. {clash[0]}) are in the "
                         "base already: simulate the extra clips with another --seed")
    out = {name: list(ids) for name, ids in base.items()}
    if split == "train":
        out["train"] = [*base["train"], *extra_ids]
    elif split in base:
        raise ValueError(f"--split {split!r} is a split of the base already; name a new one "
                         "(e.g. val_family), or 'train' to add training clips")
    else:
        out[split] = list(extra_ids)
    return out


def _kept(rows: list[dict[str, Any]], ids_file: Path) -> list[dict[str, Any]]:
    """The rows of the clips listed in ``ids_file`` (one clip id per line), in their order.

    Raises:
        ValueError: a listed id that the extra run does not hold, or an empty list.
    """
    wanted = [line.strip() for line in ids_file.read_text().splitlines() if line.strip()]
    if not wanted:
        raise ValueError(f"--extra-ids {ids_file} lists no clip id")
    have = {row["clip_id"] for row in rows}
    missing = [cid for cid in wanted if cid not in have]
    if missing:
        raise ValueError(f"--extra-ids {ids_file}: {len(missing)} ids (e.g. {missing[0]}) are "
                         "not clips of the extra run; list ids of its manifest.jsonl")
    keep = set(wanted)
    return [row for row in rows if row["clip_id"] in keep]


def merge(base: Path, extra: Path, out: Path, split: str = "train",
          extra_ids: Path | None = None) -> dict[str, list[str]]:
    """Write the merged dataset ``out`` (see the module docstring); return its splits.

    ``extra_ids``: a file of clip ids; only those clips of the extra run join (default: all).
    """
    splits_file = base / "splits.json"
    if not splits_file.is_file():
        raise ValueError(f"{splits_file} is missing: the base must be a finished dataset")
    base_rows, extra_rows = _rows(base), _rows(extra)
    dropped: set[str] = set()
    if extra_ids is not None:
        kept = _kept(extra_rows, extra_ids)
        dropped = {row["clip_id"] for row in extra_rows} - {row["clip_id"] for row in kept}
        extra_rows = kept
    splits = merged_splits(json.loads(splits_file.read_text()),
                           [row["clip_id"] for row in extra_rows], split)
    if out.resolve() in (base.resolve(), extra.resolve()):
        raise ValueError(f"--out {out} must be a new folder, not one of the inputs")
    for folder, rows in ((base, base_rows), (extra, extra_rows)):
        for row in rows:
            link_or_copy(folder / row["path"], out / row["path"])
        left_out = dropped if folder == extra else set()
        for sub in ("networks", "features"):
            if (folder / sub).is_dir():
                for src in (folder / sub).rglob("*"):
                    if src.is_file() and src.stem not in left_out:
                        link_or_copy(src, out / src.relative_to(folder))
    record = json.loads((base / "dataset.json").read_text())
    record["extra_training_clips" if split == "train" else f"extra_split_{split}"] = {
        "from": str(extra), "clips": len(extra_rows),
        "config": json.loads((extra / "dataset.json").read_text())["config"]}
    write_json(out / "dataset.json", record)
    with atomic_write(out / "manifest.jsonl", "w") as f:
        for row in (*base_rows, *extra_rows):
            f.write(json.dumps(row, sort_keys=True) + "\n")
    write_json(out / "splits.json", splits)
    return splits


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", type=Path, required=True, help="the benchmark of record")
    parser.add_argument("--extra", type=Path, required=True,
                        help="a finished run whose every clip joins --split (default: the "
                             "training split)")
    parser.add_argument("--out", type=Path, required=True, help="the merged dataset (new)")
    parser.add_argument("--split", default="train",
                        help="the split the extra clips join: 'train' (default), or a new "
                             "split of their own, e.g. val_family")
    parser.add_argument("--extra-ids", type=Path, default=None, metavar="FILE",
                        help="only the extra run's clips listed in FILE (one id per line) join "
                             "(default: every clip)")
    args = parser.parse_args(argv)
    try:
        splits = merge(args.base, args.extra, args.out, args.split, args.extra_ids)
    except (OSError, ValueError, KeyError) as err:
        print(f"add_training_clips: {err}", file=sys.stderr)
        return 2
    sizes = ", ".join(f"{name} {len(ids)}" for name, ids in splits.items())
    print(f"{args.out}: {sizes} clips (val and test as in {args.base})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
