"""Pad any H×W to the network's multiple and crop back: never resize the user's image (§0)."""

from __future__ import annotations

import math

import torch
from torch import nn


class InputPadder:
    """Replicate-pads the bottom and right edges up to a multiple of ``multiple``.

    Padding on the right and bottom keeps pixel (0, 0) and the x ≥ d geometry of the left edge intact.
    """

    def __init__(self, height: int, width: int, multiple: int = 64):
        self.height, self.width = height, width
        self.pad_h = (-height) % multiple
        self.pad_w = (-width) % multiple

    def pad(self, *images: torch.Tensor) -> list[torch.Tensor]:
        """(B, C, H, W) → (B, C, H + pad_h, W + pad_w)."""
        if not (self.pad_h or self.pad_w):
            return list(images)
        return [nn.functional.pad(x, (0, self.pad_w, 0, self.pad_h), mode="replicate") for x in images]

    def unpad(self, x: torch.Tensor, scale: int = 0) -> torch.Tensor:
        """Crop a (B, C, H_s, W_s) map at scale 1/2^s back to ⌈H/2^s⌉ × ⌈W/2^s⌉."""
        h = math.ceil(self.height / 2**scale)
        w = math.ceil(self.width / 2**scale)
        return x[..., :h, :w]
