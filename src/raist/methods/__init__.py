"""raist.methods: every risk-identification method of the comparison, in one registry.

``METHODS`` maps the name written in ``RiskPrediction.method`` to a ``MethodSpec``: how the
method is trained (its Stop/Go network and the heads its loss trains, or nothing) and how it
names the risk object. A new method is one file that defines ``SPEC`` plus one line here
(docs/methods.md shows how, with ``li2020.py`` as the worked example).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from typing import Any

from torch import nn

from raist.config import RiskConfig
from raist.data.clip import Clip
from raist.methods import attention_selector, builtin, li2020
from raist.methods.spec import MethodSpec, NetworkSpec, StopGoOutput
from raist.risk.predictions import RiskPrediction

#: The methods by the name they write in ``RiskPrediction.method``.
METHODS: dict[str, MethodSpec] = {
    "random": builtin.RANDOM_SPEC,
    "range": builtin.RANGE_SPEC,
    "supervised-tracks": builtin.SUPERVISED_SPEC,
    "supervised-tracks-intent": builtin.SUPERVISED_INTENT_SPEC,
    "raist": builtin.RAIST_SPEC,
    "li2020": li2020.SPEC,
    "attention-selector": attention_selector.SPEC,
}

__all__ = ["METHODS", "MethodSpec", "NetworkSpec", "StopGoOutput", "build_network",
           "get_method", "identify", "method_of_config", "network_config", "network_methods"]


def get_method(name: str) -> MethodSpec:
    """The registry entry of ``name``.

    Raises:
        ValueError: for a name not in ``METHODS``, listing those that are.
    """
    if name not in METHODS:
        raise ValueError(f"unknown method {name!r}; expected one of {tuple(METHODS)}")
    return METHODS[name]


def network_methods() -> tuple[str, ...]:
    """The methods with a Stop/Go network that ``raist train`` trains."""
    return tuple(name for name, spec in METHODS.items() if spec.network is not None)


def _network(name: str) -> NetworkSpec:
    network = get_method(name).network
    if network is None:
        raise ValueError(f"method {name!r} has no network to train or load; the methods with "
                         f"one are {network_methods()}")
    return network


def build_network(name: str, config: Any) -> nn.Module:
    """The network of method ``name`` from its config.

    Raises:
        ValueError: ``name`` has no network, or ``config`` is not of its config type.
    """
    network = _network(name)
    if not isinstance(config, network.config):
        raise ValueError(f"method {name!r} builds from a {network.config.__name__}, got a "
                         f"{type(config).__name__}")
    return network.build(config)


def network_config(name: str, **fields: Any) -> Any:
    """The config of method ``name``'s network: its defaults, with those of ``fields`` it has.

    Shared command-line settings (``input_dim``, ``hidden_dim``, ``dropout``, ...) reach every
    network this way; a field the config lacks is left out, and None keeps the default.
    """
    config_type = _network(name).config
    known = {f.name for f in dataclasses.fields(config_type)}
    return config_type(**{k: v for k, v in fields.items() if k in known and v is not None})


def method_of_config(config: Any) -> str:
    """The network method whose config type ``config`` is (each config type has one method).

    Raises:
        ValueError: no network method reads this config type.
    """
    for name, spec in METHODS.items():
        if spec.network is not None and type(config) is spec.network.config:
            return name
    raise ValueError(f"no method of raist.methods.METHODS builds from a "
                     f"{type(config).__name__}; register its method first")


def identify(name: str, model: Any, clips: Sequence[Clip], config: RiskConfig = RiskConfig(),  # noqa: B008
             seed: int = 0) -> list[RiskPrediction]:
    """Method ``name``'s predictions for ``clips`` (``model``: None for untrained methods)."""
    return get_method(name).identify(model, clips, config=config, seed=seed)
