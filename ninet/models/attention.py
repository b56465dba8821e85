"""Error attention (Eq. 7, §9a, after EDNet): re-weight the residual input by where the warp is wrong."""

from __future__ import annotations

import torch
from torch import nn


class ErrorAttention(nn.Module):
    """X̂ = X ⊙ σ(1×1 → 3×3 → 1×1 (Q)) (Eq. 7).

    Args:
        query_ch: channels of Q = [I_l, I_r, d/2^s, E_s, n_s].
        out_ch: channels of X = [Q, F_s].
        hidden: width of the attention convs.
        spatial: one map (B, 1, H, W) broadcast over X's channels, as the paper and the authors'
            ``SA_Module2`` [P, C]; False: one map per channel of X, (B, out_ch, H, W).
    """

    def __init__(self, query_ch: int, out_ch: int, hidden: int, spatial: bool = True):
        super().__init__()
        self.net = nn.Sequential(
            nn.Conv2d(query_ch, hidden, 1), nn.ReLU(inplace=True),
            nn.Conv2d(hidden, hidden, 3, 1, 1), nn.ReLU(inplace=True),
            nn.Conv2d(hidden, 1 if spatial else out_ch, 1),
        )  # fmt: skip

    def forward(self, query: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """``query`` (B, query_ch, H, W), ``x`` (B, out_ch, H, W) → (B, out_ch, H, W)."""
        return x * torch.sigmoid(self.net(query))  # Eq. 7
