"""The plan of a simulated dataset: the network and template of each clip, each network's split.

Every function here is pure: it depends on the settings alone, never on which clips exist yet,
so shards, resumed runs and a final merge agree.
"""

from __future__ import annotations

import hashlib

import numpy as np

from raist.sim.config import SCENARIOS, SimConfig
from raist.sim.network import DEFAULT_FAMILIES, NetworkSpec


def stable_hash(*parts: object) -> int:
    """A 60-bit integer hash of ``parts`` (their ``repr``) that is the same on every machine."""
    return int(hashlib.sha256(repr(parts).encode()).hexdigest()[:15], 16)


def plan_families(cfg: SimConfig) -> list[str]:
    """Families clips are drawn from (sorted): ``cfg.families`` and the test ones.

    Settings that name no families draw from ``DEFAULT_FAMILIES``.
    """
    return sorted(set(cfg.families or DEFAULT_FAMILIES) | set(cfg.test_families))


def network_spec(cfg: SimConfig, fam: str, k: int) -> NetworkSpec:
    """The ``k``-th network of family ``fam``: its seed is a hash of (master seed, family, k).

    Two datasets made with different master seeds therefore never share a road network.
    """
    return NetworkSpec(fam, stable_hash("network", cfg.seed, fam, k) % 1_000_000)


def clip_plan(cfg: SimConfig, index: int) -> tuple[str, int, str]:
    """(family, network seed, template) of clip ``index``: a pure function of (seed, index)."""
    rng = np.random.default_rng(stable_hash("plan", cfg.seed, index))
    fams = plan_families(cfg)
    fam = fams[int(rng.integers(len(fams)))]
    k = int(rng.integers(cfg.networks_per_family))
    names = [s for s in SCENARIOS if cfg.mix.get(s, 0.0) > 0]
    w = np.asarray([cfg.mix[s] for s in names], float)
    template = names[int(rng.choice(len(names), p=w / w.sum()))]
    return fam, network_spec(cfg, fam, k).seed, template


def clip_id(cfg: SimConfig, index: int) -> str:
    """Id of clip ``index`` of the run with ``cfg.seed``."""
    return f"s{cfg.seed}-{index:06d}"


def network_roles(cfg: SimConfig) -> dict[str, str]:
    """Split ("train", "val" or "test") of every network the plan can draw, by network name.

    Every network of a ``test_families`` family is test. Of each other family's
    ``networks_per_family`` networks (a seeded permutation), ``test_networks_per_family`` are
    test, about ``val_fraction`` of the rest (at least one) are validation, and the others
    train. Without test families and test networks, test takes as many networks per family as
    validation does, so that a dataset always has a test split of unseen networks.
    """
    held = set(cfg.test_families)
    n = cfg.networks_per_family
    roles: dict[str, str] = {}
    for fam in plan_families(cfg):
        names = [network_spec(cfg, fam, k).name for k in range(n)]
        if fam in held:
            roles.update((name, "test") for name in names)
            continue
        perm = [names[i] for i in np.random.default_rng(stable_hash("roles", cfg.seed, fam))
                .permutation(n)]
        n_test = cfg.test_networks_per_family
        n_val = int(round(cfg.val_fraction * (n - n_test)))
        if cfg.val_fraction > 0 and n - n_test >= 2:
            n_val = max(1, n_val)
        if not held and n_test == 0:
            n_test = n_val if n - 2 * n_val >= 1 else 0
        for j, name in enumerate(perm):
            roles[name] = "test" if j < n_test else "val" if j < n_test + n_val else "train"
    return roles
