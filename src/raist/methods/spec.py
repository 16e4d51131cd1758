"""What a risk-identification method is: how it is trained and how it names the risk object.

A method is one ``MethodSpec``. Methods with a Stop/Go network carry a ``NetworkSpec``: the
network's config dataclass and its builder, and the heads its loss trains; ``raist train``
trains such a network with the Lightning module of ``raist.train.module`` and writes it with
its method's name into the model file. Every method identifies through one function that
returns ``RiskPrediction`` records (``raist.risk.predictions``).

A Stop/Go network (``StopGoNetwork``) is a plain ``nn.Module`` in the layout of
``raist.data.batch``: ``forward(batch)`` and ``forward_tensors(appearance, position, mask,
vulnerable, context=None, *, category=None)`` return an object with ``stop_logits`` (B, 2),
index 0 = Go, 1 = Stop; networks that train the behaviour and cause heads also return
``goal_logits`` and ``cause_logits``. Removing track i from a clip is masking its node
(``mask[:, :, i] = False``), and a network must give exactly the output of the clip rebuilt
without the track, so that removals can be rows of one batched forward.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from torch import Tensor, nn

from raist.config import RiskConfig
from raist.data.batch import Batch
from raist.data.clip import Clip
from raist.risk.predictions import RiskPrediction

#: Heads a network's loss can train: Stop/Go, tactical behaviour, cause.
TASKS: tuple[str, ...] = ("stop", "goal", "cause")


@dataclass
class StopGoOutput:
    """What a Stop/Go-only network returns.

    Shapes:
        stop_logits: (B, 2); index 0 = Go, 1 = Stop.
        attention: (B, T, V) attention over the nodes per frame, where the network has one
            (rows sum to 1 over the nodes it attends to), else None.
    """

    stop_logits: Tensor
    attention: Tensor | None = None


class StopGoNetwork(Protocol):
    """The calling convention of a Stop/Go network (see the module docstring)."""

    def __call__(self, batch: Batch) -> Any: ...  # noqa: D102

    def forward_tensors(  # noqa: D102
        self, appearance: Tensor, position: Tensor, mask: Tensor, vulnerable: Tensor,
        context: Tensor | None = None, *, category: Tensor | None = None,
        ego_pose: Tensor | None = None,
    ) -> Any: ...


class Identify(Protocol):
    """A method's identification: the trained model (None for untrained methods) and clips."""

    def __call__(self, model: Any, clips: Sequence[Clip], *, config: RiskConfig,  # noqa: D102
                 seed: int = 0) -> list[RiskPrediction]: ...


@dataclass(frozen=True)
class NetworkSpec:
    """A Stop/Go network trained by ``raist train``."""

    config: type  # its config dataclass; fields with comments, defaults = its paper's values;
    # it must have ``input_dim`` (the feature size, set from the clips) and ``dropout``
    build: Callable[[Any], nn.Module]  # the network from its config
    tasks: tuple[str, ...] = ("stop",)  # the heads its loss trains (a subset of TASKS)


@dataclass(frozen=True)
class MethodSpec:
    """One risk-identification method of the registry (``raist.methods.METHODS``)."""

    summary: str  # what it is, in one line (docs/methods.md's table)
    trained_on: str  # the inputs and labels it learns from ("" for untrained methods)
    identify: Identify  # predictions for clips, ``method`` = the registry's name
    network: NetworkSpec | None = None  # its Stop/Go network, when ``raist train`` trains one
    removal_scores: bool = False  # its scores are s_i = P(Go | clip without track i), so the
    # third stage of ``raist.risk.threshold`` (epsilon, the least rise of P(Go)) applies
    fit: Callable[[Sequence[Clip], Sequence[Clip]], Any] | None = None  # (train, val) -> the
    # model ``identify`` takes, for a method trained without ``raist train``
    seeded: bool = True  # its predictions depend on the seed (a network's training seed, a
    # random draw); False: one run stands for every seed (``raist benchmark`` runs it once)
    reads: frozenset[str] = frozenset()  # the fields of ``RiskConfig`` beyond delta and
    # batch_size that its identification reads (``raist identify`` refuses the others' flags)


def check_network_inputs(network: str, input_dim: int, appearance: Tensor, mask: Tensor) -> None:
    """Reject inputs a Stop/Go network cannot read, naming the input and the fix.

    Raises:
        ValueError: ``appearance`` is not (B, input_dim, T, V) floating point, ``mask`` is not
            bool (B, T, V), or node 0 (the ego) is absent at some frame.
    """
    def fail(name: str, expected: str, got: Tensor, fix: str) -> ValueError:
        return ValueError(f"{network} input {name!r}: expected {expected}, got shape "
                          f"{tuple(got.shape)} {got.dtype}; {fix}")

    if appearance.dim() != 4 or appearance.shape[1] != input_dim:
        raise fail("appearance", f"(B, D_in={input_dim}, T, V)", appearance,
                   "use features of the config's input_dim channels or set input_dim")
    if not appearance.is_floating_point():
        raise fail("appearance", "a floating-point tensor", appearance, "convert with .float()")
    B, _, T, V = appearance.shape
    if tuple(mask.shape) != (B, T, V) or mask.dtype != torch.bool:
        raise fail("mask", f"bool (B, T, V) = {(B, T, V)}", mask,
                   "build batches with raist.data.collate")
    if not bool(mask[:, :, 0].all()):
        raise ValueError(f"{network} input 'mask': node 0 (the ego) must be present at every "
                         "frame, got mask[:, :, 0] with False entries; build batches with "
                         "raist.data.collate")
