"""A deterministic, resumable, rank-sharded sampler: epoch e's order depends on (seed, e) only."""

from __future__ import annotations

from collections.abc import Iterator

import torch
from torch.utils.data import Dataset, Sampler


class EpochIndexed(Dataset):
    """Wraps a dataset so that an item ``(epoch, index)`` is sample ``index`` augmented as in ``epoch``
    (the epoch travels with the index, so data-loader workers need no shared state)."""

    def __init__(self, dataset: Dataset):
        self.dataset = dataset

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, item: tuple[int, int]):
        epoch, index = item
        if hasattr(self.dataset, "set_epoch"):
            self.dataset.set_epoch(epoch)
        sample = self.dataset[index]
        if hasattr(sample, "meta"):
            sample.meta["item"] = (int(epoch), int(index))  # which draw this is: the trainer's samples.jsonl
        return sample


class ResumableSampler(Sampler[tuple[int, int]]):
    """Shuffles ``size`` indices per epoch with ``torch.Generator`` seeded by (seed, epoch), deals
    them to ``world`` ranks (DistributedSampler's interleaving), and starts at ``start`` samples
    into this rank's share, so a resumed run sees exactly the sequence it would have seen.

    Each epoch is truncated to a whole number of batches per rank (``drop_last``).
    """

    def __init__(self, size: int, batch_size: int, seed: int = 0, rank: int = 0, world: int = 1):
        self.size, self.batch_size, self.seed, self.rank, self.world = size, batch_size, seed, rank, world
        self.epoch, self.start = 0, 0

    @property
    def batches_per_epoch(self) -> int:
        return (self.size // self.world) // self.batch_size

    def set_position(self, epoch: int, batch: int) -> None:
        """Continue at batch ``batch`` of epoch ``epoch``."""
        self.epoch, self.start = epoch, batch * self.batch_size

    def epoch_order(self, epoch: int) -> list[int]:
        """This rank's sample indices for ``epoch``, whole batches only."""
        generator = torch.Generator().manual_seed(self.seed * 1_000_003 + epoch)
        order = torch.randperm(self.size, generator=generator).tolist()
        mine = order[self.rank : self.batches_per_epoch * self.batch_size * self.world : self.world]
        return mine

    def __iter__(self) -> Iterator[tuple[int, int]]:
        """``(epoch, index)`` pairs, epoch after epoch, without end."""
        epoch, start = self.epoch, self.start
        while True:
            for index in self.epoch_order(epoch)[start:]:
                yield epoch, index
            epoch, start = epoch + 1, 0

    def __len__(self) -> int:
        return self.batches_per_epoch * self.batch_size
