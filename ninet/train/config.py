"""The resolved configuration of one training run, saved as ``runs/<name>/config.json``.

The network is carried whole: ``TrainConfig.model`` is the :class:`~ninet.config.NINetConfig` to
build (variant, width, max disparity and every option, resolved once, e.g. by
:func:`ninet.registry.get_config`), and everything else says how to train it.
"""

from __future__ import annotations

import dataclasses
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ninet.config import LEGACY_DEFAULTS, NINetConfig
from ninet.errors import ConfigError, NinetError
from ninet.registry import DEFAULT_VARIANT, get_config

PRECISIONS = ("auto", "fp32", "bf16", "fp16")
#: validation metrics that may pick ``best.safetensors`` (the mean over the val sets; lower is better)
SELECT_METRICS = ("bad2", "epe", "bad1", "bad3", "d1")
DEVICES = ("auto", "cpu", "cuda")

#: the length of a ``ninet train`` run that names neither ``--steps``, ``--epochs`` nor a preset:
#: about an hour on a 2-core CPU at the defaults (lite arl-ndp, batch 4, crop 256×512, synthetic
#: scenes), measured in emulated bf16 (before auto picked fp32 on CPUs without native bf16) on the 2-core development machine
#: (AVX-512, no AMX), approximate because the machine was shared (load average ≈ 10): one step
#: took 40–44 s of CPU time over its 2 threads, i.e. ≈ 22 s of wall time uncontended, so 150 steps
#: ≈ 55 min (under that load the wall time was 100–200 s a step). One epoch of the default
#: 10 000 synthetic scenes is 2500 steps: many hours here.
DEFAULT_STEPS = 150

#: the paper's SceneFlow schedule (§11): 40 epochs normal branch alone, then 150 joint epochs with
#: lr 1e-3 → 4e-4 (20) → 1e-4 (40) → 4e-5 (100); Adam (0.9, 0.999), batch 8, crop 320×640 (and max
#: disparity 192: every variant's own, in its record)
PRESETS: dict[str, dict[str, Any]] = {
    "sceneflow": {
        "epochs": 190.0,
        "normal_fraction": 40 / 190,
        "batch_size": 8,
        "crop": (320, 640),
        "lr": 1e-3,
    },
}


