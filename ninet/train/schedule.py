"""The learning-rate and phase schedule: normal pre-training, then joint training with step milestones (§11)."""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass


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
