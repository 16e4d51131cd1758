"""The Clip contract, batches, vocabularies and datasets on disk."""

from raist.data.batch import Batch, collate
from raist.data.clip import (
    Clip,
    ClipValidationError,
    Features,
    Labels,
    Tracks,
    load_clip,
    save_clip,
)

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
