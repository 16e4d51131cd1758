"""Model checkpoints as data: the network's config beside its weights, and where they came from.

A ``.pt`` model file is a plain dict loadable with ``torch.load(weights_only=True)``:
``{"format": "raist-model", "version": 2, "method": "raist", "model_config": {...},
"state_dict": {...}, "record": {...}, "digest": "<sha256>"}``. ``method`` names the network's
method in ``raist.methods.METHODS`` and ``model_config`` is that network's config; files without
``method`` (written before there were other methods) are RAIST's. ``record`` says what the
weights were trained on, with which features (backbone name, weights, feature dimension), and
what they scored on validation. ``digest`` (version 2; version 1 files have none and are still
read) is the SHA-256 of the method, the config, the record and every tensor's bytes: torch's zip
reader does not check the zip CRCs, so without it a bit flip in a weight would load silently.

Reading never unpickles code: ``torch.load(weights_only=True)`` refuses any object other than
tensors and plain containers, and that refusal is reported as a ``CheckpointError``.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
import pickle
import re
from pathlib import Path
from typing import Any, NoReturn, cast

import torch
from torch import nn

from raist.io import atomic_write

MODEL_FORMAT = "raist-model"
MODEL_FORMAT_VERSION = 2

#: Versions ``read_checkpoint`` reads (1: without ``digest``).
READABLE_VERSIONS = (1, 2)


class CheckpointError(ValueError):
    """A checkpoint file is missing, corrupt or of another format."""


def checkpoint_digest(model_config: dict[str, Any], state_dict: dict[str, torch.Tensor],
                      record: dict[str, Any], method: str = "raist") -> str:
    """SHA-256 of a model file's contents: method, config, record, every tensor's bytes."""
    h = hashlib.sha256()
    h.update(json.dumps([method, model_config], sort_keys=True).encode())
    h.update(json.dumps(record, sort_keys=True, default=repr).encode())
    for key in sorted(state_dict):
        t = state_dict[key].detach().cpu().contiguous()
        h.update(f"|{key}|{t.dtype}|{tuple(t.shape)}|".encode())
        if t.numel():  # (an empty tensor keeps whatever strides the file gave it)
            h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes())
    return h.hexdigest()


def atomic_checkpoint_io() -> Any:
    """A Lightning ``CheckpointIO`` that writes ``.ckpt`` files with ``raist.io.atomic_write``.

    Lightning's own writer stages the file in the system's temporary folder and moves it into
    place, which is a copy (not atomic) when the run folder is on another file system; a run
    killed then leaves a torn ``last.ckpt`` that its resume cannot read.
    """
    from lightning.pytorch.plugins.io import TorchCheckpointIO

    class AtomicCheckpointIO(TorchCheckpointIO):
        def save_checkpoint(self, checkpoint: dict[str, Any], path: Any,
                            storage_options: Any = None) -> None:
            buffer = io.BytesIO()
            torch.save(checkpoint, buffer)
            with atomic_write(path) as handle:
                handle.write(buffer.getvalue())

    return AtomicCheckpointIO()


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

    method = method_of_config(config)
    cfg = dataclasses.asdict(config)
    state = {k: v.detach().cpu() for k, v in state_dict.items()}
    payload = {
        "format": MODEL_FORMAT,
        "version": MODEL_FORMAT_VERSION,
        "method": method,
        "model_config": cfg,
        "state_dict": state,
        "record": record or {},
        "digest": checkpoint_digest(cfg, state, record or {}, method),
    }
    buffer = io.BytesIO()
    torch.save(payload, buffer)
    with atomic_write(path) as handle:
        handle.write(buffer.getvalue())


def _fail(p: Path, what: str) -> NoReturn:
    raise CheckpointError(f"checkpoint {p} {what}")


def _load(p: Path) -> Any:
    """``torch.load`` of ``p`` on the CPU, weights only, its errors as CheckpointError."""
    try:
        return torch.load(p, map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as err:
        if "global" not in str(err).lower():  # e.g. "Unsupported operand": not a pickle
            _fail(p, f"cannot be read (UnpicklingError: {str(err).splitlines()[0]:.120}); it is "
                     "truncated, damaged or not a torch file: copy it again or retrain")
        found = re.search(r"GLOBAL ([\w.]+)", str(err))
        name = f" ({found.group(1)})" if found else ""
        _fail(p, f"holds pickled Python objects other than tensors and plain containers{name}; "
                 "raist loads checkpoints with torch.load(weights_only=True) and refuses them, "
                 "as unpickling them could run code: use a checkpoint written by `raist train`")
    except Exception as err:  # torch raises many types for corrupt files
        first = str(err).splitlines()[0] if str(err) else ""
        _fail(p, f"cannot be read ({err.__class__.__name__}: {first:.200}); it is truncated, "
                 "damaged or not a torch file: copy it again or retrain")


def _check_state(p: Path, state: Any) -> dict[str, torch.Tensor]:
    if not isinstance(state, dict) or not all(
            isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()):
        _fail(p, "field 'state_dict' expected a dict of tensor names to tensors, got "
                 f"{type(state).__name__}; the file is damaged or not a raist checkpoint")
    return state


def _check_config(p: Path, cfg: Any, config_type: type) -> Any:
    """``cfg`` as a ``config_type``, each setting's type checked against the dataclass."""
    if not isinstance(cfg, dict):
        _fail(p, f"field 'model_config' expected a dict, got {type(cfg).__name__}")
    fields = {f.name: f for f in dataclasses.fields(config_type)}
    unknown = sorted(str(k) for k in set(cfg) - set(fields))
    if unknown:
        _fail(p, f"has model settings unknown to this raist: {unknown}")
    for name, value in cfg.items():
        kind = str(fields[name].type)
        ok = {"int": isinstance(value, int) and not isinstance(value, bool),
              "float": isinstance(value, int | float) and not isinstance(value, bool)
              and math.isfinite(value),
              "bool": isinstance(value, bool), "str": isinstance(value, str)}.get(kind, True)
        if not ok:
            _fail(p, f"field 'model_config.{name}' expected {kind}, got {value!r:.40}")
    try:
        return config_type(**cfg)
    except (TypeError, ValueError) as err:
        _fail(p, f"field 'model_config' does not make a {config_type.__name__}: {err}")


