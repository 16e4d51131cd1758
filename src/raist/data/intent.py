"""The ego driver's intended manoeuvre at the next junction: left, right or straight on.

Which of two crossing cars holds the ego depends on where the ego means to go: a car from the
left that goes straight on blocks an ego that goes straight on, and one from the right on the
far side of the road does not block an ego turning right. From the clip alone the manoeuvre is
often not visible, because a car that waits before a junction has not begun its turn yet. A
vehicle knows it from its navigation route, and a driver from where they are going, so raist
can take it as an input (``ModelConfig.ego_intent``). Without it the network reads "unknown",
or its own goal head's guess.

Sources, the first a clip has (``clip_intent``):

1. ``clip.meta["ego_intent"]``: one of ``INTENTS``, given with the clip (e.g. ``raist
   identify --intent``).
2. The clip's tactical-behaviour label (the goal-oriented layer of HDD, the route of the
   simulator): ``left_turn`` is "left", ``right_turn`` "right", every other behaviour
   "straight" (``intent_from_goal``).
3. Neither: None, which the network reads as "unknown".

``INTENT_DIM`` channels per clip (``intent_vector``): the one-hot of ``INTENTS`` then an
"unknown" flag. Pure numpy.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from raist.data.clip import Clip, ClipValidationError
from raist.data.vocab import GOALS

#: The manoeuvres, in the order of the first channels of ``intent_vector``.
INTENTS: tuple[str, ...] = ("left", "right", "straight")

#: Channels of ``intent_vector``: the one-hot of ``INTENTS`` and the "unknown" flag.
INTENT_DIM = len(INTENTS) + 1

#: The tactical behaviours that name a turn; every other behaviour is "straight".
TURN_GOALS: dict[str, str] = {"left_turn": "left", "right_turn": "right"}

#: Where an identification takes the intent from (``RiskConfig.intent``): "given" (the clip's,
#: ``clip_intent``), "predicted" (the network's goal head, ``GOAL_COLUMNS``) or "none"
#: (unknown for every clip).
INTENT_SOURCES: tuple[str, ...] = ("given", "predicted", "none")


def intent_from_goal(goal: str) -> str:
    """The manoeuvre of a tactical behaviour of ``vocab.GOALS``.

    Raises:
        ValueError: naming the known behaviours when ``goal`` is not one.
    """
    if goal not in GOALS:
        raise ValueError(f"unknown tactical behaviour {goal!r}; expected one of {GOALS}")
    return TURN_GOALS.get(goal, "straight")


def clip_intent(clip: Clip) -> str | None:
    """The clip's intended manoeuvre (module docstring), None when it has none.

    Raises:
        ClipValidationError: ``meta["ego_intent"]`` is not one of ``INTENTS``.
    """
    given: Any = clip.meta.get("ego_intent")
    if given is not None:
        if given not in INTENTS:
            raise ClipValidationError(
                f"clip {clip.clip_id!r}: meta 'ego_intent' expected one of {INTENTS}, got "
                f"{given!r}; fix the value or drop it to let the network read 'unknown'")
        return str(given)
    if clip.labels is not None:
        return intent_from_goal(clip.labels.goal)
    return None


def intent_vector(intent: str | None) -> np.ndarray:
    """float32 [INTENT_DIM]: the one-hot of ``intent``, or the "unknown" flag for None.

    Raises:
        ValueError: ``intent`` is neither None nor one of ``INTENTS``.
    """
    if intent is not None and intent not in INTENTS:
        raise ValueError(f"unknown intent {intent!r}; expected one of {INTENTS} or None")
    out = np.zeros(INTENT_DIM, np.float32)
    out[len(INTENTS) if intent is None else INTENTS.index(intent)] = 1.0
    return out


def with_ego_intent(clips: list[Clip], intent: str) -> list[Clip]:
    """``clips`` with ``meta["ego_intent"]`` set to ``intent`` (copies; the inputs are kept).

    For the clips of one drive whose manoeuvre the user knows (``raist identify --video
    --ego-intent``).

    Raises:
        ValueError: ``intent`` is not one of ``INTENTS``.
    """
    if intent not in INTENTS:
        raise ValueError(f"unknown intent {intent!r}; expected one of {INTENTS}")
    return [dataclasses.replace(c, meta={**c.meta, "ego_intent": intent}) for c in clips]


#: For each entry of ``INTENTS``, the columns of ``vocab.GOALS`` that mean it: a goal head's
#: probabilities summed over them give the network's own guess of the intent.
GOAL_COLUMNS: tuple[tuple[int, ...], ...] = tuple(
    tuple(k for k, g in enumerate(GOALS) if intent_from_goal(g) == name) for name in INTENTS)


__all__ = ["GOAL_COLUMNS", "INTENTS", "INTENT_DIM", "INTENT_SOURCES", "TURN_GOALS",
           "clip_intent", "intent_from_goal", "intent_vector", "with_ego_intent"]