@dataclass
class TrainConfig:
    """Everything that defines a run. Lengths are in optimiser steps unless named epochs."""

    #: the network, whole (e.g. ``get_config("r", width=0.125, max_disp=64)``); its max_disp also
    #: bounds the ground truth the losses and validation use
    model: NINetConfig = field(default_factory=lambda: get_config(DEFAULT_VARIANT))
    #: dataset spec(s) to train on; the default is synthetic scenes generated on the fly
    data: str = "synth"
    #: a dataset spec mixed into ``data`` (``ninet adapt --mix SPEC@FRACTION``): ``mix_fraction`` of each
    #: epoch's samples come from it (:class:`ninet.data.mix.MixedDataset`); None: ``data`` alone
    mix: str | None = None
    mix_fraction: float = 0.0
    #: dataset specs to validate on, each scored apart; empty: a fixed held-out synthetic set (or the
    #: data's val split). At most ``val_count`` pairs of each, evenly spaced through it
    val: tuple[str, ...] = ()
    val_count: int = 8
    #: the validation metric whose mean over the val sets picks best.safetensors (lower is better)
    select: str = "bad2"
    #: run length: ``steps`` wins over ``epochs``; neither → 1 epoch (the CLI's default is DEFAULT_STEPS)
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
    #: steps of linear lr warm-up from the run's start (:class:`ninet.train.schedule.Schedule`); 0: none
    warmup: int = 0
    precision: str = "auto"
    device: str = "auto"
    workers: int = 0
    seed: int = 0
    #: keep BatchNorm layers in eval mode (small-batch fine-tuning, and exact multi-process equality)
    freeze_bn: bool = False
    #: decay β of a moving average of the weights (:mod:`ninet.train.ema`); validation, best.safetensors and
    #: the checkpoints' weights are the average, the training state keeps the weights being trained; 0: off
    ema: float = 0.0
    #: share of each batch whose disparity enters one residual scale at the target plus noise
    #: (:mod:`ninet.train.teacher_forcing`); 0: off
    teacher_forcing: float = 0.0
    #: the largest σ of that noise, pixels of the forced scale
    teacher_noise: float = 1.5
    #: lr factors by parameter-name prefix (``--lr-scale window_match=20``): a module new to the
    #: checkpoint learns at its own pace (:func:`ninet.train.schedule.parameter_groups`)
    lr_scale: dict[str, float] = field(default_factory=dict)
    log_every: int = 10
    #: validate every this many steps (besides each epoch end and the last step); 0: epoch ends only
    val_every: int = 0
    checkpoint_every: int = 100
    #: checkpoints kept under checkpoints/ (the newest ones; 2 keeps one to fall back to); more keep a
    #: run's history for ``ninet average``
    keep_checkpoints: int = 2
    #: stop after this many consecutive steps with a NaN/inf loss or gradient
    max_bad_steps: int = 10
    #: LossWeights overrides (e.g. {"normal": 10.0}); a run read back from its config.json holds every weight
    loss: dict[str, float] = field(default_factory=dict)
    #: :class:`ninet.data.augment.Augment` overrides (``--augment KEY=VALUE``, e.g. {"jpeg": 0.3})
    augment: dict[str, Any] = field(default_factory=dict)
    preset: str | None = None
    out: str = "runs"
    name: str | None = None
    #: set by fine-tuning stages: initial weights
    init_checkpoint: str | None = None
    #: model parts re-initialised after ``init_checkpoint`` loads (``--reinit confidence``; :mod:`ninet.train.reinit`)
    reinit: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.model, NINetConfig):
            raise ConfigError(f"TrainConfig.model must be a NINetConfig, got {type(self.model).__name__}")
        self.crop = tuple(self.crop)
        self.val = (self.val,) if isinstance(self.val, str) else tuple(self.val or ())
        self.reinit = (self.reinit,) if isinstance(self.reinit, str) else tuple(self.reinit or ())
        self.milestones, self.lr_factors, self.betas = tuple(self.milestones), tuple(self.lr_factors), tuple(self.betas)
        problem = self.problem()
        if problem is not None:
            raise ConfigError(problem)

    def problem(self) -> str | None:
        """The first invalid value, as one line naming its option, or None (checked before a run creates anything)."""
        if self.precision not in PRECISIONS:
            return f"--precision must be one of {', '.join(PRECISIONS)}, got '{self.precision}'"
        if self.device not in DEVICES and not str(self.device).startswith("cuda:"):
            return f"--device must be one of {', '.join(DEVICES)} (or cuda:N), got '{self.device}'"
        if len(self.crop) != 2 or not all(_is_int(c) for c in self.crop) or min(self.crop) < 64 or any(c % 64 for c in self.crop):
            return f"--crop must be HxW with both sides multiples of 64 (the network's stride), got {self.crop}"
        counts = {"--batch-size": (self.batch_size, 1), "--steps": (self.steps, 1), "--log-every": (self.log_every, 1),
                  "--checkpoint-every": (self.checkpoint_every, 1), "--keep-checkpoints": (self.keep_checkpoints, 1),
                  "--max-bad-steps": (self.max_bad_steps, 1),
                  "--val-every": (self.val_every, 0), "--workers": (self.workers, 0), "--seed": (self.seed, 0),
                  "--val-count": (self.val_count, 1), "--warmup": (self.warmup, 0)}  # fmt: skip
        for option, (value, least) in counts.items():
            if value is not None and (not _is_int(value) or value < least):
                return f"{option} must be a whole number ≥ {least}, got {value}"
        if not all(isinstance(v, str) and v.strip() for v in self.val):
            return f"--val takes dataset specs, got {list(self.val)}"
        if self.mix is not None and not (isinstance(self.mix, str) and self.mix.strip()):
            return f"--mix takes a dataset spec, got {self.mix!r}"
        if self.mix is not None and not (isinstance(self.mix_fraction, (int, float)) and 0 < self.mix_fraction < 1):
            return f"--mix {self.mix}: the fraction must lie strictly between 0 and 1, got {self.mix_fraction}"
        if self.augment:
            from ninet.data.augment import Augment

            try:
                Augment.with_overrides(self.crop, self.augment)
            except ConfigError as exc:
                return str(exc)
        if self.select not in SELECT_METRICS:
            return f"--select must be one of {', '.join(SELECT_METRICS)}, got '{self.select}'"
        if not _positive(self.lr):
            return f"--lr must be a finite number > 0, got {self.lr}"
        if self.epochs is not None and not _positive(self.epochs):
            return f"--epochs must be a finite number > 0, got {self.epochs}"
        if not (math.isfinite(self.normal_fraction) and 0 <= self.normal_fraction < 1):
            return f"normal_fraction must be in [0, 1), got {self.normal_fraction}"
        if len(self.milestones) != len(self.lr_factors):
            return f"--milestones: {len(self.milestones)} given for {len(self.lr_factors)} lr factors"
        m = self.milestones
        if not all(math.isfinite(v) and 0 < v < 1 for v in m) or any(a >= b for a, b in zip(m, m[1:])):
            return f"--milestones must be increasing fractions in (0, 1), got {','.join(map(str, m))}"
        if not all(_positive(f) for f in self.lr_factors):
            return f"lr_factors must be finite numbers > 0, got {self.lr_factors}"
        if not (isinstance(self.ema, (int, float)) and not isinstance(self.ema, bool) and 0 <= self.ema < 1):
            return f"--ema must be a number in [0, 1) (the average's decay; 0: off), got {self.ema}"
        if not (isinstance(self.teacher_forcing, (int, float)) and 0 <= self.teacher_forcing <= 1):
            return f"--teacher-forcing must be a share in [0, 1] (0: off), got {self.teacher_forcing}"
        if not (isinstance(self.teacher_noise, (int, float)) and math.isfinite(self.teacher_noise) and self.teacher_noise >= 0):
            return f"--teacher-noise must be a finite number of pixels ≥ 0, got {self.teacher_noise}"
        for prefix, factor in self.lr_scale.items():
            if not (isinstance(prefix, str) and prefix) or isinstance(factor, bool) or not _positive(factor):
                return f"--lr-scale {prefix}={factor}: needs a parameter-name prefix and a finite factor > 0"
        if len(self.betas) != 2 or not all(math.isfinite(b) and 0 <= b < 1 for b in self.betas):
            return f"betas must be two numbers in [0, 1), got {self.betas}"
        return None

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
        """JSON-ready values; ``model`` is the network config's own dict."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "TrainConfig":
        """The inverse of :meth:`to_dict` (a model config of an earlier ninet gets its legacy defaults;
        a run from before ``select`` keeps choosing its best checkpoint by EPE, as it started)."""
        return cls(**{"select": "epe", **values, "model": NINetConfig.from_stored(values["model"])})

    def loss_weights(self):
        """The :class:`~ninet.train.losses.LossWeights` this run trains with: the defaults, the model's
        ``max_disp``, and the ``loss`` overrides."""
        from ninet.train.losses import LossWeights

        return LossWeights(**{"max_disp": float(self.model.max_disp), **self.loss})

    def save(self, path: Path, **extra: Any) -> None:
        """Write ``{"train": to_dict(), "loss_weights": every weight, **extra}`` as JSON.

        ``loss_weights`` holds the complete :meth:`loss_weights`, so a resumed run keeps training with the
        weights it started with even where a later ninet changes a default (:meth:`load` reads them back).
        """
        from ninet.io.files import write_bytes

        weights = dataclasses.asdict(self.loss_weights())
        body = {"train": self.to_dict(), "loss_weights": weights, **extra}
        write_bytes(path, json.dumps(body, indent=2, default=str).encode())

    @classmethod
    def load(cls, path: Path) -> "TrainConfig":
        """Read a run's config.json, also in the layout written before ``model`` was carried whole.

        Raises:
            ConfigError: naming ``path``: not a run config, or a model config that is not valid here.
        """
        try:
            saved = json.loads(path.read_text())
            values = _upgraded(saved["train"], saved.get("model"))
            if "loss_weights" in saved:  # every weight as the run started (before: the overrides only)
                values["loss"] = _known_loss_weights(saved["loss_weights"])
            return cls.from_dict(values)
        except NinetError as exc:
            raise ConfigError(f"{path}: {exc}") from None
        except (OSError, json.JSONDecodeError, KeyError, TypeError, AttributeError) as exc:
            raise ConfigError(f"{path}: not a ninet run config ({exc})") from None


def _known_loss_weights(weights: dict[str, Any]) -> dict[str, Any]:
    """A saved ``loss_weights`` object as overrides: the fields this ninet's LossWeights has (one a later
    version dropped is left out), ``scales`` back to a tuple."""
    from ninet.train.losses import LossWeights

    known = {f.name for f in dataclasses.fields(LossWeights)}
    out = {k: v for k, v in weights.items() if k in known}
    if "scales" in out:
        out["scales"] = tuple(out["scales"])
    return out


def _is_int(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _positive(value: Any) -> bool:
    """A finite number > 0 (NaN and inf are not)."""
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value) and value > 0


#: the fields that held the network before ``model`` did (run folders written by ninet 0.1.0)
_OLD_MODEL_FIELDS = ("variant", "width", "model_overrides", "max_disp")


def _upgraded(train: dict[str, Any], model: dict[str, Any] | None) -> dict[str, Any]:
    """``train`` with the old layout's variant, width, model_overrides and max_disp replaced by ``model``:
    the resolved network config the old layout saved beside it, or else rebuilt from those fields."""
    if "variant" not in train:
        return train
    old = {key: train[key] for key in _OLD_MODEL_FIELDS if key in train}
    rest = {key: value for key, value in train.items() if key not in _OLD_MODEL_FIELDS}
    if model is None:
        overrides = {key: old[key] for key in ("width", "max_disp") if key in old}
        explicit = {**old.get("model_overrides", {}), **overrides}
        model = get_config(old["variant"], **explicit).to_dict()
        model = {k: v for k, v in model.items() if k not in LEGACY_DEFAULTS or k in explicit}  # as trained then
    return {**rest, "model": model}
