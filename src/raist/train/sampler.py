"""Training batches of clips of similar size: less padding, the same epochs.

A batch is padded to its largest clip (``raist.data.batch.collate``: V = 1 + the most agents),
and the network computes every padded (node, frame) entry. With shuffled batches of the demo's
clips (1 to 16 agents, 6 on average) V is about 12 and 70 % of the entries are padding.
``PooledBatchSampler`` shuffles the items as usual, cuts the permutation into pools of
``pool`` batches, sorts each pool by clip size and cuts it into batches, then shuffles the
batches: every item is seen once per epoch, the batches are still drawn at random from the
whole set, but each holds clips of about one size (V about 8 on the demo's clips). The draws
come from ``(seed, epoch)``; ``set_epoch`` (called by ``raist.train.module.TrainingEpochs``
before each epoch) redraws them.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator

import numpy as np
from torch.utils.data import Sampler


class PooledBatchSampler(Sampler[list[int]]):
    """Batches of items of about one size, drawn from pools of ``pool`` shuffled batches.

    Args:
        size_of: the size (agents) of item i in the current epoch.
        length: the number of items.
        batch_size: items per batch (the last batch of the epoch may be smaller).
        pool: batches per pool; 1 is plain shuffling.
        seed: seed of the draws (with the epoch).
    """

    def __init__(self, size_of: Callable[[int], int], length: int, batch_size: int, pool: int,
                 seed: int = 0) -> None:
        if batch_size < 1 or pool < 1:
            raise ValueError(f"PooledBatchSampler: batch_size and pool must be >= 1, got "
                             f"{batch_size} and {pool}")
        self.size_of = size_of
        self.length = length
        self.batch_size = batch_size
        self.pool = pool
        self.seed = seed
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        """Draw the batches of ``epoch``."""
        self.epoch = epoch

    def batches(self) -> list[list[int]]:
        """The batches of the current epoch, in the order they are served."""
        rng = np.random.default_rng((self.seed, self.epoch))
        order = rng.permutation(self.length)
        step = self.batch_size * self.pool
        batches: list[list[int]] = []
        for start in range(0, self.length, step):
            chunk = order[start : start + step]
            sizes = np.array([self.size_of(int(i)) for i in chunk])
            chunk = chunk[np.argsort(sizes, kind="stable")]
            batches += [chunk[k : k + self.batch_size].tolist()
                        for k in range(0, len(chunk), self.batch_size)]
        return [batches[k] for k in rng.permutation(len(batches))]

    def __iter__(self) -> Iterator[list[int]]:
        return iter(self.batches())

    def __len__(self) -> int:
        step = self.batch_size * self.pool
        return sum(-(-min(step, self.length - start) // self.batch_size)
                   for start in range(0, self.length, step))
