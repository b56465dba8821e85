"""Parameter and FLOP counts of a variant, computed on the meta device (no memory, no compute)."""

from __future__ import annotations

import math
from typing import Any

import torch
from torch.utils.flop_counter import FlopCounterMode

from ninet.config import NINetConfig


def count_parameters(model: torch.nn.Module) -> int:
    """Number of parameters (trainable or frozen)."""
    return sum(p.numel() for p in model.parameters())


def forward_gflops(config: NINetConfig, height: int = 576, width: int = 960) -> float:
    """GFLOPs (multiply–add = 2 FLOPs) of one forward pass at ``height``×``width``, batch 1.

    Counts convolutions and matrix products (correlation, deformable-conv einsums) as
    ``torch.utils.flop_counter`` does; sampling and element-wise ops are left out. Every counted
    op costs FLOPs linear in pixels, so the count is taken once at 64×64 (the network's multiple)
    on uninitialised weights and scaled to the padded size: exact, and fast for any size.
    """
    from ninet.models.ninet import NINet

    with torch.device("meta"):
        model = NINet(config)
    model = model.to_empty(device="cpu").eval()
    probe = torch.zeros(1, 3, NINet.multiple, NINet.multiple)
    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        model(probe, probe)
    padded = math.ceil(height / NINet.multiple) * math.ceil(width / NINet.multiple)
    return counter.get_total_flops() * padded / 1e9


def summarize(config: NINetConfig, height: int = 576, width: int = 960) -> dict[str, Any]:
    """Flags, parameter count and GFLOPs of one config, as ``ninet variants --json`` prints it."""
    from ninet.models.ninet import NINet

    with torch.device("meta"):
        params = count_parameters(NINet(config))
    return {
        "name": config.name,
        "paper_row": config.paper_row,
        "normal_branch": config.normal_branch,
        "attention": config.attention,
        "dynamic_filtering": config.dynamic_filtering,
        "propagation": config.propagation,
        "max_disp": config.max_disp,
        "width": config.width,
        "params": params,
        "gflops": round(forward_gflops(config, height, width), 2),
        "gflops_size": [height, width],
    }
