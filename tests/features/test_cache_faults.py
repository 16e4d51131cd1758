"""Damaged feature-cache entries (NaN/inf, wrong shape, truncated) are recomputed, never used."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from raist.features import SmallVideoCNN, WeightsUnavailableError
from tests.features.helpers import random_clip
from tests.features.test_cache import Counter, _extractor


@pytest.mark.parametrize("damage", ["nan", "inf", "shape", "truncate", "method", "encrypted"])
def test_a_damaged_cache_entry_is_recomputed_and_overwritten(tmp_path: Path,
                                                             damage: str) -> None:
    ex = _extractor(tmp_path)
    clip = random_clip("c", T=4)
    good = ex.features(clip)
    path = ex.cache_path(clip)
    assert path is not None and path.is_file()
    with np.load(path) as data:
        arrays = {k: data[k] for k in data.files}
    raw = bytearray(path.read_bytes())
    if damage == "truncate":
        path.write_bytes(raw[:100])
    elif damage in ("method", "encrypted"):  # flipped bits in the zip's central directory
        at = raw.rfind(b"PK\x01\x02")  # the last member's entry
        if damage == "method":
            raw[at + 10] = 99  # compression method: zipfile raises NotImplementedError
        else:
            raw[at + 8] |= 1  # the encryption flag: zipfile raises RuntimeError
        path.write_bytes(raw)
    else:
        if damage == "shape":
            arrays["agent"] = arrays["agent"][:, :2]
        else:
            arrays["agent"] = arrays["agent"].copy()
            arrays["agent"][0, 1, 2] = np.nan if damage == "nan" else np.inf
        np.savez(path, **arrays)
    calls = Counter(ex.backbone)
    if damage in ("truncate", "method", "encrypted"):
        again = ex.features(clip)
    else:
        with pytest.warns(UserWarning, match=r"cached field 'agent' .*recomputed"):
            again = ex.features(clip)
    assert calls.calls == 1  # recomputed
    np.testing.assert_array_equal(again.agent, good.agent)
    with np.load(path) as data:  # and overwritten with the good values
        np.testing.assert_array_equal(data["agent"], good.agent)


def test_a_weights_file_holding_nan_is_refused_naming_the_file(tmp_path: Path) -> None:
    state = SmallVideoCNN(channels=(8, 16, 32)).trunk.state_dict()
    state["1.0.weight"][0, 0, 0, 0, 0] = float("nan")
    path = tmp_path / "diverged.pth"
    torch.save(state, path)
    with pytest.raises(WeightsUnavailableError,
                       match=r"diverged\.pth holds NaN/inf in 1 tensors .*'1\.0\.weight'"):
        SmallVideoCNN(channels=(8, 16, 32), weights=path)


def test_nan_features_are_refused_and_not_cached(tmp_path: Path) -> None:
    ex = _extractor(tmp_path, context=False)
    with torch.no_grad():
        ex.backbone.trunk[0][0].weight[0, 0, 1, 1, 1] = float("inf")
    ex._key = None  # the weights changed in place
    clip = random_clip("c", T=4)
    with pytest.raises(ValueError, match=r"clip 'c': the SmallVideoCNN .* NaN/inf 'agent'"):
        ex.features(clip)
    path = ex.cache_path(clip)
    assert path is not None and not path.exists()
