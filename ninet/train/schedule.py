"""The learning-rate and phase schedule: normal pre-training, then joint training with step milestones (§11)."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import torch

from ninet.errors import ConfigError


@dataclass(frozen=True)
class Schedule:
    """Phases and learning rate as functions of the global step.

    ``normal_steps`` steps train the normal branch alone (normal loss only), the rest are joint.
    Joint-phase lr: ``base_lr`` × the factor of the last milestone passed. A shorter run keeps the
    same shape: every length is a fraction of the run. The first ``warmup_steps`` steps of the run
    scale it by (step + 1) / warmup_steps (a linear warm-up).
    """

    total_steps: int
    steps_per_epoch: int
    normal_steps: int
    base_lr: float
    milestones: tuple[int, ...]
    factors: tuple[float, ...]
    warmup_steps: int = 0

    @classmethod
    def build(cls, total_steps: int, steps_per_epoch: int, base_lr: float, normal_fraction: float,
              milestones: tuple[float, ...], factors: tuple[float, ...], warmup_steps: int = 0) -> "Schedule":  # fmt: skip
        normal = int(round(total_steps * normal_fraction))
        joint = total_steps - normal
        absolute = tuple(normal + int(math.ceil(joint * m)) for m in milestones)
        return cls(total_steps, max(1, steps_per_epoch), normal, base_lr, absolute, tuple(factors), warmup_steps)

    def phase(self, step: int) -> str:
        """"normal" during normal pre-training, else "joint"."""
        return "normal" if step < self.normal_steps else "joint"

    def lr(self, step: int) -> float:
        """Learning rate of step ``step`` (0-based)."""
        passed = bisect.bisect_right(self.milestones, step)
        lr = self.base_lr * (self.factors[passed - 1] if passed else 1.0)
        if step < self.warmup_steps:
            lr *= (step + 1) / self.warmup_steps
        return lr

    def epoch(self, step: int) -> int:
        return step // self.steps_per_epoch

    def is_epoch_end(self, step: int) -> bool:
        """True after the last step of an epoch (``step`` 0-based)."""
        return (step + 1) % self.steps_per_epoch == 0


def parameter_groups(model: torch.nn.Module, lr_scale: dict[str, float]) -> list[dict]:
    """The optimiser's parameter groups: one per ``lr_scale`` prefix, each with its ``lr_scale`` factor,
    and the rest at factor 1 (the schedule's lr times the group's factor is its lr).

    Raises:
        ConfigError: a prefix that names no parameter, or a parameter two prefixes name.
    """
    named = dict(model.named_parameters())
    groups, taken = [], set()
    for prefix, factor in lr_scale.items():
        names = [n for n in named if n == prefix or n.startswith(prefix + ".")]
        if not names:
            modules = sorted({n.split(".")[0] for n in named})
            raise ConfigError(f"--lr-scale {prefix}: no parameter of the model is named so; top-level modules: {', '.join(modules)}")
        if taken & set(names):
            raise ConfigError(f"--lr-scale {prefix}: its parameters are already scaled by another prefix")
        taken |= set(names)
        groups.append({"params": [named[n] for n in names], "lr_scale": float(factor)})
    rest = [p for n, p in named.items() if n not in taken]
    return [{"params": rest, "lr_scale": 1.0}, *groups]
