"""A training set mixed from two at a fixed share: real pairs with a fraction of supervised (synthetic) ones.

``ninet adapt --data proxy:DIR --mix synth@0.3`` trains on the proxy pairs with 30 % of every epoch's
samples drawn from the synthetic scenes, so that what the model learnt there is not forgotten. The mix
is deterministic per epoch (resumable): epoch e holds every sample of the main set once and a window of
``extra_count`` samples of the other, starting where epoch e − 1's window ended, so a large synthetic set
is walked through across epochs instead of repeating its first scenes.
"""

from __future__ import annotations

from torch.utils.data import Dataset

from ninet.errors import DataError


def extra_count(main_count: int, fraction: float) -> int:
    """How many samples of the other set an epoch of ``main_count`` main samples holds for a share ``fraction``.

    >>> extra_count(100, 0.5), extra_count(100, 0.2), extra_count(3, 0.01)
    (100, 25, 1)
    """
    if not 0 < fraction < 1:
        raise DataError(f"mix fraction {fraction}: must lie strictly between 0 and 1")
    return max(1, round(main_count * fraction / (1 - fraction)))


class MixedDataset(Dataset):
    """``main`` whole, then ``extra_count(len(main), fraction)`` samples of ``extra`` per epoch.

    Args:
        main: the set being adapted to (e.g. SGBM proxies of real pairs).
        extra: the set mixed in (e.g. synthetic scenes with dense ground truth).
        fraction: the share of each epoch's samples that come from ``extra``, in (0, 1).
        name: the name in reports.
    """

    def __init__(self, main: Dataset, extra: Dataset, fraction: float, name: str):
        if len(main) == 0 or len(extra) == 0:
            raise DataError(f"{name}: a mix needs samples in both sets ({len(main)} and {len(extra)})")
        self.datasets = [main, extra]
        self.fraction = fraction
        self.name = name
        self.main_count = len(main)
        self.extra_count = extra_count(len(main), fraction)
        self.epoch = 0
        self.problems = [p for d in self.datasets for p in getattr(d, "problems", [])]

    def __len__(self) -> int:
        return self.main_count + self.extra_count

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch
        for dataset in self.datasets:
            if hasattr(dataset, "set_epoch"):
                dataset.set_epoch(epoch)

    def source(self, index: int) -> tuple[int, int]:
        """(which set, index in it) of sample ``index`` of the current epoch: 0 = main, 1 = extra."""
        if not 0 <= index < len(self):
            raise IndexError(index)
        if index < self.main_count:
            return 0, index
        offset = self.epoch * self.extra_count
        return 1, (offset + index - self.main_count) % len(self.datasets[1])

    def __getitem__(self, index: int):
        which, inner = self.source(index)
        return self.datasets[which][inner]

    def splits(self) -> dict[str, int]:
        counts = {f"{getattr(self.datasets[0], 'name', 'main')}/all": self.main_count}
        counts[f"{getattr(self.datasets[1], 'name', 'mix')}/mix"] = self.extra_count
        return counts
