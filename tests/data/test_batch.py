import numpy as np
import pytest
import torch

from raist.data.batch import collate
from raist.data.clip import ClipValidationError
from raist.data.vocab import CAUSE_CLASSES
from tests.conftest import make_clip


def test_collate_pads_and_places_ego_at_node_zero():
    a = make_clip("a", num_agents=3, seed=1)
    b = make_clip("b", num_agents=1, seed=2)
    batch = collate([a, b])
    B, D, T, V = batch.appearance.shape
    assert (B, D, T, V) == (2, 8, 5, 4)
    assert batch.position.shape == (2, 3, 5, 4)
    assert batch.mask.shape == (2, 5, 4)
    # ego: always present, global feature, origin
    assert batch.mask[:, :, 0].all()
    torch.testing.assert_close(batch.appearance[0, :, :, 0], torch.from_numpy(a.features.ego.T))
    assert (batch.position[:, :, :, 0] == 0).all()
    # agents in order, zero where absent
    np.testing.assert_array_equal(batch.mask[0, :, 1:].numpy(), a.tracks.present.T)
    n, t = np.argwhere(~a.tracks.present)[0]
    assert (batch.appearance[0, :, t, n + 1] == 0).all()
    # padding
    assert not batch.mask[1, :, 2:].any()
    assert batch.track_ids.tolist() == [[-1, 10, 11, 12], [-1, 10, -1, -1]]
    np.testing.assert_array_equal(batch.vulnerable[0, 1:].numpy(), a.tracks.vulnerable)
    assert not batch.vulnerable[:, 0].any()
    assert batch.stop.tolist() == [1, 1]
    assert batch.cause.tolist() == [CAUSE_CLASSES.index("congestion")] * 2
    # risk objects (risk_ids = (10,)) marked at their nodes
    assert batch.risk.tolist() == [[False, True, False, False], [False, True, False, False]]


def test_collate_without_context_or_labels():
    batch = collate([make_clip(context=False, labels=False)])
    assert batch.context is None and batch.stop is None and batch.risk is None


def test_collate_errors():
    with pytest.raises(ClipValidationError, match="at least one clip"):
        collate([])
    with pytest.raises(ClipValidationError, match="T=5, D=8"):
        collate([make_clip("a"), make_clip("b", dim=4)])
    c = make_clip()
    c.features = None
    with pytest.raises(ClipValidationError, match="features"):
        collate([c])
