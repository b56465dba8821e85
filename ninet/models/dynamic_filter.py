"""k×k dynamic local-affinity filtering (Eq. 8, §9b): per-pixel, content-predicted smoothing kernels."""

from __future__ import annotations

import torch
from torch import nn

from ninet.models.blocks import ResBlock
from ninet.shapes import check_shapes

#: logit given to the kernel centre at initialisation (softmax → ≈0.87 on the centre for k = 3)
CENTRE_LOGIT = 4.0


def dynamic_filter(x: torch.Tensor, affinity: torch.Tensor, kernel: int, export: bool = False) -> torch.Tensor:
    """X̃_ij = Σ_{a,b} X_{i+a, j+b} · A_ij(a, b) (Eq. 8), zeros outside the image.

    Loops over the k² shifts, centre tap first, then row-major. The default path accumulates in place
    on the valid sub-rectangle of each shift: no padded copy and no k²-times unfold buffer. The export
    path adds the same products in the same order (rounded apart, not fused as in ``addcmul_``) out of
    place on a zero-padded copy: in-place updates of sub-rectangles export as ONNX ScatterND chains,
    5× slower on onnxruntime.

    Args:
        x: (B, C, H, W) features.
        affinity: (B, k², H, W) kernel weights, row-major over (a, b) ∈ [−k//2, k//2]².
        kernel: k.
        export: take the ONNX-traceable path.

    Returns:
        (B, C, H, W).
    """
    dims = check_shapes(x=(x, "B C H W"), affinity=(affinity, f"B {kernel * kernel} H W"))
    if export:
        return _padded_dynamic_filter(x, affinity, kernel)
    h, w, r = dims["H"], dims["W"], kernel // 2
    channels_last = x.is_contiguous(memory_format=torch.channels_last) and not x.is_contiguous()
    # per-pixel weights broadcast over channels vectorise along W in NCHW (≈4× faster than channels_last)
    x, affinity = x.contiguous(), affinity.to(x.dtype).contiguous()
    out = x * affinity[:, r * kernel + r : r * kernel + r + 1]  # centre tap
    for index in range(kernel * kernel):
        dy, dx = index // kernel - r, index % kernel - r
        if (dy, dx) == (0, 0) or abs(dy) >= h or abs(dx) >= w:
            continue
        rows, cols = slice(max(0, -dy), h - max(0, dy)), slice(max(0, -dx), w - max(0, dx))  # where p + (a, b) is inside
        src_rows, src_cols = slice(max(0, dy), h + min(0, dy)), slice(max(0, dx), w + min(0, dx))
        out[:, :, rows, cols].addcmul_(x[:, :, src_rows, src_cols], affinity[:, index : index + 1, rows, cols])
    return out.contiguous(memory_format=torch.channels_last) if channels_last else out


def _padded_dynamic_filter(x: torch.Tensor, affinity: torch.Tensor, kernel: int) -> torch.Tensor:
    """Eq. 8 on a zero-padded copy, out of place; slice ends relative to the padded size, so valid for any H, W."""
    r = kernel // 2
    padded = nn.functional.pad(x, (r, r, r, r))
    affinity = affinity.to(x.dtype)
    centre = r * kernel + r
    out = x * affinity[:, centre : centre + 1]
    for index in range(kernel * kernel):
        a, b = divmod(index, kernel)
        if index != centre:
            window = padded[:, :, a : (a - 2 * r) or None, b : (b - 2 * r) or None]
            out = out + window * affinity[:, index : index + 1]
    return out


class DynamicLocalFilter(nn.Module):
    """A residual block on Q predicts k² logits per pixel; softmax; filter X̂ with them (Eq. 8).

    Starts centre-heavy: zero weights on the logit layer, bias ``CENTRE_LOGIT`` on the centre tap.

    Attributes:
        export: filter the ONNX-traceable way (set by :meth:`ninet.models.ninet.NINet.for_export`).
    """

    def __init__(self, query_ch: int, hidden: int, kernel: int = 3):
        super().__init__()
        self.kernel = kernel
        self.export = False
        self.block = ResBlock(query_ch, hidden)
        self.logits = nn.Conv2d(hidden, kernel * kernel, 3, 1, 1)
        nn.init.zeros_(self.logits.weight)
        with torch.no_grad():
            self.logits.bias.zero_()
            self.logits.bias[kernel * kernel // 2] = CENTRE_LOGIT

    def forward(self, query: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
        """``query`` (B, query_ch, H, W), ``x`` (B, C, H, W) → (B, C, H, W)."""
        affinity = torch.softmax(self.logits(self.block(query)).contiguous(), dim=1)  # NCHW: vectorised over W
        return dynamic_filter(x, affinity, self.kernel, export=self.export)  # Eq. 8
