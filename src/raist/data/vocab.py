"""Label vocabularies shared by every stage: agent classes, stimuli, tactical behaviours, causes."""

from __future__ import annotations

#: Road-agent classes (COCO names), in the order used by ``Tracks.category``.
CATEGORIES: tuple[str, ...] = ("person", "bicycle", "car", "motorcycle", "bus", "truck")

#: Classes the paper calls vulnerable (m = 1).
VULNERABLE_CATEGORIES: frozenset[str] = frozenset({"person", "bicycle"})

#: Per-frame stimulus-driven action (HDD stimulus layer), in the order of ``Labels.stimulus``.
STIMULI: tuple[str, ...] = ("go", "stop", "deviate")

#: Tactical behaviours (HDD goal-oriented layer), in the order of the goal head.
GOALS: tuple[str, ...] = (
    "cruising",
    "intersection_passing",
    "left_turn",
    "right_turn",
    "left_lane_change",
    "right_lane_change",
    "crosswalk_passing",
)

#: Causes of a Stop / Deviate (HDD cause layer).
CAUSES: tuple[str, ...] = (
    "congestion",
    "crossing_vehicle",
    "crossing_pedestrian",
    "parked_vehicle",
    "sign",
    "red_light",
)

#: Causes whose risk object is a road agent (the four columns of the paper's Table I).
AGENT_CAUSES: tuple[str, ...] = (
    "crossing_vehicle",
    "crossing_pedestrian",
    "parked_vehicle",
    "congestion",
)

#: Classes of the cause head: ``"none"`` (a Go clip) followed by ``CAUSES``.
CAUSE_CLASSES: tuple[str, ...] = ("none", *CAUSES)

#: Index of each vulnerable class in ``CATEGORIES``.
VULNERABLE_INDICES: frozenset[int] = frozenset(
    i for i, name in enumerate(CATEGORIES) if name in VULNERABLE_CATEGORIES
)


def category_index(name: str) -> int:
    """Index of an agent class in ``CATEGORIES``.

    Raises:
        ValueError: naming the known classes when ``name`` is not one.
    """
    try:
        return CATEGORIES.index(name)
    except ValueError:
        raise ValueError(f"unknown agent class {name!r}; expected one of {CATEGORIES}") from None
