"""Procedural urban networks: seeded grids in named families, built with SUMO's netconvert.

A network is a grid of junctions joined by two-way roads with sidewalks. Each junction of degree
>= 3 is a traffic light, a priority junction (minor roads yield; most carry zebra crossings where
cars must yield to pedestrians), an all-way stop or a two-way stop. Every family guarantees at
least one junction of each kind so that every scenario template fits every network. Families
differ in size, block length, lanes, speed limits and junction mix, so that a test split can use
a family never trained on.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raist.io import write_text

#: Junction kinds of degree >= 3 nodes, as SUMO node types.
JUNCTION_KINDS: tuple[str, ...] = ("traffic_light", "priority", "allway_stop", "priority_stop")


@dataclass(frozen=True)
class Family:
    """Ranges a family of networks is drawn from."""

    nx: tuple[int, int]  # junction columns, inclusive range [-]
    ny: tuple[int, int]  # junction rows, inclusive range [-]
    block: tuple[float, float]  # distance between neighbouring junctions [m]
    lanes_major: tuple[int, ...]  # lanes per direction on major (even-row) roads [-]
    lanes_minor: tuple[int, ...]  # lanes per direction on the other roads [-]
    speed_major: tuple[float, ...]  # speed limits on major roads [m/s]
    speed_minor: tuple[float, ...]  # speed limits on the other roads [m/s]
    kind_weights: tuple[float, float, float, float]  # weights of JUNCTION_KINDS [-]
    jitter: float  # random displacement of junctions [m]


#: The named network families.
FAMILIES: dict[str, Family] = {
    "grid_small": Family((3, 3), (3, 3), (75.0, 95.0), (1,), (1,), (11.11,), (8.33, 11.11),
                         (1.0, 2.0, 1.0, 1.0), 0.0),
    "grid_large": Family((4, 5), (4, 5), (85.0, 120.0), (1, 2), (1,), (11.11, 13.89),
                         (8.33, 11.11), (1.5, 2.0, 1.0, 1.0), 0.0),
    "arterial": Family((4, 5), (3, 3), (90.0, 130.0), (2, 3), (1,), (13.89,), (8.33,),
                       (2.0, 1.5, 0.5, 1.5), 0.0),
    "suburb": Family((3, 4), (3, 4), (70.0, 100.0), (1,), (1,), (8.33,), (8.33,),
                     (0.5, 2.0, 2.0, 1.0), 6.0),
    # Layout randomisation for training: sizes, blocks, lanes and speeds spanning the other
    # families' ranges, every junction kind equally likely, and junctions displaced by up to
    # 8 m, so that roads meet at angles other than 90 degrees. Only drawn when asked for
    # (``raist simulate --family varied``).
    "varied": Family((3, 5), (3, 4), (70.0, 130.0), (1, 2, 3), (1,), (8.33, 11.11, 13.89),
                     (8.33, 11.11), (1.0, 1.0, 1.0, 1.0), 8.0),
    # A family for validation that no training set uses, ``varied`` included: blocks shorter
    # than any other family's, lights and all-way stops 73 % of the junctions drawn past the
    # guaranteed ones (40-50 % elsewhere), junctions displaced by up to 4 m. Only drawn when
    # asked for (``raist simulate --family town``).
    "town": Family((3, 4), (3, 4), (60.0, 80.0), (1, 2), (1,), (11.11,), (8.33,),
                   (2.0, 1.0, 2.0, 0.5), 4.0),
}

#: The families a dataset draws from when its settings name none (``SimConfig.families``
#: empty): the four of the benchmark's presets. ``varied`` and ``town`` are left out so that the
#: presets' datasets stay what they were.
DEFAULT_FAMILIES: tuple[str, ...] = ("arterial", "grid_large", "grid_small", "suburb")


@dataclass(frozen=True)
class NetworkSpec:
    """One network: a family and a seed."""

    family: str
    seed: int

    @property
    def name(self) -> str:
        """Network id, e.g. ``grid_small-3``."""
        return f"{self.family}-{self.seed}"


def family(name: str) -> Family:
    """The ``Family`` called ``name``.

    Raises:
        ValueError: naming the known families.
    """
    try:
        return FAMILIES[name]
    except KeyError:
        raise ValueError(
            f"family {name!r} is unknown; known families: {', '.join(FAMILIES)}"
        ) from None


def _node_id(i: int, j: int) -> str:
    return f"n{i}_{j}"


def plain_xml(spec: NetworkSpec) -> tuple[str, str, str]:
    """Nodes, edges and connections (crossings) plain-XML files of a network.

    Returns:
        The three file texts.
    """
    fam = family(spec.family)
    tag = int(hashlib.sha1(spec.family.encode()).hexdigest()[:8], 16)
    rng = np.random.default_rng([spec.seed, tag])
    nx = int(rng.integers(fam.nx[0], fam.nx[1] + 1))
    ny = int(rng.integers(fam.ny[0], fam.ny[1] + 1))
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(*fam.block, size=nx - 1))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(*fam.block, size=ny - 1))])
    coords: dict[str, tuple[float, float]] = {}
    for i in range(nx):
        for j in range(ny):
            jit = rng.uniform(-fam.jitter, fam.jitter, size=2) if fam.jitter else np.zeros(2)
            coords[_node_id(i, j)] = (float(xs[i] + jit[0]), float(ys[j] + jit[1]))
    degree = {n: 0 for n in coords}
    roads: list[tuple[str, str, bool]] = []  # (a, b, major)
    for j in range(ny):
        for i in range(nx - 1):
            roads.append((_node_id(i, j), _node_id(i + 1, j), j % 2 == 0))
    for i in range(nx):
        for j in range(ny - 1):
            roads.append((_node_id(i, j), _node_id(i, j + 1), False))
    for a, b, _ in roads:
        degree[a] += 1
        degree[b] += 1
    junctions = [n for n in coords if degree[n] >= 3]
    # one priority junction where a major road passes (minor roads yield there), then one
    # junction of each other kind, then a random mix
    on_major = [_node_id(i, j) for j in range(0, ny, 2) for i in range(1, nx - 1)]
    first = on_major[int(rng.integers(len(on_major)))]
    rest = [n for n in junctions if n != first]
    rng.shuffle(rest)
    weights = np.asarray(fam.kind_weights, float)
    kinds = list(JUNCTION_KINDS[:1] + JUNCTION_KINDS[2:]) + list(
        rng.choice(JUNCTION_KINDS, size=max(0, len(rest) - len(JUNCTION_KINDS) + 1),
                   p=weights / weights.sum())
    )
    kind_of = {first: "priority", **dict(zip(rest, kinds, strict=False))}
    major_lanes = int(rng.choice(fam.lanes_major))
    minor_lanes = int(rng.choice(fam.lanes_minor))
    major_speed = float(rng.choice(fam.speed_major))
    minor_speed = float(rng.choice(fam.speed_minor))

    nodes = ["<nodes>"]
    for n, (x, y) in coords.items():
        kind = kind_of.get(n, "priority")
        nodes.append(f'  <node id="{n}" x="{x:.2f}" y="{y:.2f}" type="{kind}"/>')
    nodes.append("</nodes>")
    edges = ["<edges>"]
    crossings = ["<connections>"]
    for a, b, major in roads:
        lanes, speed, prio = (
            (major_lanes, major_speed, 3) if major else (minor_lanes, minor_speed, 2)
        )
        for u, v in ((a, b), (b, a)):
            edges.append(
                f'  <edge id="{u}-{v}" from="{u}" to="{v}" numLanes="{lanes}" '
                f'speed="{speed:.2f}" priority="{prio}"/>'
            )
        for n in (a, b):
            if kind_of.get(n) in ("priority", "traffic_light"):
                crossings.append(
                    f'  <crossing node="{n}" edges="{a}-{b} {b}-{a}" priority="true"/>'
                )
    edges.append("</edges>")
    crossings.append("</connections>")
    return "\n".join(nodes) + "\n", "\n".join(edges) + "\n", "\n".join(crossings) + "\n"


def netconvert_binary() -> str:
    """Path of the ``netconvert`` binary of the eclipse-sumo package."""
    import sumo

    path = os.path.join(sumo.SUMO_HOME, "bin", "netconvert")
    if not os.path.exists(path):
        raise FileNotFoundError(
            f"netconvert not found at {path}; install eclipse-sumo==1.28.0 into this environment"
        )
    return path


def build_network(spec: NetworkSpec, cache_dir: str | Path) -> Path:
    """Build (or reuse) the ``.net.xml`` of ``spec`` under ``cache_dir``.

    The result is cached as ``cache_dir/<family>-<seed>.net.xml`` and written atomically, so
    concurrent workers may build the same network.

    Returns:
        Path of the net file.
    """
    cache = Path(cache_dir)
    net = cache / f"{spec.name}.net.xml"
    if net.is_file():
        return net
    cache.mkdir(parents=True, exist_ok=True)
    texts = plain_xml(spec)
    tag = f"{os.getpid()}"
    paths = [cache / f".{spec.name}.{tag}.{k}.xml" for k in ("nod", "edg", "con")]
    for path, text in zip(paths, texts, strict=True):
        write_text(path, text)
    tmp_net = cache / f".{spec.name}.{tag}.net.xml"
    cmd = [
        netconvert_binary(),
        "--node-files", str(paths[0]), "--edge-files", str(paths[1]),
        "--connection-files", str(paths[2]),
        "--sidewalks.guess", "--walkingareas", "--no-turnarounds",
        "--junctions.corner-detail", "3", "--no-warnings",
        "--xml-validation", "never",  # our own plain XML; checking it costs a quarter of the run
        "--output-file", str(tmp_net),
    ]
    try:
        res = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if res.returncode != 0:
            raise RuntimeError(
                f"netconvert failed for network {spec.name} (exit {res.returncode}): "
                f"{res.stderr.strip()[-500:]}"
            )
        os.replace(tmp_net, net)
    finally:
        for p in (*paths, tmp_net):
            p.unlink(missing_ok=True)
    return net
