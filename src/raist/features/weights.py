"""Loading pretrained weights: torchvision's weights API (hub cache) or a local state-dict file."""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

import torch
from torch import Tensor, nn
from torchvision.models import WeightsEnum

#: Colour statistics of torchvision's ImageNet recipe (RGB, in [0, 1]).
IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


class WeightsUnavailableError(RuntimeError):
    """Pretrained weights were asked for but cannot be found or loaded; the message says how."""


def file_digest(path: Path) -> str:
    """First 16 hex digits of the SHA-1 of a file (identity of local weights)."""
    h = hashlib.sha1()
    with path.open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()[:16]


def load_state_dict_file(
    path: str | os.PathLike[str], *, what: str, flag: str
) -> dict[str, Tensor]:
    """Read a ``.pth`` state dict from a local file (``weights_only=True``).

    Args:
        path: the file.
        what: what the weights are for, used in the error message.
        flag: the CLI flag that passes the path (and ``none``), used in the error message.

    Raises:
        WeightsUnavailableError: naming the path when it is missing, not a state dict, or holds
            NaN/inf (the features computed from it would be NaN).
    """
    p = Path(path)
    if not p.is_file():
        raise WeightsUnavailableError(
            f"{what}: weights file {p} does not exist; pass the path of a .pth state dict "
            f"({flag} PATH) or {flag} none for random initialisation"
        )
    try:
        state = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as err:  # noqa: BLE001 - any unreadable file gets the same clear message
        raise WeightsUnavailableError(
            f"{what}: cannot read weights file {p} ({type(err).__name__}: {err}); "
            "expected a torch state dict saved with torch.save(model.state_dict(), path)"
        ) from err
    if isinstance(state, dict) and "state_dict" in state and isinstance(state["state_dict"], dict):
        state = state["state_dict"]
    if not isinstance(state, dict) or not all(isinstance(v, Tensor) for v in state.values()):
        raise WeightsUnavailableError(
            f"{what}: weights file {p} does not hold a state dict (name -> tensor); "
            "save it with torch.save(model.state_dict(), path)"
        )
    bad = [k for k, v in state.items() if v.is_floating_point() and not bool(v.isfinite().all())]
    if bad:
        raise WeightsUnavailableError(
            f"{what}: weights file {p} holds NaN/inf in {len(bad)} tensors (e.g. {bad[:3]}), "
            "so every feature computed from it would be NaN; pass a checkpoint saved before "
            f"the training diverged ({flag} PATH) or {flag} none for random initialisation"
        )
    return state


def load_torchvision_weights(
    weights_enum: WeightsEnum, *, what: str, flag: str
) -> dict[str, Tensor]:
    """State dict of a torchvision ``WeightsEnum`` member, from the torch hub cache or its URL.

    Raises:
        WeightsUnavailableError: when the file is not cached and cannot be downloaded; the
            message names the URL, the cache file to put it at and the flag for a local copy.
    """
    url: str = weights_enum.url
    cached = Path(torch.hub.get_dir()) / "checkpoints" / Path(url).name
    try:
        state: dict[str, Tensor] = weights_enum.get_state_dict(progress=False, check_hash=False)
        return state
    except Exception as err:  # noqa: BLE001 - offline: URLError, OSError, HTTPError, ...
        raise WeightsUnavailableError(
            f"{what}: pretrained weights {weights_enum} are not in the torch hub cache "
            f"({cached}) and cannot be downloaded ({type(err).__name__}: {err}). Download {url} "
            f"on a machine with internet and copy it to {cached}, or pass its path ({flag} PATH), "
            f"or {flag} none for random initialisation"
        ) from err


def strip_prefix(state: dict[str, Tensor], prefix: str) -> dict[str, Tensor]:
    """Drop ``prefix`` from every key when all keys carry it."""
    if all(k.startswith(prefix) for k in state):
        return {k[len(prefix):]: v for k, v in state.items()}
    return state


def load_weights_into(
    module: nn.Module, state: dict[str, Tensor], *, what: str, source: str, expected: str,
    strict: bool = True,
) -> None:
    """``module.load_state_dict(state)``, a mismatch of keys or shapes as a clear error.

    Args:
        module: the network to fill.
        state: the state dict read from the weights file.
        what: what the weights are for, used in the error message.
        source: the weights file (or name), used in the error message.
        expected: the layout the file should have, used in the error message.
        strict: refuse missing and unexpected keys (as ``load_state_dict``).

    Raises:
        WeightsUnavailableError: naming the file, the first mismatches and the expected layout.
    """
    try:
        module.load_state_dict(state, strict=strict)
    except RuntimeError as err:
        raise WeightsUnavailableError(
            f"{what}: weights file {source} does not fit the network ({mismatch_detail(err)}); "
            f"expected {expected}") from None


def mismatch_detail(err: RuntimeError, limit: int = 200) -> str:
    """The mismatches ``load_state_dict`` reports, on one line of at most ``limit`` characters.

    Its message lists every missing key (hundreds for another network), which would bury the
    file's name and the fix of an error message.
    """
    lines = [line.strip() for line in str(err).strip().splitlines()[1:] if line.strip()]
    detail = " ".join(lines) or type(err).__name__
    return detail if len(detail) <= limit else detail[:limit] + " ..."
