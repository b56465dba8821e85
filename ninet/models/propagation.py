"""Disparity propagation: NDP (learned offsets, Eq. 4–6, §7) and LDP (fixed 8-neighbourhood, Eq. 2–3, §8).

Both are one mechanism: sample 8 neighbours of the disparity and of its confidence, normalise
confidence-weighted affinities (Eq. 5), mix (Eq. 6). LDP is NDP with the offsets fixed at zero.
"""

from __future__ import annotations

import torch
from torch import nn

from ninet.config import AFFINITY_NORMALISATIONS
from ninet.errors import ConfigError
from ninet.models.blocks import scaled
from ninet.models.kernels import propagate as fused_propagate
from ninet.models.kernels import use_fused
from ninet.models.warp import full_precision, full_precision_forward, normalise_grid, pixel_grid
from ninet.shapes import check_shapes

#: (dy, dx) of the 8 neighbours p_i of the 3×3 window, row-major without the centre
NEIGHBOURS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def sample_neighbours(maps: torch.Tensor, offsets: torch.Tensor | None) -> torch.Tensor:
    """Read ``maps`` at p + p_i + Δp_i for the 8 neighbours: bilinear, zeros outside the image.

    Args:
        maps: (B, C, H, W), e.g. disparity and confidence stacked.
        offsets: (B, 8, 2, H, W) learned (Δy, Δx) in pixels, or None for the fixed neighbourhood.

    Returns:
        (B, C, 8, H, W).
    """
    b, c, h, w = maps.shape
    if offsets is None:  # integer shifts: exact, no interpolation
        padded = nn.functional.pad(maps, (1, 1, 1, 1))
        return torch.stack([padded[:, :, 1 + dy : 1 + dy + h, 1 + dx : 1 + dx + w] for dy, dx in NEIGHBOURS], 2)
    check_shapes(dims={"B": b, "H": h, "W": w}, offsets=(offsets, "B 8 2 H W"))
    offsets = full_precision(offsets)
    maps = full_precision(maps)
    ys, xs = pixel_grid(h, w, offsets)
    fixed = torch.tensor(NEIGHBOURS, dtype=offsets.dtype, device=offsets.device).view(1, 8, 2, 1, 1)
    pos = offsets + fixed  # (B, 8, 2, H, W)
    grid = normalise_grid(ys + pos[:, :, 0], xs + pos[:, :, 1], h, w)  # (B, 8, H, W, 2)
    sampled = nn.functional.grid_sample(
        maps, grid.reshape(b, 8 * h, w, 2).to(maps.dtype), mode="bilinear", padding_mode="zeros", align_corners=True
    )
    return sampled.view(b, c, 8, h, w)


