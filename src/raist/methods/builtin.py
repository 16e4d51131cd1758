"""Registry entries of the methods whose code lives elsewhere: RAIST, random, range, the reference.

- ``raist``: the network of ``raist.model`` (its own paper), trained on Stop/Go, tactical
  behaviour and cause; two-stage causal identification with risk groups
  (``raist.risk.intervention.identify_risk``).
- ``random`` and ``range``: ``raist.risk.baselines``, untrained.
- ``supervised-tracks``: ``raist.risk.supervised``, a per-track classifier fitted on the risk
  labels of the training split (``fit``), its iterations chosen on validation;
  ``supervised-tracks-intent`` is the same given the ego's intent
  (``SupervisedTracksConfig.ego_intent``), the reference of rows trained with
  ``--ego-intent``. Through the registry it fires when P(Stop) >= ``RiskConfig.delta`` and
  names the most probable track of every fired clip: its own naming threshold (epsilon, a
  track probability) is not the removal gain of ``raist.risk.threshold``, so it is left at 0
  here; ``raist baseline --method supervised-tracks`` applies the delta and epsilon it chose
  on validation.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from raist.config import ModelConfig, RiskConfig
from raist.data.clip import Clip
from raist.methods.spec import MethodSpec, NetworkSpec
from raist.model import RAIST
from raist.risk.baselines import random_baseline, range_baseline
from raist.risk.intervention import identify_risk
from raist.risk.predictions import RiskPrediction
from raist.risk.supervised import (
    SupervisedTracksConfig,
    SupervisedTracksModel,
    fit_supervised_tracks,
)


def _raist(model: RAIST, clips: Sequence[Clip], *, config: RiskConfig,
           seed: int = 0) -> list[RiskPrediction]:
    return identify_risk(model, clips, delta=config.delta, groups=config.groups,
                         group_sizes=config.group_sizes, group_candidates=config.group_candidates,
                         batch_size=config.batch_size, head_weight=config.head_weight,
                         intent=config.intent, queue_release=config.queue_release,
                         queue_gate=config.queue_gate)


def _random(model: None, clips: Sequence[Clip], *, config: RiskConfig,
            seed: int = 0) -> list[RiskPrediction]:
    return [random_baseline(clip, seed) for clip in clips]  # one generator per clip


def _range(model: None, clips: Sequence[Clip], *, config: RiskConfig,
           seed: int = 0) -> list[RiskPrediction]:
    return [range_baseline(clip) for clip in clips]


def _supervised(model: SupervisedTracksModel, clips: Sequence[Clip], *, config: RiskConfig,
                seed: int = 0) -> list[RiskPrediction]:
    return model.predict(clips, delta=config.delta, epsilon=0.0)


def _fit_supervised(train: Sequence[Clip], val: Sequence[Clip]) -> SupervisedTracksModel:
    return fit_supervised_tracks(train, val)


def _supervised_intent(model: SupervisedTracksModel, clips: Sequence[Clip], *,
                       config: RiskConfig, seed: int = 0) -> list[RiskPrediction]:
    return [dataclasses.replace(p, method="supervised-tracks-intent")
            for p in _supervised(model, clips, config=config, seed=seed)]


def _fit_supervised_intent(train: Sequence[Clip],
                           val: Sequence[Clip]) -> SupervisedTracksModel:
    return fit_supervised_tracks(train, val, SupervisedTracksConfig(ego_intent=True))


RAIST_SPEC = MethodSpec(
    summary="RAIST: risk-aware spatio-temporal graph network; causal removals and groups",
    trained_on="per-node appearance, 3-D positions, classes, context; Stop/Go, behaviour, "
               "cause labels",
    identify=_raist,
    network=NetworkSpec(config=ModelConfig, build=RAIST, tasks=("stop", "goal", "cause")),
    removal_scores=True,
    reads=frozenset({"groups", "group_sizes", "group_candidates", "head_weight", "intent",
                     "queue_release", "queue_gate"}),
)

RANDOM_SPEC = MethodSpec(
    summary="Random Selection: a uniformly random agent present at the key frame",
    trained_on="",
    identify=_random,
)

RANGE_SPEC = MethodSpec(
    summary="Range: the agent present at the key frame nearest to the camera in 3-D",
    trained_on="",
    identify=_range,
    seeded=False,
)

SUPERVISED_SPEC = MethodSpec(
    summary="Supervised tracks (reference): gradient-boosted trees on per-track numbers, told "
            "the risk objects",
    trained_on="per-track numbers (raist.risk.track_features); Stop/Go and risk-object labels",
    identify=_supervised,
    fit=_fit_supervised,
    seeded=False,  # fitting draws nothing: the same clips give the same model
)

SUPERVISED_INTENT_SPEC = MethodSpec(
    summary="Supervised tracks given the ego's intent (reference): the same trees, each track's "
            "numbers beside the ego's intended turn (raist.data.intent), for rows trained with "
            "--ego-intent",
    trained_on="per-track numbers and the ego's intent; Stop/Go and risk-object labels",
    identify=_supervised_intent,
    fit=_fit_supervised_intent,
    seeded=False,
)
