"""MixedDataset: the share of each epoch from the other set, walked through across epochs."""

import pytest
from torch.utils.data import Dataset

from ninet.data.mix import MixedDataset, extra_count
from ninet.errors import DataError


class Items(Dataset):
    def __init__(self, tag, n):
        self.tag, self.n, self.name, self.epochs = tag, n, tag, []

    def __len__(self):
        return self.n

    def __getitem__(self, i):
        if not 0 <= i < self.n:
            raise IndexError(i)
        return (self.tag, i)

    def set_epoch(self, epoch):
        self.epochs.append(epoch)


def test_an_epoch_holds_the_main_set_once_and_the_asked_share_of_the_other():
    for main_n, fraction in ((10, 0.5), (8, 0.2), (30, 0.3)):
        mixed = MixedDataset(Items("a", main_n), Items("b", 1000), fraction, "m")
        items = [mixed[i] for i in range(len(mixed))]
        assert sorted(i for t, i in items if t == "a") == list(range(main_n))
        share = sum(t == "b" for t, _ in items) / len(items)
        assert abs(share - fraction) <= 1 / len(items)


def test_the_other_set_is_walked_through_across_epochs_and_wraps():
    main, extra = Items("a", 4), Items("b", 6)
    mixed = MixedDataset(main, extra, 0.5, "m")  # 4 of the other set per epoch
    seen = []
    for epoch in range(3):
        mixed.set_epoch(epoch)
        seen.append([mixed[i][1] for i in range(4, 8)])
    assert seen == [[0, 1, 2, 3], [4, 5, 0, 1], [2, 3, 4, 5]]
    assert main.epochs == extra.epochs == [0, 1, 2]
    with pytest.raises(IndexError):
        mixed[8]


def test_bad_fractions_and_empty_sets_are_refused():
    assert extra_count(100, 0.25) == 33
    for fraction in (0, 1, -0.5, 1.5):
        with pytest.raises(DataError, match="strictly between 0 and 1"):
            extra_count(10, fraction)
    with pytest.raises(DataError, match="needs samples in both sets"):
        MixedDataset(Items("a", 0), Items("b", 3), 0.5, "m")
