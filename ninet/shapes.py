"""One helper that checks tensor shapes at public boundaries and ties dimensions across arguments."""

from __future__ import annotations

import torch

from ninet.errors import ShapeError


def check_shapes(dims: dict[str, int] | None = None, **tensors: tuple[torch.Tensor, str]) -> dict[str, int]:
    """Check named tensors against space-separated shape specs and tie their named dimensions.

    Each spec token is an integer (that exact size) or a name (bound on first sight, equal
    everywhere after). ``*`` matches any size.

    Args:
        dims: dimensions already bound, e.g. ``{"B": 2}``.
        **tensors: ``name=(tensor, "B 3 H W")``.

    Returns:
        The bound dimensions, e.g. ``{"B": 2, "H": 64, "W": 128}``.

    Raises:
        ShapeError: naming the argument, its shape and the expected spec.

    Example:
        >>> import torch
        >>> check_shapes(left=(torch.zeros(1, 3, 4, 5), "B 3 H W"), right=(torch.zeros(1, 3, 4, 5), "B 3 H W"))
        {'B': 1, 'H': 4, 'W': 5}
    """
    bound = dict(dims or {})
    for name, (tensor, spec) in tensors.items():
        if not isinstance(tensor, torch.Tensor):
            raise ShapeError(f"{name}: expected a tensor of shape ({spec}), got {type(tensor).__name__}")
        tokens = spec.split()
        shape = tuple(tensor.shape)
        if len(tokens) != len(shape):
            raise ShapeError(f"{name}: expected shape ({spec}), got {shape}")
        for token, size in zip(tokens, shape):
            if token == "*":
                continue
            if token.isdigit():
                if int(token) != size:
                    raise ShapeError(f"{name}: expected shape ({spec}), got {shape}")
            elif token in bound and bound[token] != size:
                raise ShapeError(f"{name}: expected shape ({spec}) with {token}={bound[token]}, got {shape}")
            else:
                bound[token] = size
    return bound
