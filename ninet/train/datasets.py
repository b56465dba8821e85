"""The training and validation sets of a run, opened from its config's dataset specs."""

from __future__ import annotations

from torch.utils.data import Dataset, Subset

from ninet.data.augment import Augment
from ninet.errors import DataError
from ninet.train.config import TrainConfig


def open_train_set(config: TrainConfig) -> Dataset:
    """``config.data`` with random crops of ``config.crop`` and the ``config.augment`` overrides, and
    ``config.mix`` (augmented alike) mixed in at ``config.mix_fraction``.

    Raises:
        DataError: no pairs with ground truth, or images smaller than the crop.
    """
    from ninet.data.spec import open_dataset

    c = config
    augment = Augment.with_overrides(c.crop, c.augment)
    dataset = open_dataset(c.data, split="train", transform=augment, seed=c.seed)
    if len(dataset) == 0:
        raise DataError(f"{c.data}: no training pairs with ground truth")
    raw = dataset.datasets[0] if hasattr(dataset, "datasets") else dataset
    arrays = raw.load_arrays(0)
    h, w = arrays["left"].shape[:2]
    if c.crop[0] > h or c.crop[1] > w:
        raise DataError(f"{c.data}: --crop {c.crop[0]}x{c.crop[1]} is larger than its images ({h}x{w})")
    if c.mix is not None:
        from ninet.data.mix import MixedDataset

        extra = open_dataset(c.mix, split="train", transform=augment, seed=c.seed)
        if len(extra) == 0:
            raise DataError(f"--mix {c.mix}: no training pairs with ground truth")
        dataset = MixedDataset(dataset, extra, c.mix_fraction, f"{c.data} + {c.mix}@{c.mix_fraction:g}")
    return dataset


def open_val_sets(config: TrainConfig) -> dict[str, Subset]:
    """The validation sets of a run by label: each of ``config.val``, else the data's val split, else
    held-out synthetic scenes; at most ``config.val_count`` pairs of each, evenly spaced through it
    (a whole-folder set such as Middlebury 2005/2006 is read in scene order).

    Raises:
        DataError: a val spec that cannot be read.
    """
    from ninet.data.spec import open_dataset
    from ninet.data.synth.dataset import SyntheticDataset

    c = config
    if c.val:
        sets = {}
        for spec in c.val:
            sets[spec_label(spec, c.val)] = open_dataset(spec, split="val")  # may be empty: its metrics are None
    elif c.data.startswith("synth"):
        sets = {"synth": SyntheticDataset(c.val_count, *c.crop, validation=True)}
    else:
        try:
            dataset = open_dataset(c.data, split="val")
        except DataError:
            dataset = SyntheticDataset(c.val_count, *c.crop, validation=True)
        if len(dataset) == 0:
            dataset = SyntheticDataset(c.val_count, *c.crop, validation=True)
        sets = {spec_label(c.data, (c.data,)): dataset}
    return {label: Subset(data, evenly_spaced(len(data), c.val_count)) for label, data in sets.items()}


def evenly_spaced(n: int, k: int) -> list[int]:
    """``min(n, k)`` indices spread evenly over ``range(n)``, the first one 0.

    >>> evenly_spaced(10, 4), evenly_spaced(3, 8)
    ([0, 2, 5, 7], [0, 1, 2])
    """
    k = min(n, k)
    return [i * n // k for i in range(k)]


def spec_label(spec: str, specs: tuple[str, ...]) -> str:
    """A short name for ``spec`` in logs: its first folder's name (``drivingstereo``), or the spec
    itself where that name is not unique among ``specs``.

    >>> spec_label("middlebury:/data/middlebury2005_2006", ("middlebury:/data/middlebury2005_2006",))
    'middlebury2005_2006'
    """

    def short(text: str) -> str:
        if text.split(":", 1)[0].split("@", 1)[0] == "synth":
            return "synth"
        body = text.split(":", 1)[1] if ":" in text else text
        path = body.split("@", 1)[0].split(",", 1)[0].rstrip("/")
        return path.rsplit("/", 1)[-1] or text

    names = [short(s) for s in specs]
    return short(spec) if names.count(short(spec)) == 1 else spec
