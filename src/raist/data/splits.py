"""Dataset splits: held-out network families for test, whole networks for validation."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def _check_entries(entries: Sequence[dict[str, Any]]) -> None:
    for n, e in enumerate(entries):
        for name in ("clip_id", "family", "network"):
            if not isinstance(e, dict) or not isinstance(e.get(name), str):
                got = e.get(name) if isinstance(e, dict) else e
                raise ValueError(f"manifest row {n}: field {name!r} expected a string, got "
                                 f"{got!r:.80}; rows written by raist simulate have it")


def make_splits(entries: Sequence[dict[str, Any]], *, test_families: Sequence[str] = (),
                val_fraction: float = 0.15, seed: int = 0,
                roles: Mapping[str, str] | None = None) -> dict[str, list[str]]:
    """Split manifest rows into train / val / test clip ids (each in manifest order).

    With ``roles`` (network name -> "train" / "val" / "test", e.g. from
    ``raist.sim.plan.network_roles``), each clip goes to the split of its network and the other
    arguments are not used.

    With ``test_families``, test holds every clip of those families and val takes about
    ``val_fraction`` of the remaining *networks*. Without, test and val each take about
    ``val_fraction`` of the networks (a seeded permutation), so no network is shared between
    splits; with fewer than three networks the split falls back to whole clips by index.
    Training keeps one network (or clip) at least: where the shares would take every one, val
    takes fewer, and test none where val and test cannot both leave one for training.

    Args:
        entries: manifest rows with ``clip_id``, ``family`` and ``network``.
        test_families: families held out for test.
        val_fraction: share of networks (or clips) for validation (and test) in [0, 1); below
            0.5 without ``test_families``, where test takes the same share.
        seed: seed of the permutation.
        roles: the split of every network, decided beforehand.

    Returns:
        ``{"train": [...], "val": [...], "test": [...]}``.

    Raises:
        ValueError: a bad ``val_fraction``, a row without a string ``clip_id``, ``family`` or
            ``network``, or a clip whose network has no role.
    """
    _check_entries(entries)
    if roles is not None:
        by_role: dict[str, list[str]] = {"train": [], "val": [], "test": []}
        for e in entries:
            role = roles.get(e["network"])
            if role not in by_role:
                raise ValueError(f"clip {e['clip_id']}: network {e['network']!r} has no split "
                                 f"role (got {role!r}); was it simulated with other settings?")
            by_role[role].append(e["clip_id"])
        return by_role
    if not 0.0 <= val_fraction < 1.0:
        raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction}")
    held = set(test_families)
    if not held and val_fraction >= 0.5:
        raise ValueError(f"val_fraction must be below 0.5 without test families (val and test "
                         f"each take that share, so {val_fraction} leaves no training clips); "
                         "lower it or hold out test families")
    rest = [e for e in entries if e["family"] not in held]
    nets = sorted({e["network"] for e in rest})
    rng = np.random.default_rng(seed)
    by_clip = len(nets) < 3
    units = [e["clip_id"] for e in rest] if by_clip else nets
    perm = [units[i] for i in rng.permutation(len(units))]
    n_val = int(round(val_fraction * len(units))) if units else 0
    if val_fraction > 0 and len(units) >= 2:
        n_val = max(1, n_val)
    # one unit at least stays for training; without test families test takes as many as val
    # where that leaves one, else none (as raist.sim.plan.network_roles)
    room = len(units) - 1 if held else max(1, (len(units) - 1) // 2) if len(units) > 1 else 0
    n_val = min(n_val, room)
    n_test = 0 if held or len(units) - 2 * n_val < 1 else n_val
    val = set(perm[:n_val])
    test_units = set(perm[n_val: n_val + n_test])
    split: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for e in entries:
        unit = e["clip_id"] if by_clip else e["network"]
        if e["family"] in held or unit in test_units:
            split["test"].append(e["clip_id"])
        elif unit in val:
            split["val"].append(e["clip_id"])
        else:
            split["train"].append(e["clip_id"])
    return split
