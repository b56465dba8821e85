"""A learnt soft-argmin over the local cost window, after each residual stage, and at 1/8 on the head [R].

Measured on v10 (``docs/diagnosis.md``): the residual stages learnt to correct the coarser scale's
errors from the decoder features, not to read the match in their cost window. Forced to the ground
truth, the full-resolution stage spoils it to 22 % bad-2; the plain winner of its window beats the
model's output on Middlebury by 11.6 points. This step reads the window as a match, as RAFT-Stereo's
update reads its correlation lookup: at every pixel a distribution over the 2r + 1 offsets,

    p_k = softmax_k(β · C_k + Δ_k),      d ← ReLU(d + 2^s · g · Σ_k p_k · k),

with C the cosine window at the stage's output (:func:`ninet.models.local_cost.local_correlation`),
β a learnt sharpness, Δ learnt logits and g a learnt gate, both from a small conv net over the window,
the left image and the decoder features. Δ and g start at zero, so a step added to a trained model
leaves its output unchanged; training opens the gate where reading the window lowers the loss.

``coarse_window_match`` puts the same step at 1/8, on the regression of the disparity head, over a
window of the encoder's 1/8 features (conv3, the ones the correlation reads): there r pixels reach 8r
full-resolution pixels, past the finer windows' reach (``docs/diagnosis.md``: the plain winner of that
window alone brings 21 points more of Middlebury's pixels within 4 px, and loses on DrivingStereo, so
the gate has to choose).
"""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.blocks import concat, conv, scaled
from ninet.models.warp import full_precision, full_precision_forward

#: β at the start: cosines of the window differ by ~0.01–0.1, so β = 10 gives a soft winner
INITIAL_SHARPNESS = 10.0


def soft_argmin_offset(logits: torch.Tensor, radius: int) -> torch.Tensor:
    """Σ_k softmax_k(logits) · k, k = −r … r: the expected offset of the window (B, 2r + 1, H, W) → (B, 1, H, W)."""
    offsets = torch.arange(-radius, radius + 1, dtype=logits.dtype, device=logits.device).view(1, -1, 1, 1)
    return (torch.softmax(logits, dim=1) * offsets).sum(1, keepdim=True)


class WindowMatch(nn.Module):
    """Offset g · Σ_k p_k k (B, 1, H_s, W_s), in scale-s pixels, from the cost window at the current disparity.

    Args:
        radius: r of the window (its 2r + 1 channels).
        feature_ch: channels of the decoder features F_s at this scale.
        width: channel multiplier.
    """

    def __init__(self, radius: int, feature_ch: int, width: float):
        super().__init__()
        self.radius = radius
        window = 2 * radius + 1
        hidden = scaled(32, width)
        self.context = nn.Sequential(conv(window + 3 + feature_ch, hidden), conv(hidden, hidden))
        self.logits = nn.Conv2d(hidden, window, 1)
        self.gate = nn.Conv2d(hidden, 1, 1)
        self.sharpness = nn.Parameter(torch.tensor(INITIAL_SHARPNESS))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        """Δ and g at zero, β at its start: the step moves nothing (``--reinit`` calls it after its children's)."""
        for layer in (self.logits, self.gate):
            nn.init.zeros_(layer.weight)
            nn.init.zeros_(layer.bias)
        with torch.no_grad():
            self.sharpness.fill_(INITIAL_SHARPNESS)

    def forward(self, cost: torch.Tensor, image: torch.Tensor, features: torch.Tensor) -> torch.Tensor:
        """``cost`` (B, 2r + 1, H, W) cosines, ``image`` (B, 3, H, W) the left view, ``features`` (B, F, H, W)
        → (B, 1, H, W) offset in the pixels of this scale, float32."""
        hidden = self.context(concat([cost, image, features]))
        logits = self.sharpness * full_precision(cost) + full_precision_forward(self.logits, hidden)
        return full_precision_forward(self.gate, hidden) * soft_argmin_offset(logits, self.radius)