def read_checkpoint(path: str | os.PathLike[str]) -> dict[str, Any]:
    """Load a model file or a Lightning ``.ckpt`` of this project onto the CPU, weights only.

    Returns:
        ``{"method": str, "model_config": the method's network config, "state_dict": ...,
        "record": ...}``; "raist" and a ``ModelConfig`` for files without a method.

    Raises:
        CheckpointError: naming the file and what is wrong with it: missing, truncated or
            damaged (a digest mismatch), a pickle payload, another format or version, an
            unknown method, or a field of the wrong type.
    """
    p = Path(path)
    if p.is_dir():
        hint = f"; pass {p / 'best.pt'}" if (p / "best.pt").is_file() else \
            "; pass the best.pt of a training run"
        raise CheckpointError(f"checkpoint {p} is a folder{hint}")
    if not p.is_file():
        raise CheckpointError(f"checkpoint {p} does not exist; pass the best.pt of a training run")
    raw = _load(p)
    if not isinstance(raw, dict):
        _fail(p, f"holds a {type(raw).__name__}, not a dict; it is not a raist checkpoint")
    if raw.get("format") == MODEL_FORMAT:
        version = raw.get("version")
        if version not in READABLE_VERSIONS:
            _fail(p, f"has format version {version!r:.20}; this raist reads versions "
                     f"{', '.join(map(str, READABLE_VERSIONS))}: use the raist that wrote it, "
                     "or retrain")
        cfg, record = raw.get("model_config"), raw.get("record", {})
        method = raw.get("method", "raist")
        state = _check_state(p, raw.get("state_dict"))
        if not isinstance(record, dict):
            _fail(p, f"field 'record' expected a dict, got {type(record).__name__}")
        config = _check_config(p, cfg, _config_type(p, method))
        # the digest covers the settings as written (a newer config may add defaults)
        try:
            same = version < 2 or raw.get("digest") == checkpoint_digest(
                cast(dict[str, Any], cfg), state, record, method)
        except (RuntimeError, ValueError, TypeError):  # tensors too odd to hash
            same = False
        if not same:
            _fail(p, "is damaged: its contents do not match the digest written with them (a "
                     "bit flip or a partial copy); copy it again or retrain")
    elif "state_dict" in raw and "hyper_parameters" in raw:  # a Lightning checkpoint
        hp = raw["hyper_parameters"]
        if not isinstance(hp, dict) or "model_config" not in hp:
            _fail(p, "is a Lightning checkpoint not written by raist train")
        record, method = hp.get("record", {}), hp.get("method", "raist")
        full = _check_state(p, raw["state_dict"])
        config = _check_config(p, hp["model_config"], _config_type(p, method))
        state = {k.removeprefix("model."): v for k, v in full.items() if k.startswith("model.")}
    else:
        _fail(p, f"is not a raist checkpoint (keys: {sorted(map(str, raw))[:6]})")
    return {"method": method, "model_config": config, "state_dict": state, "record": record}


