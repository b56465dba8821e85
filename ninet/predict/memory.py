"""The size guard's two numbers: how much memory a network forward pass needs, and how much the machine has.

The estimate is measured, not derived (``benchmarks/README.md``, memory added by one ``predict`` call,
lite and full arl-ndp, the most expensive variant): lite (¼ width) grows ≈ 0.8 GB per megapixel of the
padded input (612 MB at 576×960, 1892 MB at 1152×1920, bf16; fp32 within a few %), full width ≈ 1.8 GB
per megapixel (10.6 GB at 2000×3000). Other widths are interpolated linearly in the channel
multiplier; the other variants need less (baseline lite: 389 MB at 576×960), so the estimate is an upper
bound for them. Around the network, a prediction at full size (inputs, disparity, normals, confidence,
the pictures drawn from them) adds :data:`FULL_SIZE_BYTES_PER_PX`.

The band match after the network (``band_sgm_radius`` r > 0, :mod:`ninet.models.band_sgm`) runs once the
network's features are freed, so a pass needs the larger of the two. Measured the same way (fp32, 1152×1920,
the band alone with its left-right check: 1056, 1737, 2472, 3247 MB added at r = 8, 16, 24, 32), it grows by
:data:`BAND_BYTES_PER_PX_PER_CANDIDATE` for each of its 2r + 1 candidates on top of
:data:`BAND_BYTES_PER_PX` (its views, centres and outputs, and the network's outputs it runs beside); the
bundled model's whole ``predict`` adds 2963 MB there, against 2188 MB with ``band_sgm_radius=0``.

The available memory is ``MemAvailable`` of ``/proc/meminfo`` on the CPU (None where it cannot be read:
no guard), the free memory of the GPU (``torch.cuda.mem_get_info`` plus what torch's cache holds free).
"""

from __future__ import annotations

import math

GB = 1e9
#: memory added per megapixel of padded input, bytes: lite (multiplier 0.25) and full (1.0) arl-ndp
LITE_BYTES_PER_MPX, FULL_BYTES_PER_MPX = 0.8e9, 1.8e9
#: what one forward pass adds on top of its per-pixel cost (buffers, oneDNN primitives), bytes
FIXED_BYTES = 0.2e9
#: the band match's memory per pixel of the input, bytes: a fixed part and one per band candidate
BAND_BYTES_PER_PX, BAND_BYTES_PER_PX_PER_CANDIDATE = 330.0, 21.0
#: bytes per pixel of the full-size arrays around the network: uint8 inputs and their float copies,
#: disparity + normals + confidence (float32) and the pictures drawn from them
FULL_SIZE_BYTES_PER_PX = 64
#: the share of the available memory a run may plan to use (the estimate is ±20 %, others use memory too)
HEADROOM = 0.8


def bytes_per_megapixel(width_multiplier: float) -> float:
    """Memory a forward pass adds per megapixel of padded input, bytes: linear in the channel multiplier
    through lite (0.25 → 0.8 GB) and full (1.0 → 1.8 GB), never below the lite slope's intercept."""
    slope = (FULL_BYTES_PER_MPX - LITE_BYTES_PER_MPX) / 0.75
    return max(LITE_BYTES_PER_MPX - 0.25 * slope, LITE_BYTES_PER_MPX + (width_multiplier - 0.25) * slope)


def band_bytes_per_megapixel(radius: int) -> float:
    """Memory the band match of radius r (px; 0: none) adds per megapixel, bytes (0 for r = 0)."""
    return 0.0 if radius <= 0 else 1e6 * (BAND_BYTES_PER_PX + BAND_BYTES_PER_PX_PER_CANDIDATE * (2 * radius + 1))


def forward_bytes(height: int, width: int, width_multiplier: float, multiple: int = 64, band_radius: int = 0) -> float:
    """Estimated memory of one forward pass on an H×W pair (padded up to ``multiple``), bytes: the network's, or
    the band match's of ``band_radius`` after it where that is larger."""
    padded = math.ceil(height / multiple) * multiple * math.ceil(width / multiple) * multiple
    rate = max(bytes_per_megapixel(width_multiplier), band_bytes_per_megapixel(band_radius))
    return FIXED_BYTES + padded / 1e6 * rate


def full_size_bytes(height: int, width: int) -> float:
    """Memory of the full-size arrays of one H×W prediction (inputs, outputs, pictures), bytes."""
    return float(height) * width * FULL_SIZE_BYTES_PER_PX


def _meminfo_available(path: str = "/proc/meminfo") -> float | None:
    try:
        with open(path) as handle:
            for line in handle:
                if line.startswith("MemAvailable:"):
                    return float(line.split()[1]) * 1024  # kB
    except (OSError, ValueError, IndexError):
        return None
    return None


def available_bytes(device=None) -> float | None:
    """Memory a forward pass on ``device`` can still use, bytes; None where it cannot be read (no guard).

    Args:
        device: a ``torch.device`` (or "cpu"); CUDA: free device memory plus torch's cached free blocks.
    """
    if device is not None and getattr(device, "type", str(device)) == "cuda":
        import torch

        try:
            free, _ = torch.cuda.mem_get_info(device)
            return float(free + torch.cuda.memory_reserved(device) - torch.cuda.memory_allocated(device))
        except (RuntimeError, AssertionError):
            return None
    return _meminfo_available()


def gigabytes(value: float) -> str:
    """``"12.3 GB"`` (10^9 bytes, one decimal), ``"0.61 GB"`` below 1 GB, ``"35 MB"`` below 0.1 GB."""
    if value < 0.1 * GB:
        return f"{value / 1e6:.0f} MB"
    return f"{value / GB:.{2 if value < GB else 1}f} GB"
