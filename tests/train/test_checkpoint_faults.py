"""Checkpoints that must not load: a pickle payload, another format version, flipped weights."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import pytest
import torch

from raist.config import ModelConfig
from raist.train.checkpoint import (
    MODEL_FORMAT,
    CheckpointError,
    load_model,
    read_checkpoint,
    save_model,
)

TINY = ModelConfig(input_dim=4, hidden_dim=4, num_layers=1, fourier_features=3)


class _Payload:
    """Unpickling this runs ``os.system``: what a malicious checkpoint would hold."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self) -> tuple[object, tuple[str]]:
        return os.system, (f"touch {self.marker}",)


def _model_file(path: Path) -> dict[str, torch.Tensor]:
    from raist.model import RAIST

    torch.manual_seed(0)
    state = RAIST(TINY).state_dict()
    save_model(path, state, TINY, {"trained_on": "test"})
    return state


def test_a_pickle_payload_is_refused_and_never_run(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    path = tmp_path / "evil.pt"
    torch.save({"format": MODEL_FORMAT, "version": 2, "record": _Payload(marker)}, path)
    with pytest.raises(CheckpointError, match=r"evil.pt holds pickled Python objects other than "
                                              r"tensors.*\(posix.system\).*weights_only=True"):
        load_model(path)
    assert not marker.exists()


def test_a_lightning_checkpoint_with_a_payload_is_refused(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    path = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "hyper_parameters": {"model_config": _Payload(marker)}}, path)
    with pytest.raises(CheckpointError, match="pickled Python objects"):
        read_checkpoint(path)
    assert not marker.exists()


def test_another_format_version_is_refused_and_version_1_still_reads(tmp_path: Path) -> None:
    state = _model_file(tmp_path / "m.pt")
    payload = torch.load(tmp_path / "m.pt", weights_only=True)
    torch.save({**payload, "version": 3}, tmp_path / "v3.pt")
    with pytest.raises(CheckpointError, match=r"v3.pt has format version 3; this raist reads "
                                              r"versions 1, 2"):
        read_checkpoint(tmp_path / "v3.pt")
    old = {k: v for k, v in payload.items() if k != "digest"}
    torch.save({**old, "version": 1}, tmp_path / "v1.pt")  # written before the digest
    model, record = load_model(tmp_path / "v1.pt")
    assert record == {"trained_on": "test"}
    assert all(torch.equal(model.state_dict()[k], v) for k, v in state.items())


def test_a_changed_weight_is_refused_by_the_digest(tmp_path: Path) -> None:
    _model_file(tmp_path / "m.pt")
    payload = torch.load(tmp_path / "m.pt", weights_only=True)
    key = next(k for k, v in payload["state_dict"].items() if v.numel() and v.is_floating_point())
    payload["state_dict"][key] = payload["state_dict"][key].clone()
    payload["state_dict"][key].view(-1)[0] += 1e-3  # what a bit flip in the data would do
    torch.save(payload, tmp_path / "flipped.pt")
    with pytest.raises(CheckpointError, match="flipped.pt is damaged: its contents do not "
                                              "match the digest"):
        read_checkpoint(tmp_path / "flipped.pt")


def test_settings_that_do_not_fit_the_weights_are_refused_without_building(
        tmp_path: Path) -> None:
    state = _model_file(tmp_path / "m.pt")
    big = dataclasses.replace(TINY, hidden_dim=100_000)  # would need ~10^11 parameters
    save_model(tmp_path / "big.pt", state, big)
    with pytest.raises(CheckpointError, match=r"big.pt does not match the network.*other shape"):
        load_model(tmp_path / "big.pt")
    cfg = dataclasses.asdict(TINY) | {"hidden_dim": "4"}
    payload = torch.load(tmp_path / "m.pt", weights_only=True) | {"model_config": cfg}
    torch.save(payload, tmp_path / "typed.pt")
    with pytest.raises(CheckpointError, match=r"field 'model_config.hidden_dim' expected int"):
        read_checkpoint(tmp_path / "typed.pt")


def test_a_flipped_stride_of_an_empty_tensor_is_hashed_not_raised(tmp_path: Path) -> None:
    # found by benchmarks/fault_sweeps.py: a bit flip in the stride of an empty tensor
    from raist.train.checkpoint import checkpoint_digest

    odd = torch.empty_strided((0,), (65,))
    assert checkpoint_digest({}, {"x": odd}, {}) == checkpoint_digest({}, {"x": torch.empty(0)},
                                                                      {})
    _model_file(tmp_path / "m.pt")
    payload = torch.load(tmp_path / "m.pt", weights_only=True)
    empty = next(k for k, v in payload["state_dict"].items() if v.numel() == 0)
    payload["state_dict"][empty] = torch.empty_strided((0,), (65,))
    torch.save(payload, tmp_path / "odd.pt")
    model, _ = load_model(tmp_path / "odd.pt")  # the same (empty) content: it loads
    assert model.state_dict()[empty].numel() == 0


def test_weights_of_a_lower_precision_run_load_and_others_are_named(tmp_path: Path) -> None:
    state = _model_file(tmp_path / "m.pt")
    half = {k: v.to(torch.bfloat16) for k, v in state.items()}  # --precision bf16-true
    save_model(tmp_path / "bf16.pt", half, TINY)
    model, _ = load_model(tmp_path / "bf16.pt")
    for key, value in half.items():
        got = model.state_dict()[key]
        assert got.dtype == torch.float32 and torch.equal(got, value.float()), key
    key = next(iter(state))
    save_model(tmp_path / "int.pt", state | {key: state[key].to(torch.int64)}, TINY)
    with pytest.raises(CheckpointError, match=rf"{key} \S+ torch.int64 != \S+ torch.float32"):
        load_model(tmp_path / "int.pt")
