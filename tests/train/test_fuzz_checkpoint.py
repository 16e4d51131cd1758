"""Property-based tests of the checkpoint loader (``read_checkpoint`` and ``load_model``).

Cases are damaged bytes of a real model file, and payloads with fields dropped or replaced (odd
settings, tensors of other shapes or dtypes, non-tensors) saved with ``torch.save``. The loader
must refuse them with ``CheckpointError`` naming the file, or load exactly what the file holds.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import tempfile
from pathlib import Path
from typing import Any

import pytest
import torch
from hypothesis import given
from hypothesis import strategies as st

from raist.config import ModelConfig
from raist.train.checkpoint import (
    MODEL_FORMAT,
    CheckpointError,
    checkpoint_digest,
    load_model,
    save_model,
)
from tests.fuzzing import damaged, json_values, outcome

_DIR = Path(tempfile.mkdtemp(prefix="raist-fuzz-ckpt-"))
TINY = ModelConfig(input_dim=4, hidden_dim=4, num_layers=1, fourier_features=3)


@pytest.fixture(scope="module")
def model_file() -> tuple[dict[str, torch.Tensor], bytes]:
    from raist.model import RAIST

    torch.manual_seed(0)
    state = RAIST(TINY).state_dict()
    save_model(_DIR / "model.pt", state, TINY, {"trained_on": "fuzz", "best_val_loss": 0.5})
    return state, (_DIR / "model.pt").read_bytes()


def _text(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=repr)


def _same(state: dict[str, torch.Tensor], model: torch.nn.Module) -> None:
    got = model.state_dict()
    assert sorted(got) == sorted(state)
    for key, value in state.items():
        assert torch.equal(got[key], value), key


@given(data=st.data())
def test_damaged_model_files_are_refused_or_load_unchanged(
        model_file: tuple[dict[str, torch.Tensor], bytes], data: st.DataObject) -> None:
    state, raw = model_file
    path = _DIR / "damaged.pt"
    path.write_bytes(data.draw(damaged(raw)))
    got = outcome(lambda: load_model(path), CheckpointError, str(path))
    if got is not None:  # only bytes that do not matter were hit
        model, record = got
        _same(state, model)
        assert record == {"trained_on": "fuzz", "best_val_loss": 0.5}


@st.composite
def odd_tensors(draw: st.DrawFn, like: torch.Tensor) -> Any:
    """``like`` reshaped, of another dtype, emptied, or not a tensor at all."""
    kind = draw(st.sampled_from(["shape", "dtype", "empty", "value"]))
    if kind == "shape":
        return torch.zeros(tuple(draw(st.integers(0, 5)) for _ in range(draw(st.integers(0, 3)))))
    if kind == "dtype":
        return like.to(draw(st.sampled_from([torch.float64, torch.int64, torch.bool,
                                             torch.float16])))
    if kind == "empty":
        return like.new_zeros((0,))
    return draw(json_values)


@given(data=st.data())
def test_odd_payloads_are_refused_by_name_or_load_exactly(
        model_file: tuple[dict[str, torch.Tensor], bytes], data: st.DataObject) -> None:
    state, _ = model_file
    cfg: Any = dataclasses.asdict(TINY)
    payload: dict[str, Any] = {"format": MODEL_FORMAT, "version": 2, "model_config": cfg,
                               "state_dict": dict(state), "record": {}}
    for _ in range(data.draw(st.integers(0, 3))):
        what = data.draw(st.sampled_from(["setting", "tensor", "drop tensor", "field",
                                          "drop field"]))
        if what == "setting" and isinstance(cfg, dict):
            name = data.draw(st.sampled_from(sorted(cfg) + ["no_such_setting"]))
            cfg[name] = data.draw(json_values | st.integers(-2, 9))
        elif what == "tensor" and isinstance(payload.get("state_dict"), dict):
            key = data.draw(st.sampled_from(sorted(state)))
            payload["state_dict"][key] = data.draw(odd_tensors(state[key]))
        elif what == "drop tensor" and isinstance(payload.get("state_dict"), dict):
            payload["state_dict"].pop(data.draw(st.sampled_from(sorted(state))), None)
        elif what == "field":
            key = data.draw(st.sampled_from(["format", "version", "model_config", "state_dict",
                                             "record"]))
            payload[key] = data.draw(json_values)
            cfg = payload.get("model_config")
        else:
            payload.pop(data.draw(st.sampled_from(sorted(payload))))
    # a digest that matches, so that the checks behind it are reached (fields too odd to
    # digest leave the file without one)
    with contextlib.suppress(Exception):
        payload["digest"] = checkpoint_digest(payload["model_config"], payload["state_dict"],
                                              payload["record"])
    path = _DIR / "odd.pt"
    torch.save(payload, path)
    got = outcome(lambda: load_model(path), CheckpointError, str(path))
    if got is not None:
        model, record = got
        _same(payload["state_dict"], model)
        assert _text(record) == _text(payload.get("record", {}))  # NaN equal to NaN
