"""Synthetic scenes as a dataset, generated on the fly: the embedded default for training and tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from torch.utils.data import Dataset

from ninet.data.base import Transform
from ninet.data.sample import StereoSample

#: seeds of the held-out validation scenes start here, far from any training index
VALIDATION_SEED_OFFSET = 1_000_000_000
DEFAULT_COUNT = 10_000


class SyntheticDataset(Dataset):
    """``count`` synthetic scenes; scene ``i`` is ``render_scene(seed + i)``: deterministic, exact GT.

    Args:
        count: number of scenes.
        height, width: scene size (pixels).
        max_disp: largest disparity the generator produces (pixels); default min(192, width / 3).
        seed: seed of scene 0 (use :data:`VALIDATION_SEED_OFFSET` or ``validation=True`` for held-out sets).
        textures: a folder of photographs to texture a share of the surfaces with (None: procedural only).
        transform: augmentation applied to the arrays.
        validation: draw from the held-out seed range.
    """

    def __init__(
        self,
        count: int = DEFAULT_COUNT,
        height: int = 320,
        width: int = 640,
        max_disp: int | None = None,
        seed: int = 0,
        textures: str | Path | None = None,
        transform: Transform | None = None,
        validation: bool = False,
        generator: dict[str, Any] | None = None,
    ):
        from ninet.data.synth.scene import SynthConfig

        self.count = count
        self.config = SynthConfig.for_size(height, width, max_disp, **(generator or {}))
        self.seed = seed + (VALIDATION_SEED_OFFSET if validation else 0)
        self.textures = Path(textures) if textures else None
        self.transform = transform
        self.epoch = 0
        self.name = "synth"
        self.problems: list[str] = []
        self._photos = None

    def __len__(self) -> int:
        return self.count

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def splits(self) -> dict[str, int]:
        return {"validation" if self.seed >= VALIDATION_SEED_OFFSET else "train": self.count}

    @property
    def photos(self):
        if self._photos is None and self.textures is not None:
            from ninet.data.synth.scene import load_photos

            self._photos = load_photos(self.textures)
        return self._photos

    def load_arrays(self, index: int) -> dict:
        from ninet.data.synth.scene import render_scene

        if not 0 <= index < self.count:
            raise IndexError(index)
        scene = render_scene(self.seed + index, self.config, self.photos)
        return {
            "left": scene["left"],
            "right": scene["right"],
            "disparity": scene["disparity"],
            "valid": np.ones(scene["disparity"].shape, bool),
            "normals": scene["normals"],
            "normal_valid": np.ones(scene["disparity"].shape, bool),
            "occlusion": scene["occlusion"],
        }

    def meta(self, index: int) -> dict:
        return {"dataset": "synth", "split": self.splits().popitem()[0], "index": index, "name": f"seed{self.seed + index}",
                "seed": self.seed + index, "textures": str(self.textures) if self.textures else None}  # fmt: skip

    def __getitem__(self, index: int) -> StereoSample:
        arrays = self.load_arrays(index)
        if self.transform is not None:
            arrays = self.transform(arrays, np.random.default_rng((self.seed, self.epoch, index)))
        return StereoSample.from_numpy(**arrays, meta=self.meta(index))
