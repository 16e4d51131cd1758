"""Model checkpoints as data: the network's config beside its weights, and where they came from.

A ``.pt`` model file is a plain dict loadable with ``torch.load(weights_only=True)``:
``{"format": "raist-model", "version": 1, "method": "raist", "model_config": {...},
"state_dict": {...}, "record": {...}}``. ``method`` names the network's method in
``raist.methods.METHODS`` and ``model_config`` is that network's config; files without
``method`` (written before there were other methods) are RAIST's. ``record`` says what the
weights were trained on, with which features (backbone name, weights, feature dimension), and
what they scored on validation.
"""

from __future__ import annotations

import dataclasses
import io
import os
from pathlib import Path
from typing import Any

import torch
from torch import nn

from raist.io import atomic_write

MODEL_FORMAT = "raist-model"
MODEL_FORMAT_VERSION = 1


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt or of another format."""


def save_model(
    path: str | os.PathLike[str],
    state_dict: dict[str, torch.Tensor],
    config: Any,
    record: dict[str, Any] | None = None,
) -> None:
    """Write a model file atomically (tensors moved to CPU).

    ``config`` is the network's config; its type names the method (``raist.methods``).
    """
    from raist.methods import method_of_config

    payload = {
        "format": MODEL_FORMAT,
        "version": MODEL_FORMAT_VERSION,
        "method": method_of_config(config),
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
        ``{"method": str, "model_config": the method's network config, "state_dict": ...,
        "record": ...}``; "raist" and a ``ModelConfig`` for files without a method.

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
        method = raw.get("method", "raist")
    elif "state_dict" in raw and "hyper_parameters" in raw:  # a Lightning checkpoint
        hp = raw["hyper_parameters"]
        if "model_config" not in hp:
            raise CheckpointError(f"Lightning checkpoint {p} was not written by raist train")
        cfg, record, method = hp["model_config"], hp.get("record", {}), hp.get("method", "raist")
        state = {k.removeprefix("model."): v for k, v in raw["state_dict"].items()
                 if k.startswith("model.")}
    else:
        raise CheckpointError(f"{p} is not a raist checkpoint (keys: {sorted(raw)[:6]})")
    config_type = _config_type(p, method)
    known = {f.name for f in dataclasses.fields(config_type)}
    unknown = sorted(set(cfg) - known)
    if unknown:
        raise CheckpointError(f"checkpoint {p} has model settings unknown to this raist: {unknown}")
    return {"method": method, "model_config": config_type(**cfg), "state_dict": state,
            "record": record}


def _config_type(p: Path, method: Any) -> type:
    """The config dataclass of ``method``'s network, or a ``CheckpointError``."""
    from raist.methods import METHODS, network_methods

    spec = METHODS.get(method) if isinstance(method, str) else None
    if spec is None or spec.network is None:
        raise CheckpointError(f"checkpoint {p} holds a network of method {method!r}, which this "
                              f"raist does not know; it knows {network_methods()}")
    return spec.network.config


def load_model(path: str | os.PathLike[str]) -> tuple[Any, dict[str, Any]]:
    """Build the network from a checkpoint, in eval mode on the CPU.

    Returns:
        The network (a ``RAIST`` for RAIST's checkpoints) and the checkpoint's record.
    """
    _, model, record = load_method(path)
    return model, record


def load_method(path: str | os.PathLike[str]) -> tuple[str, nn.Module, dict[str, Any]]:
    """Build the network from a checkpoint, in eval mode on the CPU, with its method's name.

    Returns:
        The method (a key of ``raist.methods.METHODS``), its network and the record.
    """
    from raist.methods import build_network

    ckpt = read_checkpoint(path)
    model = build_network(ckpt["method"], ckpt["model_config"])
    missing, unexpected = model.load_state_dict(ckpt["state_dict"], strict=False)
    if missing or unexpected:
        raise CheckpointError(
            f"checkpoint {path} does not match the network: missing {missing[:5]}, "
            f"unexpected {unexpected[:5]}"
        )
    model.eval()
    return ckpt["method"], model, ckpt["record"]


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
