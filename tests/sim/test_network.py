"""Procedural networks: families, seeds, junction kinds, zebras, caching."""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from raist.sim.netinfo import NetInfo, turn_angle
from raist.sim.network import FAMILIES, JUNCTION_KINDS, NetworkSpec, build_network, plain_xml


def test_same_seed_same_network_other_seed_other_network() -> None:
    a = plain_xml(NetworkSpec("grid_large", 1))
    assert a == plain_xml(NetworkSpec("grid_large", 1))
    assert a != plain_xml(NetworkSpec("grid_large", 2))


def test_unknown_family_names_the_known_ones() -> None:
    with pytest.raises(ValueError, match="grid_small"):
        plain_xml(NetworkSpec("moon_base", 0))


@pytest.mark.parametrize("name", sorted(FAMILIES))
def test_every_family_has_every_junction_kind_and_yielding_zebras(name: str,
                                                                   tmp_path: Path) -> None:
    info = NetInfo.load(build_network(NetworkSpec(name, 0), tmp_path))
    for kind in JUNCTION_KINDS:
        assert info.junctions(kind), f"{name}: no {kind} junction"
    # a priority junction where a major road passes (so a minor approach must yield)
    assert any(any(o.priority > e.priority for o in info.incoming(n))
               for n in info.junctions("priority") for e in info.incoming(n))
    zebra_nodes = [n for n in info.junctions("priority") if info.crossed.get(n)]
    assert zebra_nodes
    text = Path(info.path).read_text()
    assert 'function="crossing"' in text and 'allow="pedestrian"' in text  # sidewalks
    geo = info.geometry
    assert geo.roads and geo.sidewalks and geo.crossings and geo.lane_markings and geo.stop_lines
    assert all(p.shape[1] == 2 for p in geo.roads)


def test_town_blocks_are_shorter_than_every_other_familys() -> None:
    town = FAMILIES["town"]
    assert all(town.block[0] < fam.block[0] for name, fam in FAMILIES.items() if name != "town")
    nodes, edges, _ = plain_xml(NetworkSpec("town", 3))
    xy = {m[1]: (float(m[2]), float(m[3]))
          for m in re.finditer(r'<node id="(\w+)" x="([-\d.]+)" y="([-\d.]+)"', nodes)}
    roads = re.findall(r'from="(\w+)" to="(\w+)"', edges)
    lengths = [math.dist(xy[a], xy[b]) for a, b in roads]
    slack = 2 * town.jitter * math.sqrt(2)  # both ends displaced
    assert len(roads) > 0 and len(xy) >= 9
    assert town.block[0] - slack <= min(lengths) and max(lengths) <= town.block[1] + slack


def test_built_networks_are_cached(tmp_path: Path) -> None:
    spec = NetworkSpec("grid_small", 5)
    path = build_network(spec, tmp_path)
    mtime = path.stat().st_mtime_ns
    assert build_network(spec, tmp_path) == path and path.stat().st_mtime_ns == mtime
    assert sorted(p.name for p in tmp_path.iterdir()) == ["grid_small-5.net.xml"]


def test_turn_angles_on_the_grid(tmp_path: Path) -> None:
    info = NetInfo.load(build_network(NetworkSpec("grid_small", 0), tmp_path))
    east, north, south = (info.edges["n0_1-n1_1"], info.edges["n1_1-n1_2"],
                          info.edges["n1_1-n1_0"])
    assert turn_angle(east, north) == pytest.approx(math.pi / 2, abs=0.05)  # left
    assert turn_angle(east, south) == pytest.approx(-math.pi / 2, abs=0.05)  # right
    assert turn_angle(east, info.edges["n1_1-n2_1"]) == pytest.approx(0.0, abs=0.05)
