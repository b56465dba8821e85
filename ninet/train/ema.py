"""An exponential moving average of the weights over a run (Polyak averaging) [R].

A fine-tuning run's validation swings by several points between neighbouring checkpoints, and the
uniform average of a few of them ("a soup", ``ninet average``) beats each of them (`docs/adaptation.md`).
This keeps that average as the run goes, so that what is validated, selected and checkpointed is the
average rather than the latest noisy step:

    θ̄_t = β_t · θ̄_{t−1} + (1 − β_t) · θ_t,    β_t = min(β, (1 + t) / (10 + t))

t counting the updates before this one (steps the NaN guard skipped are none), θ̄_0 the weights the run
starts from. The ramp of β_t is TensorFlow's ``ExponentialMovingAverage(num_updates=t)``: the first averages
follow the run closely (β_0 = 0.1), and β_t reaches β after t ≈ 9 / (1 − β) updates (β = 0.99: 891); from
there the average spans about the last 1 / (1 − β) steps.
Every floating-point entry of the state dict is averaged, BatchNorm's running statistics included (they
move with the weights they normalise for); integer entries (BatchNorm's batch counters) are copied.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import torch

from ninet.errors import CheckpointError, ConfigError


class WeightAverage:
    """θ̄, the moving average of a model's state dict.

    Args:
        model: the module whose state is averaged; θ̄_0 is a copy of its state now.
        decay: β in [0, 1); the horizon is about 1 / (1 − β) steps.

    Raises:
        ConfigError: β outside [0, 1).
    """

    def __init__(self, model: torch.nn.Module, decay: float):
        if not 0.0 <= decay < 1.0:
            raise ConfigError(f"--ema must be in [0, 1), got {decay}")
        self.decay = float(decay)
        self.updates = 0
        self.weights = {k: v.detach().clone() for k, v in model.state_dict().items()}

    def rate(self) -> float:
        """β_t of the next update."""
        return min(self.decay, (1 + self.updates) / (10 + self.updates))

    @torch.no_grad()
    def update(self, model: torch.nn.Module) -> None:
        """θ̄ ← β_t θ̄ + (1 − β_t) θ, for the model's current state θ."""
        beta = self.rate()
        for key, value in model.state_dict().items():
            average = self.weights[key]
            if average.is_floating_point():
                average.lerp_(value.detach().to(average.dtype), 1.0 - beta)  # exact where θ̄ = θ (frozen statistics)
            else:
                average.copy_(value)
        self.updates += 1

    @contextmanager
    def applied(self, model: torch.nn.Module) -> Iterator[torch.nn.Module]:
        """``model`` holding θ̄ inside the block, its own weights again after it (even on an error)."""
        own = {k: v.detach().clone() for k, v in model.state_dict().items()}
        model.load_state_dict(self.weights)
        try:
            yield model
        finally:
            model.load_state_dict(own)

    def state_dict(self) -> dict[str, Any]:
        """What a training state stores to resume the average exactly."""
        return {"decay": self.decay, "updates": self.updates, "weights": self.weights}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`'s output.

        Raises:
            CheckpointError: the state is not an average of this model's state dict.
        """
        weights = state.get("weights") if isinstance(state, dict) else None
        fits = isinstance(weights, dict) and set(weights) == set(self.weights) and isinstance(state.get("updates"), int)
        if not fits or any(tuple(v.shape) != tuple(self.weights[k].shape) for k, v in weights.items()):
            raise CheckpointError("the training state's weight average does not match this model")
        for key, value in weights.items():
            self.weights[key].copy_(value)
        self.updates = int(state["updates"])  # β is the run's own (its config), not the state's
