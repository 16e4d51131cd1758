import dataclasses

import numpy as np
import pytest

from raist.train.module import CounterfactualDataset, HiddenFramesDataset, item_agents
from raist.train.run import fit
from raist.train.sampler import PooledBatchSampler
from tests.conftest import make_clip
from tests.train.test_train import FAST, TINY, _clips

SIZES = [5, 1, 9, 3, 3, 7, 2, 8, 6, 4, 1, 2, 9]


def _sampler(pool: int, seed: int = 0) -> PooledBatchSampler:
    return PooledBatchSampler(SIZES.__getitem__, len(SIZES), batch_size=3, pool=pool, seed=seed)


def test_every_item_once_per_epoch_in_batches_sorted_within_their_pool():
    sampler = _sampler(pool=2)
    batches = sampler.batches()
    assert len(batches) == len(sampler) == 5  # pools of 6, 6, 1 items: 2 + 2 + 1 batches
    assert sorted(i for b in batches for i in b) == list(range(len(SIZES)))
    assert all(1 <= len(b) <= 3 for b in batches)
    # the same pools, rebuilt from the draw: each is the permutation's slice sorted by size
    order = np.random.default_rng((0, 0)).permutation(len(SIZES))
    for start in range(0, len(SIZES), 6):
        pool = sorted(order[start : start + 6].tolist(), key=SIZES.__getitem__)
        chunks = [pool[k : k + 3] for k in range(0, len(pool), 3)]
        assert all(chunk in batches for chunk in chunks)
    assert list(sampler) == batches  # iteration serves the same epoch


def test_the_draws_follow_seed_and_epoch():
    first = _sampler(pool=2).batches()
    assert _sampler(pool=2).batches() == first
    assert _sampler(pool=2, seed=1).batches() != first
    sampler = _sampler(pool=2)
    sampler.set_epoch(1)
    assert sampler.batches() != first
    with pytest.raises(ValueError, match="pool"):
        PooledBatchSampler(SIZES.__getitem__, 4, batch_size=2, pool=0)


def test_item_agents_equals_the_built_items():
    stop = make_clip("s", num_agents=5, seed=3)  # risk object 10
    stop.labels.risk_groups = ((11, 12),)
    data = HiddenFramesDataset(CounterfactualDataset([stop, *_clips(3)], seed=0, others_per_clip=2),
                               late_entry=0.5, early_exit=0.5, seed=0)
    assert len(data) > 4  # counterfactual items follow the clips
    for epoch in range(3):
        data.set_epoch(epoch)
        assert [item_agents(data, i) for i in range(len(data))] == [
            data[i].num_agents for i in range(len(data))]
    assert item_agents(_clips(3), 2) == 3  # a plain list: built


def test_fit_trains_on_pooled_batches(tmp_path):
    cfg = dataclasses.replace(FAST, size_pool=2)
    result = fit(_clips(12), _clips(4, seed=40), tmp_path, TINY, cfg)
    assert result.epochs_run == 2 and np.isfinite(result.best_val_loss)


def test_fit_draws_new_pooled_batches_every_epoch(tmp_path, monkeypatch):
    served = []
    batches = PooledBatchSampler.batches

    def spy(self):
        served.append(self.epoch)
        return batches(self)

    monkeypatch.setattr(PooledBatchSampler, "batches", spy)
    cfg = dataclasses.replace(FAST, size_pool=2, epochs=3)
    fit(_clips(12), _clips(4, seed=40), tmp_path, TINY, cfg)
    assert served == [0, 1, 2]  # Lightning alone left every epoch at epoch 0's batches