def _config_type(p: Path, method: Any) -> type:
    """The config dataclass of ``method``'s network, or a ``CheckpointError``."""
    from raist.methods import METHODS, network_methods

    spec = METHODS.get(method) if isinstance(method, str) else None
    if spec is None or spec.network is None:
        _fail(p, f"holds a network of method {method!r:.40}, which this raist does not know; "
                 f"it knows {network_methods()}")
    return spec.network.config


def load_model(path: str | os.PathLike[str]) -> tuple[Any, dict[str, Any]]:
    """Build the network from a checkpoint, in eval mode on the CPU.

    Returns:
        The network (a ``RAIST`` for RAIST's checkpoints) and the checkpoint's record.

    Raises:
        CheckpointError: see ``load_method``.
    """
    _, model, record = load_method(path)
    return model, record


def load_method(path: str | os.PathLike[str]) -> tuple[str, nn.Module, dict[str, Any]]:
    """Build the network from a checkpoint, in eval mode on the CPU, with its method's name.

    The network is first built on the meta device (no memory) to check that its settings build
    and that every tensor of the file has the shape and dtype they imply. A floating-point
    tensor of a lower precision (float16 or bfloat16: a run trained with ``--precision
    bf16-true``) is taken, cast exactly to the network's dtype as ``load_state_dict`` casts it.

    Returns:
        The method (a key of ``raist.methods.METHODS``), its network and the record.

    Raises:
        CheckpointError: see ``read_checkpoint``; also settings that do not build the network
            and tensors missing, unexpected or of another shape.
    """
    from raist.methods import build_network

    ckpt = read_checkpoint(path)
    method, config, state = ckpt["method"], ckpt["model_config"], ckpt["state_dict"]
    try:
        with torch.device("meta"):
            expected = build_network(method, config).state_dict()
    except Exception as err:  # the layers raise ValueError, RuntimeError, TypeError, ...
        raise CheckpointError(f"checkpoint {path}: its model settings do not build the network "
                              f"({type(err).__name__}: {err})") from err
    missing = sorted(set(expected) - set(state))
    unexpected = sorted(set(state) - set(expected))
    shapes = [f"{k} {tuple(state[k].shape)} {state[k].dtype} != {tuple(v.shape)} {v.dtype}"
              for k, v in expected.items()
              if k in state and (state[k].shape != v.shape or (state[k].dtype != v.dtype
                                                               and not _widens(state[k], v)))]
    if missing or unexpected or shapes:
        raise CheckpointError(
            f"checkpoint {path} does not match the network: missing {missing[:5]}, "
            f"unexpected {unexpected[:5]}, other shape or dtype {shapes[:3]}")
    model = build_network(method, config)
    model.load_state_dict(state)
    model.eval()
    return method, model, ckpt["record"]


def _widens(value: torch.Tensor, like: torch.Tensor) -> bool:
    """``value`` is floating point of fewer bits than ``like``'s, so it casts to it exactly."""
    return (value.is_floating_point() and like.is_floating_point()
            and torch.finfo(value.dtype).bits < torch.finfo(like.dtype).bits)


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
