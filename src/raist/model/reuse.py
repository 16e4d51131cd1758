"""Forwards of clips with nodes masked out that reuse the forward of the full clips.

Causal risk identification runs each clip and then copies of it with tracks removed, i.e. with
their nodes masked (``raist.risk.intervention``). Masking a node changes the rest of the clip
only where the graph and the temporal convolution carry the change: an entry's G row changes
when one of its neighbours at that frame is masked or changed, its output when its G row
changed within the temporal kernel's frames. ``recording`` keeps every layer's tensors while
the full clips run (``raist.model.layers.LayerReference``); inside ``reusing`` each layer of a
forward of masked copies recomputes the products (phi, omega, W^a and the temporal
convolution) only at the entries that can differ and copies the rest. The result is the same
function; G and G X W^a are still computed in full. Both work through forward pre-hooks on
``model.layers`` that pass the layers' ``record`` and ``reference`` arguments.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from torch import Tensor, nn

from raist.model.layers import LayerReference, STGCNLayer
from raist.model.raist import RAIST

_HookResult = tuple[tuple[Any, ...], dict[str, Any]]


def _layer_inputs(layer: nn.Module, args: tuple[Any, ...], kwargs: dict[str, Any]) -> dict:
    """The arguments of a call to ``STGCNLayer.forward``, by name."""
    return inspect.signature(STGCNLayer.forward).bind(layer, *args, **kwargs).arguments


@contextmanager
def recording(model: RAIST) -> Iterator[list[LayerReference]]:
    """Keep every layer's ``LayerReference`` during one forward pass.

    Yields a list that, after the forward inside the block, holds one reference per layer for
    the batch of that forward. A second forward in the block replaces it.
    """
    recorded: list[LayerReference] = []
    handles = []
    for index, layer in enumerate(model.layers):

        def hook(module: nn.Module, args: tuple[Any, ...], kwargs: dict[str, Any],
                 index: int = index) -> _HookResult:
            del recorded[index:]
            return args, {**kwargs, "record": recorded}

        handles.append(layer.register_forward_pre_hook(hook, with_kwargs=True))
    try:
        yield recorded
    finally:
        for handle in handles:
            handle.remove()


@contextmanager
def reusing(model: RAIST, recorded: list[LayerReference], rows: Tensor) -> Iterator[None]:
    """Forwards in the block reuse recorded batch row ``rows[r]`` for their row r.

    Valid in eval mode, for forwards whose row r has the same inputs as recorded row
    ``rows[r]`` except for its mask, which may only drop (node, frame) entries: the clip with
    tracks removed.

    Args:
        model: the network the references were recorded on (in eval mode).
        recorded: what ``recording`` yielded.
        rows: the recorded row of each row of the forwards.

    Shape:
        rows (R,), the batch size of the forwards in the block.
    """
    if len(recorded) != len(model.layers):
        raise ValueError(f"reusing: expected references of {len(model.layers)} layers, got "
                         f"{len(recorded)}; run one forward inside recording(model) first")
    handles = []
    for layer, reference in zip(model.layers, recorded, strict=True):

        def hook(module: nn.Module, args: tuple[Any, ...], kwargs: dict[str, Any],
                 reference: LayerReference = reference) -> _HookResult:
            x = _layer_inputs(module, args, kwargs)["x"]
            B, _, T, V = x.shape
            if rows.shape != (B,) or reference.mask.shape[1:] != (T, V):
                raise ValueError(
                    f"reusing: a forward of batch {B}, T={T}, V={V} does not match rows of "
                    f"shape {tuple(rows.shape)} and references recorded with (T, V) = "
                    f"{tuple(reference.mask.shape[1:])}"
                )
            return args, {**kwargs, "reference": reference.select(rows)}

        handles.append(layer.register_forward_pre_hook(hook, with_kwargs=True))
    try:
        yield
    finally:
        for handle in handles:
            handle.remove()
