"""The resolved configuration of one training run, saved as ``runs/<name>/config.json``."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ninet.errors import ConfigError

PRECISIONS = ("auto", "fp32", "bf16", "fp16")
DEVICES = ("auto", "cpu", "cuda")

#: the paper's SceneFlow schedule (§11): 40 epochs normal branch alone, then 150 joint epochs with
#: lr 1e-3 → 4e-4 (20) → 1e-4 (40) → 4e-5 (100); Adam (0.9, 0.999), batch 8, crop 320×640
PRESETS: dict[str, dict[str, Any]] = {
    "sceneflow": {
        "epochs": 190.0,
        "normal_fraction": 40 / 190,
        "batch_size": 8,
        "crop": (320, 640),
        "lr": 1e-3,
        "max_disp": 192,
    },
}


@dataclass
class TrainConfig:
    """Everything that defines a run. Lengths are in optimiser steps unless named epochs."""

    variant: str = "arl-ndp"
    width: str | float = "lite"
    #: further create_model overrides (e.g. {"propagation_iterations": 2})
    model_overrides: dict[str, Any] = field(default_factory=dict)
    max_disp: int = 192
    #: dataset spec(s) to train on; the default is synthetic scenes generated on the fly
    data: str = "synth"
    #: dataset spec to validate on; None: a fixed held-out synthetic set (or the data's val split)
    val: str | None = None
    val_count: int = 8
    #: run length: ``steps`` wins over ``epochs``; neither → 1 epoch
    steps: int | None = None
    epochs: float | None = None
    batch_size: int = 4
    crop: tuple[int, int] = (256, 512)
    lr: float = 1e-3
    #: share of the run spent training the normal branch alone before joint training (preset: 40/190)
    normal_fraction: float = 0.0
    #: lr milestones as fractions of the joint phase, and the lr factor from each on (§11)
    milestones: tuple[float, ...] = (20 / 150, 40 / 150, 100 / 150)
    lr_factors: tuple[float, ...] = (0.4, 0.1, 0.04)
    betas: tuple[float, float] = (0.9, 0.999)
    precision: str = "auto"
    device: str = "auto"
    workers: int = 0
    seed: int = 0
    #: keep BatchNorm layers in eval mode (small-batch fine-tuning, and exact multi-process equality)
    freeze_bn: bool = False
    log_every: int = 10
    #: validate every this many steps (besides each epoch end and the last step); 0: epoch ends only
    val_every: int = 0
    checkpoint_every: int = 100
    #: stop after this many consecutive steps with a NaN/inf loss or gradient
    max_bad_steps: int = 10
    #: LossWeights overrides (e.g. {"normal": 10.0})
    loss: dict[str, float] = field(default_factory=dict)
    preset: str | None = None
    out: str = "runs"
    name: str | None = None
    #: set by fine-tuning stages: initial weights
    init_checkpoint: str | None = None

    def __post_init__(self) -> None:
        self.crop = tuple(self.crop)
        self.milestones, self.lr_factors, self.betas = tuple(self.milestones), tuple(self.lr_factors), tuple(self.betas)
        if self.precision not in PRECISIONS:
            raise ConfigError(f"--precision must be one of {', '.join(PRECISIONS)}, got '{self.precision}'")
        if self.device not in DEVICES and not str(self.device).startswith("cuda:"):
            raise ConfigError(f"--device must be one of {', '.join(DEVICES)} (or cuda:N), got '{self.device}'")
        if len(self.crop) != 2 or min(self.crop) < 64 or any(c % 64 for c in self.crop):
            raise ConfigError(f"--crop must be HxW with both sides multiples of 64 (the network's stride), got {self.crop}")
        if self.batch_size < 1 or self.lr <= 0:
            raise ConfigError("--batch-size must be ≥ 1 and --lr > 0")
        if self.steps is not None and self.steps < 1 or self.epochs is not None and self.epochs <= 0:
            raise ConfigError("--steps and --epochs must be positive")
        if not 0 <= self.normal_fraction < 1:
            raise ConfigError(f"normal_fraction must be in [0, 1), got {self.normal_fraction}")
        if len(self.milestones) != len(self.lr_factors):
            raise ConfigError("milestones and lr_factors must have the same length")

    @classmethod
    def with_preset(cls, preset: str | None, **values: Any) -> "TrainConfig":
        """A config from ``preset``'s values, overridden by the explicitly given ``values``."""
        base: dict[str, Any] = {}
        if preset is not None:
            if preset not in PRESETS:
                raise ConfigError(f"unknown preset '{preset}'; presets: {', '.join(PRESETS)}")
            base = dict(PRESETS[preset])
            if "steps" in values and values["steps"] is not None:
                base.pop("epochs")
        return cls(**{**base, **{k: v for k, v in values.items() if v is not None}, "preset": preset})

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def save(self, path: Path, **extra: Any) -> None:
        from ninet.io._files import write_bytes

        write_bytes(path, json.dumps({"train": self.to_dict(), **extra}, indent=2, default=str).encode())

    @classmethod
    def load(cls, path: Path) -> "TrainConfig":
        try:
            data = json.loads(path.read_text())["train"]
            return cls(**data)
        except (OSError, json.JSONDecodeError, KeyError, TypeError) as exc:
            raise ConfigError(f"{path}: not a ninet run config ({exc})") from None