def affinity_terms(
    affinity: torch.Tensor, confidence: torch.Tensor, normalisation: str = "paper", eps: float = 1e-6
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 5 as numerator and denominator: ã_i = a_i c_i / max(ε, Σ_j |a_j c_j|); ``"nlspn"`` floors at 1.

    The one place Eq. 5 is computed. It returns the quotient's two terms so that :func:`propagate`
    can divide its Eq. 6 sum once, instead of dividing each of the 8 terms.

    Args:
        affinity: (B, 8, H, W) a_i. confidence: (B, 8, H, W) c at the neighbour positions.
        normalisation: ``"paper"`` (floor ``eps``) or ``"nlspn"`` (floor 1).

    Returns:
        ``(weighted, norm)``: (B, 8, H, W) a_i c_i and (B, 1, H, W) max(floor, Σ_j |a_j c_j|).

    Raises:
        ConfigError: an unknown ``normalisation``.
    """
    weighted = affinity * confidence
    return weighted, weighted.abs().sum(1, keepdim=True).clamp_min(affinity_floor(normalisation, eps))


def affinity_floor(normalisation: str, eps: float) -> float:
    """The floor of Eq. 5's denominator: ``eps`` for ``"paper"``, 1 for ``"nlspn"``; ConfigError otherwise."""
    if normalisation not in AFFINITY_NORMALISATIONS:
        raise ConfigError(f"unknown affinity normalisation {normalisation!r}: use one of {AFFINITY_NORMALISATIONS}")
    return eps if normalisation == "paper" else 1.0


def normalise_affinities(
    affinity: torch.Tensor, confidence: torch.Tensor, normalisation: str = "paper", eps: float = 1e-6
) -> torch.Tensor:
    """ã_i of Eq. 5, the quotient of :func:`affinity_terms`.

    Args:
        affinity: (B, 8, H, W) a_i. confidence: (B, 8, H, W) c at the neighbour positions.

    Returns:
        (B, 8, H, W) ã with Σ_i |ã_i| ≤ 1.
    """
    weighted, norm = affinity_terms(affinity, confidence, normalisation, eps)
    return weighted / norm


def affinities(logits: torch.Tensor, gamma: torch.Tensor, per_neighbour: bool = False) -> torch.Tensor:
    """a_i = tanh(â_i)/γ, or tanh(â_i)/(γ·K) with K = 8 neighbours (``per_neighbour``, NLSPN's and the authors' code).

    Args:
        logits: (B, 8, H, W) â_i. gamma: the learnable scalar γ.

    Returns:
        (B, 8, H, W) a_i, |a_i| < 1/γ (or 1/(γK)).
    """
    return torch.tanh(logits) / (gamma * len(NEIGHBOURS) if per_neighbour else gamma)


def propagate(
    disparity: torch.Tensor,
    confidence: torch.Tensor,
    affinity: torch.Tensor,
    offsets: torch.Tensor | None = None,
    normalisation: str = "paper",
    eps: float = 1e-6,
) -> torch.Tensor:
    """One propagation step, d̃_p = Σ_i ã_i d(p + p_i + Δp_i) + (1 − Σ_i ã_i) d_p (Eq. 6), ã from Eq. 5.

    Args:
        disparity: (B, 1, H, W) pixels. confidence: (B, 1, H, W) in [0, 1].
        affinity: (B, 8, H, W) a_i. offsets: (B, 8, 2, H, W) (Δy, Δx) pixels, or None (LDP, Eq. 3).

    Returns:
        (B, 1, H, W) propagated disparity, pixels.
    """
    check_shapes(disparity=(disparity, "B 1 H W"), confidence=(confidence, "B 1 H W"), affinity=(affinity, "B 8 H W"))
    if offsets is not None and use_fused(disparity, confidence, affinity, offsets):  # C++ (ninet.models.kernels)
        check_shapes(dims={"B": disparity.shape[0], "H": disparity.shape[2], "W": disparity.shape[3]},
                     offsets=(offsets, "B 8 2 H W"))  # fmt: skip
        return fused_propagate(disparity, confidence, affinity, offsets, affinity_floor(normalisation, eps))
    neighbours = sample_neighbours(torch.cat([disparity, confidence], 1), offsets)  # (B, 2, 8, H, W)
    weighted, norm = affinity_terms(affinity, neighbours[:, 1], normalisation, eps)  # Eq. 5
    # Eq. 6 rearranged, Σ ã_i d_i + (1 − Σ ã_i) d = d + Σ_i a_i c_i (d_i − d) / max(ε, Σ|a c|): fewer full-size passes
    return disparity + (weighted * (neighbours[:, 0] - disparity)).sum(1, keepdim=True) / norm


class Propagation(nn.Module):
    """NDP (``learn_offsets=True``) or LDP: guidance G = [n_s, I_l, I_r, E_s] → offsets and affinities.

    The last guidance layer is zero-initialised, so the module starts as the identity.

    Args:
        guidance_ch: channels of G (12 with normals, 9 without).
        width: channel multiplier (guidance stack 32 → 64 at full width).
        learn_offsets: NDP's learned offsets (Eq. 4); False gives LDP.
        iterations, fusion, normalisation, eps, gamma: §7 options.
        per_neighbour: a_i = tanh(â_i)/(γ·8), NLSPN's and the authors' scale; False: tanh(â_i)/γ.
    """

    def __init__(
        self,
        guidance_ch: int,
        width: float,
        learn_offsets: bool,
        iterations: int = 1,
        fusion: float = 1.0,
        normalisation: str = "paper",
        eps: float = 1e-6,
        gamma: float = 0.5,
        per_neighbour: bool = False,
    ):
        super().__init__()
        self.learn_offsets, self.per_neighbour = learn_offsets, per_neighbour
        self.iterations, self.fusion, self.normalisation, self.eps = iterations, fusion, normalisation, eps
        c1, c2 = scaled(32, width), scaled(64, width)
        out = 24 if learn_offsets else 8
        self.guidance = nn.Sequential(
            nn.Conv2d(guidance_ch, c1, 3, 1, 1), nn.ReLU(inplace=True),
            nn.Conv2d(c1, c2, 3, 1, 1), nn.ReLU(inplace=True),
            nn.Conv2d(c2, out, 3, 1, 1),
        )  # fmt: skip
        nn.init.zeros_(self.guidance[-1].weight)
        nn.init.zeros_(self.guidance[-1].bias)
        self.gamma = nn.Parameter(torch.tensor(float(gamma)))

    def forward(self, disparity: torch.Tensor, confidence: torch.Tensor, guidance: torch.Tensor) -> torch.Tensor:
        """``disparity``, ``confidence`` (B, 1, H, W); ``guidance`` (B, guidance_ch, H, W) → (B, 1, H, W)."""
        # the last layer in float32: its offsets say where disparities are read (bf16 ones moved single pixels by
        # up to 3 px on the FlyingThings3D fixture); NCHW planes so the slices below are contiguous
        out = full_precision_forward(self.guidance[-1], self.guidance[:-1](guidance)).contiguous()
        b, _, h, w = out.shape
        offsets = out[:, :16].reshape(b, 8, 2, h, w) if self.learn_offsets else None  # Eq. 4: Δp_i
        affinity = affinities(out[:, -8:], self.gamma, self.per_neighbour)
        propagated = disparity
        for _ in range(self.iterations):
            propagated = propagate(propagated, confidence, affinity, offsets, self.normalisation, self.eps)
        return (1 - self.fusion) * disparity + self.fusion * propagated if self.fusion < 1 else propagated
