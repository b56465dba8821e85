"""1-D correlation cost volume (Eq. 1, §2) and the right features shifted by every disparity it reads.

Each function has a default path and an ONNX-traceable one (``export=True``): ``Tensor.unfold``
with the feature width as window size cannot be exported for a dynamic width, so the export path
takes D slices of the zero-padded right features instead (the same values, summed in another order).
"""

from __future__ import annotations

import torch
from torch import nn

from ninet.shapes import check_shapes


def _pad_for_shifts(right: torch.Tensor, levels: int) -> torch.Tensor:
    """``right`` (B, C, H, W) with D − 1 zero columns on the left: padded[..., x + D − 1 − d] = f_r(x − d)."""
    return nn.functional.pad(right, (levels - 1, 0))


def _shift(padded: torch.Tensor, levels: int, d: int) -> torch.Tensor:
    """f_r(x − d), (B, C, H, W), from :func:`_pad_for_shifts`' output.

    Both slice ends are relative to the tensor's ends, so a traced graph follows any width.
    """
    return padded[..., levels - 1 - d : (-d if d else None)]


def _windows(right: torch.Tensor, levels: int) -> torch.Tensor:
    """(B, C, H, D, W) strided view, windows[:, :, :, d, x] = f_r(x − d), 0 where x < d (not ONNX-exportable)."""
    return _pad_for_shifts(right, levels).unfold(3, right.shape[-1], 1).flip(3)


def shifted_right(right: torch.Tensor, levels: int, export: bool = False) -> torch.Tensor:
    """The right features at every disparity: out[:, :, d, y, x] = f_r(x − d, y), 0 where x < d.

    Args:
        right: (B, C, H, W) right features.
        levels: number of disparities D (0 … D−1, in the features' pixels).
        export: build it from D slices (ONNX-traceable, a new tensor) instead of a strided view.

    Returns:
        (B, C, D, H, W).
    """
    if export:
        padded = _pad_for_shifts(right, levels)
        return torch.stack([_shift(padded, levels, d) for d in range(levels)], 2)
    return _windows(right, levels).permute(0, 1, 3, 2, 4)


def correlation_1d(left: torch.Tensor, right: torch.Tensor, levels: int, export: bool = False) -> torch.Tensor:
    """Horizontal correlation: ``Corr(d, x, y) = mean_c f_l(x, y) · f_r(x − d, y)`` for x ≥ d, else 0 (Eq. 1).

    The paper's Eq. 1 swaps the l and r indices; this is the DispNetC/FADNet form.

    Args:
        left: (B, C, H, W) left features.
        right: (B, C, H, W) right features.
        levels: number of disparities D (0 … D−1, in the features' pixels).
        export: the ONNX-traceable path: D products of slices, each summed over C (no (B, C, D, H, W) buffer).

    Returns:
        (B, D, H, W) cost volume.
    """
    check_shapes(left=(left, "B C H W"), right=(right, "B C H W"))
    if export:
        padded = _pad_for_shifts(right, levels)
        return torch.stack([(left * _shift(padded, levels, d)).sum(1) for d in range(levels)], 1) / left.shape[1]
    return torch.einsum("bchw,bchdw->bdhw", left, _windows(right, levels)) / left.shape[1]


def domain_normalise(features: torch.Tensor, eps: float = 1e-5) -> torch.Tensor:
    """DSMNet's domain normalisation of (B, C, H, W) features, scaled so that Eq. 1's mean is a cosine.

    Instance norm (each channel of each image to zero mean, unit variance over H×W), then each pixel's
    C-vector to length √C: ``correlation_1d`` of two such maps (a mean over C) is the cosine similarity
    of the instance-normalised features, in [−1, 1] whatever the images' contrast or colour.
    """
    x = nn.functional.instance_norm(features.float(), eps=eps)
    return (nn.functional.normalize(x, dim=1, eps=eps) * features.shape[1] ** 0.5).to(features.dtype)


class Correlation(nn.Module):
    """``correlation_1d`` over ``levels`` disparities, as a module.

    Attributes:
        export: take the ONNX-traceable path (set by :meth:`ninet.models.ninet.NINet.for_export`).
    """

    def __init__(self, levels: int):
        super().__init__()
        self.levels = levels
        self.export = False

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """``left``, ``right`` (B, C, H, W) → (B, D, H, W) (Eq. 1)."""
        return correlation_1d(left, right, self.levels, export=self.export)
