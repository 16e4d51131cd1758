"""The Clip contract, batches, vocabularies and datasets on disk.

``Batch`` and ``collate`` need torch and are imported on first use, so that torch-free
processes (the simulation workers, which fork for every counterfactual branch) can use the
contract without loading torch.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from raist.data.clip import (
    Clip,
    ClipValidationError,
    Features,
    Labels,
    Tracks,
    load_clip,
    save_clip,
)

if TYPE_CHECKING:
    from raist.data.batch import Batch, collate

__all__ = [
    "Batch",
    "Clip",
    "ClipValidationError",
    "Features",
    "Labels",
    "Tracks",
    "collate",
    "load_clip",
    "save_clip",
]


def __getattr__(name: str) -> Any:
    if name in ("Batch", "collate"):
        from raist.data import batch

        return getattr(batch, name)
    raise AttributeError(f"module 'raist.data' has no attribute {name!r}")
