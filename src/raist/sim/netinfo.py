"""What the episode needs to know about a built network: topology, junction kinds, geometry.

``NetInfo.load`` reads a ``.net.xml`` once (per network and process) with sumolib;
``road_geometry`` turns it into the renderer's ``RoadGeometry``.
"""

from __future__ import annotations

import functools
import math
import pickle
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from raist.io import atomic_write
from raist.sim.scene import RoadGeometry


@dataclass
class EdgeInfo:
    """One normal (driving) edge."""

    id: str
    src: str  # from-node id
    dst: str  # to-node id
    length: float  # [m]
    lanes: int  # driving lanes (sidewalk excluded) [-]
    first_lane: int  # SUMO index of the rightmost driving lane (1 when a sidewalk exists)
    priority: int  # SUMO edge priority (higher = major road)
    speed: float  # speed limit [m/s]
    end_heading: float  # heading of the last shape segment [rad, CCW from +x]
    start_heading: float  # heading of the first shape segment [rad]


@dataclass
class NetInfo:
    """Topology and geometry of one network."""

    path: str
    edges: dict[str, EdgeInfo]
    node_type: dict[str, str]  # SUMO junction type per node id
    node_xy: dict[str, tuple[float, float]]
    crossed: dict[str, set[str]]  # node id -> normal edges crossed by a zebra at that node
    geometry: RoadGeometry = field(default_factory=RoadGeometry)

    def incoming(self, node: str) -> list[EdgeInfo]:
        """Edges ending at ``node``, sorted by id."""
        return sorted((e for e in self.edges.values() if e.dst == node), key=lambda e: e.id)

    def outgoing(self, node: str) -> list[EdgeInfo]:
        """Edges starting at ``node``, sorted by id."""
        return sorted((e for e in self.edges.values() if e.src == node), key=lambda e: e.id)

    def reverse(self, edge: str) -> str | None:
        """The opposite-direction edge of ``edge``, if any."""
        e = self.edges[edge]
        rid = f"{e.dst}-{e.src}"
        return rid if rid in self.edges else None

    @functools.cached_property
    def edge_table(self) -> tuple[list[str], np.ndarray]:
        """Edge ids (sorted) and the midpoints of their end nodes, float [E, 2] [m].

        Computed once per network (``raist.sim.episode.warm_up`` does it before the forks).
        """
        ids = sorted(self.edges)
        xy = self.node_xy
        mids = np.asarray([[(xy[self.edges[e].src][i] + xy[self.edges[e].dst][i]) / 2
                            for i in (0, 1)] for e in ids])
        return ids, mids

    def junctions(self, kind: str) -> list[str]:
        """Nodes of SUMO type ``kind`` with at least three incident roads, sorted."""
        return sorted(n for n, t in self.node_type.items()
                      if t == kind and len(self.incoming(n)) >= 3)

    @staticmethod
    def load_cached(path: str | Path) -> NetInfo:
        """``load`` through a pickle beside the net file (``<net>.info.pkl``, written once).

        Parsing a net file with sumolib takes a few hundred ms; every worker process needs
        each network, so the parsed form is cached (atomically) next to the net file.
        """
        net = Path(path)
        cache = net.with_name(net.name + ".info.pkl")
        if cache.is_file() and cache.stat().st_mtime_ns >= net.stat().st_mtime_ns:
            with open(cache, "rb") as handle:
                info: NetInfo = pickle.load(handle)
            info.path = str(net)
            return info
        info = NetInfo.load(net)
        with atomic_write(cache) as handle:
            pickle.dump(info, handle, protocol=pickle.HIGHEST_PROTOCOL)
        return info

    @staticmethod
    def load(path: str | Path) -> NetInfo:
        """Read a net file built by ``raist.sim.network.build_network``."""
        import sumolib

        net = sumolib.net.readNet(str(path), withInternal=True, withPedestrianConnections=True)
        edges: dict[str, EdgeInfo] = {}
        crossed: dict[str, set[str]] = {}
        for e in net.getEdges(withInternal=True):
            fn = e.getFunction()
            if fn == "crossing":
                node = e.getID()[1:].rsplit("_", 1)[0]  # ":<node>_c<k>"
                crossed.setdefault(node, set()).update(c.getID() for c in e.getCrossingEdges())
                continue
            if fn:
                continue
            lanes = e.getLanes()
            drive = [ln for ln in lanes if ln.allows("passenger")]
            if not drive:
                continue
            shape = np.asarray(drive[0].getShape(), float)
            d0, d1 = shape[1] - shape[0], shape[-1] - shape[-2]
            edges[e.getID()] = EdgeInfo(
                id=e.getID(), src=e.getFromNode().getID(), dst=e.getToNode().getID(),
                length=float(drive[0].getLength()), lanes=len(drive),
                first_lane=int(drive[0].getIndex()), priority=int(e.getPriority()),
                speed=float(drive[0].getSpeed()),
                start_heading=math.atan2(d0[1], d0[0]), end_heading=math.atan2(d1[1], d1[0]),
            )
        node_type = {n.getID(): n.getType() for n in net.getNodes()}
        node_xy = {n.getID(): tuple(map(float, n.getCoord()[:2])) for n in net.getNodes()}
        info = NetInfo(str(path), edges, node_type, node_xy, crossed)  # type: ignore[arg-type]
        info.geometry = road_geometry(net)
        return info


