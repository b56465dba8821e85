"""Re-initialise named parts of a model after its weights are loaded (``--reinit confidence``).

For a part whose trained weights are a dead end: the bundled v5 model's confidence heads sit at
c ≈ 1e-21 everywhere (sigmoid saturated; see :func:`ninet.train.losses.confidence_loss`), which also
keeps NDP's affinities from learning, since the propagation is weighted by c (Eq. 5). Starting those
heads afresh while the rest keeps its weights is a fine-tuning step, not a new architecture: the
state dict's keys and shapes stay the same.
"""

from __future__ import annotations

import torch

from ninet.errors import ConfigError


def reinitialise(model: torch.nn.Module, names: tuple[str, ...] | list[str]) -> int:
    """Re-draw the parameters (and reset the buffers) of every module under each dotted ``name``.

    Each submodule's own ``reset_parameters`` draws them (PyTorch's default initialisation, from the
    global RNG: seeded runs stay reproducible).

    Args:
        model: the network, weights already loaded.
        names: module paths, e.g. ``("confidence",)`` (every scale's head) or ``("confidence.s0",)``.

    Returns:
        The number of parameters re-drawn.

    Raises:
        ConfigError: a name that is no module of ``model``, listing the top-level ones.
    """
    drawn = 0
    for name in names:
        head = name.split(".", 1)[0]
        if hasattr(model, head) and getattr(model, head) is None:
            raise ConfigError(f"--reinit {name}: this variant has no {head}")
        try:
            part = model.get_submodule(name)
        except AttributeError:
            known = ", ".join(n for n, _ in model.named_children())
            raise ConfigError(f"--reinit {name}: not a part of this model; its parts: {known}") from None
        for module in reversed(list(part.modules())):  # children first: a parent's reset has the last word
            if hasattr(module, "reset_parameters"):
                module.reset_parameters()
                drawn += sum(p.numel() for p in module.parameters(recurse=False))
    return drawn
