"""Training and fine-tuning: the paper's losses and schedule, resumable runs, torchrun multi-GPU.

:func:`run` is the one entry: a :class:`TrainConfig` starts a run, a run folder resumes it.

The names below load on first use (PEP 562): ``from ninet.train.config import TrainConfig`` (the
CLI's option defaults) does not import torch.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

_LAZY = {
    "TrainConfig": "ninet.train.config",
    "run": "ninet.train.job",
    "Trainer": "ninet.train.trainer",
    "TrainResult": "ninet.train.trainer",
}

if TYPE_CHECKING:
    from ninet.train.config import TrainConfig
    from ninet.train.job import run
    from ninet.train.trainer import Trainer, TrainResult


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ninet.train' has no attribute '{name}'")
    value = getattr(import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = ["TrainConfig", "TrainResult", "Trainer", "run"]