def turn_angle(a: EdgeInfo, b: EdgeInfo) -> float:
    """Heading change from edge ``a`` into edge ``b`` [rad], CCW positive, in (-pi, pi]."""
    d = b.start_heading - a.end_heading
    return float((d + math.pi) % (2 * math.pi) - math.pi)


def _offset(shape: np.ndarray, dist: float) -> np.ndarray:
    """Polyline shifted ``dist`` to its left [m] (per-vertex averaged normals)."""
    seg = np.diff(shape, axis=0)
    seg /= np.maximum(np.linalg.norm(seg, axis=1, keepdims=True), 1e-9)
    normals = np.stack([-seg[:, 1], seg[:, 0]], axis=1)
    vert = np.concatenate([normals[:1], normals[:-1] + normals[1:], normals[-1:]])
    vert /= np.maximum(np.linalg.norm(vert, axis=1, keepdims=True), 1e-9)
    return shape + dist * vert


def _strip(shape: np.ndarray, width: float) -> np.ndarray:
    """Polygon of a lane of ``width`` [m] around its centre polyline."""
    left, right = _offset(shape, width / 2), _offset(shape, -width / 2)
    return np.concatenate([left, right[::-1]]).astype(np.float32)


def road_geometry(net: object) -> RoadGeometry:
    """Road, sidewalk and crossing polygons, lane markings and stop lines of a sumolib net."""
    geo = RoadGeometry()
    for e in net.getEdges(withInternal=True):  # type: ignore[attr-defined]
        fn = e.getFunction()
        for ln in e.getLanes():
            shape = np.asarray(ln.getShape(), float)
            if len(shape) < 2:
                continue
            poly = _strip(shape, ln.getWidth())
            if fn == "crossing":
                geo.crossings.append(poly)
            elif fn == "walkingarea":
                continue
            elif not ln.allows("passenger"):
                if not fn:
                    geo.sidewalks.append(poly)
            elif not fn:
                geo.roads.append(poly)
        if fn:
            continue
        drive = [ln for ln in e.getLanes() if ln.allows("passenger")]
        for k, ln in enumerate(drive):
            shape = np.asarray(ln.getShape(), float)
            if len(shape) < 2:
                continue
            left = _offset(shape, ln.getWidth() / 2).astype(np.float32)
            if k < len(drive) - 1 or e.getToNode() is not None:
                geo.lane_markings.append(left)
            if e.getToNode().getType() in ("traffic_light", "allway_stop", "priority_stop"):
                end, d = shape[-1], shape[-1] - shape[-2]
                d = d / max(float(np.linalg.norm(d)), 1e-9)
                n = np.array([-d[1], d[0]]) * ln.getWidth() / 2
                geo.stop_lines.append(np.stack([end + n, end - n]).astype(np.float32))
    for node in net.getNodes():  # type: ignore[attr-defined]
        shape = np.asarray(node.getShape(), float)
        if len(shape) >= 3:
            geo.roads.append(shape[:, :2].astype(np.float32))
    for e in net.getEdges(withInternal=True):  # type: ignore[attr-defined]
        if e.getFunction() == "walkingarea":
            for ln in e.getLanes():
                shape = np.asarray(ln.getShape(), float)
                if len(shape) >= 3:
                    geo.sidewalks.append(shape[:, :2].astype(np.float32))
    (x0, y0), (x1, y1) = net.getBBoxXY()  # type: ignore[attr-defined]
    geo.bounds = (float(x0), float(y0), float(x1), float(y1))
    return geo
