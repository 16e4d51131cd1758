"""Agent classes and random background demand (vehicles of five classes and pedestrians)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from raist.data.vocab import category_index
from raist.io import write_text
from raist.sim.netinfo import NetInfo


@dataclass(frozen=True)
class AgentClass:
    """A SUMO vehicle type standing for one ``vocab.CATEGORIES`` class."""

    type_id: str  # SUMO vType id
    category: str  # raist class name
    vclass: str  # SUMO vehicle class
    length: float  # [m]
    width: float  # [m]
    height: float  # [m]
    max_speed: float  # [m/s]
    weight: float  # share in the background vehicle mix [-]


#: Vehicle classes of the background traffic (persons are added separately).
VEHICLE_CLASSES: tuple[AgentClass, ...] = (
    AgentClass("car", "car", "passenger", 4.5, 1.8, 1.5, 16.0, 0.62),
    AgentClass("motorcycle", "motorcycle", "motorcycle", 2.2, 0.8, 1.5, 16.0, 0.1),
    AgentClass("bus", "bus", "bus", 12.0, 2.5, 3.2, 14.0, 0.07),
    AgentClass("truck", "truck", "truck", 8.0, 2.5, 3.4, 14.0, 0.09),
    AgentClass("bicycle", "bicycle", "bicycle", 1.7, 0.65, 1.7, 5.5, 0.12),
)
#: The ego vehicle (a car driven without random imperfection).
EGO_CLASS = AgentClass("ego", "car", "passenger", 4.5, 1.8, 1.5, 16.0, 0.0)
#: Pedestrians.
PERSON_CLASS = AgentClass("ped", "person", "pedestrian", 0.3, 0.5, 1.72, 1.4, 0.0)

TYPE_CATEGORY: dict[str, int] = {
    c.type_id: category_index(c.category) for c in (*VEHICLE_CLASSES, EGO_CLASS, PERSON_CLASS)
}
TYPE_SIZE: dict[str, tuple[float, float, float]] = {
    c.type_id: (c.length, c.width, c.height) for c in (*VEHICLE_CLASSES, EGO_CLASS, PERSON_CLASS)
}


def types_file(cache_dir: str | Path) -> Path:
    """Write (once) the SUMO additional file with the vehicle and person types."""
    path = Path(cache_dir) / "vtypes.add.xml"
    if path.is_file():
        return path
    lines = ["<additional>"]
    for c in VEHICLE_CLASSES:
        lines.append(
            f'  <vType id="{c.type_id}" vClass="{c.vclass}" length="{c.length}" '
            f'width="{c.width}" height="{c.height}" maxSpeed="{c.max_speed}" sigma="0.5" '
            f'speedFactor="normc(1,0.1,0.8,1.2)"/>'
        )
    e = EGO_CLASS
    lines.append(
        f'  <vType id="{e.type_id}" vClass="{e.vclass}" length="{e.length}" width="{e.width}" '
        f'height="{e.height}" maxSpeed="{e.max_speed}" sigma="0" speedFactor="1"/>'
    )
    p = PERSON_CLASS
    lines.append(
        f'  <vType id="{p.type_id}" vClass="pedestrian" length="{p.length}" width="{p.width}" '
        f'height="{p.height}" maxSpeed="{p.max_speed}" speedFactor="normc(1,0.1,0.7,1.3)"/>'
    )
    lines.append("</additional>")
    write_text(path, "\n".join(lines) + "\n")
    return path


def choice_cdf(p: np.ndarray) -> np.ndarray:
    """The cumulative table of probabilities ``p`` that ``draw`` samples, as numpy builds it."""
    cdf = np.asarray(p, np.float64).cumsum()
    cdf /= cdf[-1]
    return cdf


def draw(rng: np.random.Generator, cdf: np.ndarray) -> int:
    """An index drawn with the probabilities behind ``cdf`` (from ``choice_cdf``).

    The draw of ``rng.choice(len(p), p=p)``: one ``rng.random()`` located in the cumulative
    table, without the argument checks that make ``choice`` ten times slower.
    """
    return int(cdf.searchsorted(rng.random(), side="right"))


#: Grey levels of the grey body colours.
GREYS = (30, 60, 140, 190, 230)
#: Cumulative shares of the background vehicle classes (for ``draw``).
_WEIGHTS = np.asarray([c.weight for c in VEHICLE_CLASSES])
CLASS_CDF = choice_cdf(_WEIGHTS / _WEIGHTS.sum())


def random_color(rng: np.random.Generator) -> tuple[int, int, int]:
    """A body colour: mostly greys/whites/blacks, some saturated colours."""
    if rng.random() < 0.55:
        g = GREYS[int(rng.integers(len(GREYS)))]  # the draw of rng.choice(GREYS)
        return (g, g, g)
    hue = rng.integers(0, 3)
    base = rng.integers(40, 120, size=3)
    base[hue] = rng.integers(160, 240)
    return (int(base[0]), int(base[1]), int(base[2]))


#: Scale of the preference for background origins near the scenario's junction [m].
NEAR_SCALE = 150.0


def add_background(ts: object, info: NetInfo, rng: np.random.Generator, num_vehicles: int,
                   num_persons: int, near: tuple[float, float] | None = None) -> None:
    """Insert random-route background vehicles and pedestrians at random positions.

    Args:
        ts: the libsumo module.
        info: the network.
        rng: seeded generator.
        num_vehicles: vehicles to insert.
        num_persons: pedestrians to insert.
        near: a point (the scenario's junction) that origins prefer, with weight
            exp(-distance / ``NEAR_SCALE``) per edge; None = uniform.
    """
    edges, mids = info.edge_table
    if near is None:
        p_edge = np.full(len(edges), 1.0 / len(edges))
    else:
        w = np.exp(-np.linalg.norm(mids - np.asarray(near), axis=1) / NEAR_SCALE)
        p_edge = w / w.sum()
    edge_cdf = choice_cdf(p_edge)
    for k in range(num_vehicles):
        cls = VEHICLE_CLASSES[draw(rng, CLASS_CDF)]
        for _ in range(5):
            a = edges[draw(rng, edge_cdf)]
            b = edges[int(rng.integers(len(edges)))]  # the draw of rng.choice(edges)
            if a == b:
                continue
            route = ts.simulation.findRoute(a, b, vType=cls.type_id)  # type: ignore[attr-defined]
            if len(route.edges) >= 2:
                break
        else:
            continue
        vid, rid = f"bg{k}", f"bgr{k}"
        ts.route.add(rid, list(route.edges))  # type: ignore[attr-defined]
        pos = float(rng.uniform(0.0, 0.9)) * info.edges[a].length
        ts.vehicle.add(vid, rid, typeID=cls.type_id, departPos=f"{pos:.1f}",  # type: ignore[attr-defined]
                       departSpeed="max", departLane="random")
        ts.vehicle.setColor(vid, (*random_color(rng), 255))  # type: ignore[attr-defined]
    for k in range(num_persons):
        a = edges[draw(rng, edge_cdf)]
        e = info.edges[a]
        rev = info.reverse(a)
        pid = f"bp{k}"
        if rev is not None and a in info.crossed.get(e.dst, ()) and rng.random() < 0.5:
            # walk to the end of the block and cross the road on the zebra there
            ts.person.add(pid, a, pos=float(rng.uniform(0.3, 0.9)) * e.length, typeID="ped")  # type: ignore[attr-defined]
            ts.person.appendWalkingStage(pid, [a, rev], arrivalPos=float(rng.uniform(3.0, 20.0)))  # type: ignore[attr-defined]
        else:
            p0, p1 = rng.uniform(1.0, e.length - 1.0, size=2)
            ts.person.add(pid, a, pos=float(p0), typeID="ped")  # type: ignore[attr-defined]
            ts.person.appendWalkingStage(pid, [a], arrivalPos=float(p1))  # type: ignore[attr-defined]
        ts.person.setColor(pid, (*random_color(rng), 255))  # type: ignore[attr-defined]
