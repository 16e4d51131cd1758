"""Reusing a clip's removal-invariant layer terms in forwards of the clip with nodes masked out.

Causal risk identification runs each clip and then copies of it with tracks removed, i.e. with
their nodes masked (``raist.risk.intervention``). Masking nodes changes none of a layer's
``LayerTerms`` at the pairs that stay valid (see ``raist.model.layers.LayerTerms``): not the
positional logit and the distance gate of any layer, and not f_a and X W^a of the first layer,
whose input is computed per node. ``recording`` keeps these terms while the full clips run;
``reusing`` hands them to the layers while the masked copies run, so those forwards skip the
first layer's phi, omega and W^a products and every layer's positional terms. Both work through
forward pre-hooks on ``model.layers`` that pass the terms as the layers' ``terms`` argument.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from typing import Any

from torch import Tensor, nn

from raist.model.layers import LayerTerms, STGCNLayer
from raist.model.raist import RAIST

_HookResult = tuple[tuple[Any, ...], dict[str, Any]]


def _layer_inputs(layer: nn.Module, args: tuple[Any, ...], kwargs: dict[str, Any]) -> dict:
    """The arguments of a call to ``STGCNLayer.forward``, by name."""
    return inspect.signature(STGCNLayer.forward).bind(layer, *args, **kwargs).arguments


@contextmanager
def recording(model: RAIST) -> Iterator[list[LayerTerms]]:
    """Keep the removal-invariant terms of every layer during one forward pass.

    Yields a list that, after the forward inside the block, holds one ``LayerTerms`` per layer
    for the batch of that forward: f_a and X W^a for the first layer, the positional terms for
    every layer. A second forward in the block replaces them.
    """
    recorded: list[LayerTerms] = []
    handles = []
    for index, layer in enumerate(model.layers):

        def hook(module: nn.Module, args: tuple[Any, ...], kwargs: dict[str, Any],
                 index: int = index) -> _HookResult:
            inputs = _layer_inputs(module, args, kwargs)
            assert isinstance(module, STGCNLayer)
            terms = module.terms(inputs["x"], inputs["position"], inputs["vulnerable"])
            if index == 0:
                assert terms.messages is not None
                kept = replace(terms, messages=terms.messages.contiguous())  # (B, T, V, C)
            else:
                kept = terms.positional()
            del recorded[index:]
            recorded.append(kept)
            return args, {**kwargs, "terms": terms}

        handles.append(layer.register_forward_pre_hook(hook, with_kwargs=True))
    try:
        yield recorded
    finally:
        for handle in handles:
            handle.remove()


@contextmanager
def reusing(model: RAIST, recorded: list[LayerTerms], rows: Tensor) -> Iterator[None]:
    """Forwards in the block reuse the terms of recorded batch row ``rows[r]`` for their row r.

    Valid only for forwards whose row r has the same inputs as recorded row ``rows[r]``
    except for its mask, which may only drop (node, frame) entries: the clip with tracks
    removed.

    Args:
        model: the network the terms were recorded on.
        recorded: what ``recording`` yielded.
        rows: the recorded row of each row of the forwards.

    Shape:
        rows (R,), the batch size of the forwards in the block.
    """
    if len(recorded) != len(model.layers):
        raise ValueError(f"reusing: expected terms of {len(model.layers)} layers, got "
                         f"{len(recorded)}; run one forward inside recording(model) first")
    handles = []
    for layer, terms in zip(model.layers, recorded, strict=True):

        def hook(module: nn.Module, args: tuple[Any, ...], kwargs: dict[str, Any],
                 terms: LayerTerms = terms) -> _HookResult:
            x = _layer_inputs(module, args, kwargs)["x"]
            B, _, T, V = x.shape
            if rows.shape != (B,) or terms.position_logit.shape[1:] != (T, V, V):
                raise ValueError(
                    f"reusing: a forward of batch {B}, T={T}, V={V} does not match rows of "
                    f"shape {tuple(rows.shape)} and terms recorded with (T, V) = "
                    f"{tuple(terms.position_logit.shape[1:3])}"
                )
            return args, {**kwargs, "terms": terms.select(rows)}

        handles.append(layer.register_forward_pre_hook(hook, with_kwargs=True))
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()
