"""Model checkpoints as data: the network's config beside its weights, and where they came from.

A ``.pt`` model file is a plain dict loadable with ``torch.load(weights_only=True)``:
``{"format": "raist-model", "version": 1, "model_config": {...}, "state_dict": {...},
"record": {...}}``. ``record`` says what the weights were trained on, with which features
(backbone name, weights, feature dimension), and what they scored on validation.
"""

from __future__ import annotations

import dataclasses
import io
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from raist.config import ModelConfig
from raist.io import atomic_write

if TYPE_CHECKING:
    from raist.model import RAIST

MODEL_FORMAT = "raist-model"
MODEL_FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt or of another format."""


def save_model(
    path: str | os.PathLike[str],
    state_dict: dict[str, torch.Tensor],
    config: ModelConfig,
    record: dict[str, Any] | None = None,
) -> None:
    """Write a model file atomically (tensors moved to CPU)."""
    payload = {
        "format": MODEL_FORMAT,
        "version": MODEL_FORMAT_VERSION,
        "model_config": dataclasses.asdict(config),
        "state_dict": {k: v.detach().cpu() for k, v in state_dict.items()},
        "record": record or {},
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    with atomic_write(path) as handle:
        handle.write(buffer.getvalue())


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a model file or a Lightning ``.ckpt`` of this project onto the CPU, weights only.

    Returns:
        ``{"model_config": ModelConfig, "state_dict": ..., "record": ...}``.

    Raises:
        CheckpointError: naming the file and what is wrong with it.
    """
    p = Path(path)
    if not p.is_file():
        raise CheckpointError(f"checkpoint {p} does not exist; pass the best.pt of a training run")
    try:
        raw = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for corrupt files
        raise CheckpointError(f"checkpoint {p} cannot be read ({err.__class__.__name__}: "
                              f"{str(err).splitlines()[0] if str(err) else ''})") from err
    if not isinstance(raw, dict):
        raise CheckpointError(f"checkpoint {p} holds a {type(raw).__name__}, not a dict")
    if raw.get("format") == MODEL_FORMAT:
        if raw.get("version") != MODEL_FORMAT_VERSION:
            raise CheckpointError(f"checkpoint {p} has format version {raw.get('version')}; "
                                  f"this raist reads version {MODEL_FORMAT_VERSION}")
        cfg, state, record = raw["model_config"], raw["state_dict"], raw.get("record", {})
    elif "state_dict" in raw and "hyper_parameters" in raw:  # a Lightning checkpoint
        hp = raw["hyper_parameters"]
        if "model_config" not in hp:
            raise CheckpointError(f"Lightning checkpoint {p} was not written by raist train")
        cfg, record = hp["model_config"], hp.get("record", {})
        state = {k.removeprefix("model."): v for k, v in raw["state_dict"].items()
                 if k.startswith("model.")}
    else:
        raise CheckpointError(f"{p} is not a raist checkpoint (keys: {sorted(raw)[:6]})")
    known = {f.name for f in dataclasses.fields(ModelConfig)}
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise CheckpointError(f"checkpoint {p} has model settings unknown to this raist: {unknown}")
    return {"model_config": ModelConfig(**cfg), "state_dict": state, "record": record}


def load_model(path: str | os.PathLike[str]) -> tuple[RAIST, dict[str, Any]]:
    """Build the network from a checkpoint, in eval mode on the CPU.

    Returns:
        The ``RAIST`` module and the checkpoint's record.
    """
    from raist.model import RAIST

    ckpt = read_checkpoint(path)
    model = RAIST(ckpt["model_config"])
    missing, unexpected = model.load_state_dict(ckpt["state_dict"], strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"checkpoint {path} does not match the network: missing {missing[:5]}, "
            f"unexpected {unexpected[:5]}"
        )
    model.eval()
    return model, ckpt["record"]


def best_monitor(record: dict[str, Any]) -> tuple[str, float] | None:
    """The validation metric that picked a run's best checkpoint, and its value there.

    Reads both records of this raist (``monitor``, ``best_monitor``) and older ones, whose
    ``best_val_loss`` held the value of ``train_config.monitor`` (a mAcc under ``val/macc``).

    Returns:
        ``(monitor, value)``, or None for a record without one (e.g. not written by ``fit``).
    """
    if "best_monitor" in record:
        return str(record["monitor"]), float(record["best_monitor"])
    if "best_val_loss" in record:
        monitor = (record.get("train_config") or {}).get("monitor", "val/loss")
        return str(monitor), float(record["best_val_loss"])
    return None
