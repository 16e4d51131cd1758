"""World-frame scene description handed from the SUMO episode to the camera and renderer.

World frame: x east, y north, z up [m] (SUMO network coordinates). Headings are radians,
counter-clockwise from +x (convert SUMO's degrees clockwise from north with
``heading_from_sumo_angle``). Agent positions are the centre of the agent's footprint
(SUMO reports the front-bumper centre for vehicles: shift back by half the length).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

#: Height of the ego camera above the road [m].
CAMERA_HEIGHT = 1.5
#: Forward offset of the camera from the ego footprint centre [m] (windscreen).
CAMERA_FORWARD = 0.5


def heading_from_sumo_angle(angle_deg: float) -> float:
    """Heading [rad, CCW from +x] from a SUMO angle [deg, clockwise from north]."""
    return math.radians(90.0 - angle_deg)


@dataclass(frozen=True)
class AgentState:
    """One road agent in one frame (world frame)."""

    track_id: int  # stable id within the clip
    category: int  # index into raist.data.vocab.CATEGORIES
    x: float  # footprint centre, east [m]
    y: float  # footprint centre, north [m]
    heading: float  # [rad], CCW from +x
    length: float  # along the heading [m]
    width: float  # [m]
    height: float  # [m]
    color: tuple[int, int, int] = (128, 128, 128)  # RGB body colour


@dataclass(frozen=True)
class EgoState:
    """The ego vehicle in one frame (world frame)."""

    x: float  # footprint centre, east [m]
    y: float  # footprint centre, north [m]
    heading: float  # [rad], CCW from +x
    speed: float  # [m/s]
    length: float = 4.5  # [m]
    width: float = 1.8  # [m]


@dataclass(frozen=True)
class TrafficLight:
    """One signal head in one frame."""

    x: float  # east [m]
    y: float  # north [m]
    state: str  # "r", "y" or "g" (SUMO's lower-case letters; "G" counts as "g")


@dataclass
class RoadGeometry:
    """Static geometry of a network, built once per network.

    Polygons are float [P, 2] arrays of world (x, y) [m], closed implicitly.
    """

    roads: list[np.ndarray] = field(default_factory=list)  # driving-lane and junction surfaces
    sidewalks: list[np.ndarray] = field(default_factory=list)  # pedestrian surfaces
    crossings: list[np.ndarray] = field(default_factory=list)  # zebra areas (striped)
    lane_markings: list[np.ndarray] = field(default_factory=list)  # polylines [P, 2]
    stop_lines: list[np.ndarray] = field(default_factory=list)  # polylines [P, 2]
    bounds: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)  # xmin, ymin, xmax, ymax


@dataclass
class FrameScene:
    """What the camera sees at one frame."""

    ego: EgoState
    agents: list[AgentState]
    lights: list[TrafficLight] = field(default_factory=list)
