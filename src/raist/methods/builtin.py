"""Registry entries of the methods whose code lives elsewhere: RAIST, random, range, the reference.

- ``raist``: the network of ``raist.model`` (its own paper), trained on Stop/Go, tactical
  behaviour and cause; two-stage causal identification with risk groups
  (``raist.risk.intervention.identify_risk``).
- ``random`` and ``range``: ``raist.risk.baselines``, untrained.
- ``supervised-tracks``: ``raist.risk.supervised``, a per-track classifier fitted on the risk
  labels of the training split (``fit``), its iterations chosen on validation. Through the
  registry it fires when P(Stop) >= ``RiskConfig.delta`` and names the most probable track of
  every fired clip: its own naming threshold (epsilon, a track probability) is not the
  removal gain of ``raist.risk.threshold``, so it is left at 0 here; ``raist baseline
  --method supervised-tracks`` applies the delta and epsilon it chose on validation.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from raist.config import ModelConfig, RiskConfig
from raist.data.clip import Clip
from raist.methods.spec import MethodSpec, NetworkSpec
from raist.model import RAIST
from raist.risk.baselines import random_baseline, range_baseline
from raist.risk.intervention import identify_risk
from raist.risk.predictions import RiskPrediction
from raist.risk.supervised import SupervisedTracksModel, fit_supervised_tracks


def _raist(model: RAIST, clips: Sequence[Clip], *, config: RiskConfig,
           seed: int = 0) -> list[RiskPrediction]:
    return identify_risk(model, clips, delta=config.delta, groups=config.groups,
                         group_sizes=config.group_sizes, group_candidates=config.group_candidates,
                         batch_size=config.batch_size, head_weight=config.head_weight,
                         intent=config.intent)


def _random(model: None, clips: Sequence[Clip], *, config: RiskConfig,
            seed: int = 0) -> list[RiskPrediction]:
    rng = np.random.default_rng(seed)  # one generator for the whole run
    return [random_baseline(clip, rng) for clip in clips]


def _range(model: None, clips: Sequence[Clip], *, config: RiskConfig,
           seed: int = 0) -> list[RiskPrediction]:
    return [range_baseline(clip) for clip in clips]


def _supervised(model: SupervisedTracksModel, clips: Sequence[Clip], *, config: RiskConfig,
                seed: int = 0) -> list[RiskPrediction]:
    return model.predict(clips, delta=config.delta, epsilon=0.0)


def _fit_supervised(train: Sequence[Clip], val: Sequence[Clip]) -> SupervisedTracksModel:
    return fit_supervised_tracks(train, val)


RAIST_SPEC = MethodSpec(
    summary="RAIST: risk-aware spatio-temporal graph network; causal removals and groups",
    trained_on="per-node appearance, 3-D positions, classes, context; Stop/Go, behaviour, "
               "cause labels",
    identify=_raist,
    network=NetworkSpec(config=ModelConfig, build=RAIST, tasks=("stop", "goal", "cause")),
    removal_scores=True,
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
