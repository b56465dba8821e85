"""The training and validation sets of a run, opened from its config's dataset specs."""

from __future__ import annotations

from torch.utils.data import Dataset, Subset

from ninet.data.augment import Augment
from ninet.errors import DataError
from ninet.train.config import TrainConfig


def open_train_set(config: TrainConfig) -> Dataset:
    """``config.data`` with random crops of ``config.crop``.

    Raises:
        DataError: no pairs with ground truth, or images smaller than the crop.
    """
    from ninet.data.spec import open_dataset

    c = config
    dataset = open_dataset(c.data, split="train", transform=Augment(crop=c.crop), seed=c.seed)
    if len(dataset) == 0:
        raise DataError(f"{c.data}: no training pairs with ground truth")
    raw = dataset.datasets[0] if hasattr(dataset, "datasets") else dataset
    arrays = raw.load_arrays(0)
    h, w = arrays["left"].shape[:2]
    if c.crop[0] > h or c.crop[1] > w:
        raise DataError(f"{c.data}: --crop {c.crop[0]}x{c.crop[1]} is larger than its images ({h}x{w})")
    return dataset


def open_val_set(config: TrainConfig) -> Subset:
    """At most ``config.val_count`` pairs: ``config.val``, else the data's val split, else held-out synthetic scenes."""
    from ninet.data.spec import open_dataset
    from ninet.data.synth.dataset import SyntheticDataset

    c = config
    if c.val:
        dataset = open_dataset(c.val, split="val")
    elif c.data.startswith("synth"):
        dataset = SyntheticDataset(c.val_count, *c.crop, validation=True)
    else:
        try:
            dataset = open_dataset(c.data, split="val")
        except DataError:
            dataset = SyntheticDataset(c.val_count, *c.crop, validation=True)
        if len(dataset) == 0:
            dataset = SyntheticDataset(c.val_count, *c.crop, validation=True)
    return Subset(dataset, range(min(len(dataset), c.val_count)))
