"""``ninet adapt``: fine-tune a checkpoint on real pairs without dense ground truth (issue 17).

The real pairs' supervision is their SGBM proxies (``ninet proxies``: sparse, left-right checked) plus the
photometric reconstruction and edge-aware smoothness terms, which reach the pixels the proxies leave out;
``--mix SPEC@FRACTION`` mixes supervised pairs (synthetic scenes) into every epoch so that what the model
learnt there is not forgotten. Everything else is ``ninet train``'s: the run folder, resume, the NaN guard,
validation on the ``--val`` sets and best-checkpoint selection.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ninet.errors import ConfigError
from ninet.train.config import SELECT_METRICS, TrainConfig
from ninet_cli._util import Device, Precision, parse_assignments
from ninet_cli.train import (
    AugmentOption,
    EmaOption,
    FreezeBnOption,
    KeepOption,
    LrScaleOption,
    ReinitOption,
    TeacherForcingOption,
    TeacherNoiseOption,
    ValCountOption,
    WarmupOption,
    given_options,
    parse_crop,
    parse_loss_weights,
    parse_lr_scale,
    parse_milestones,
    resume_run,
    run_training,
    warn_about_roles,
)

#: the self-supervised weights ``ninet adapt`` starts from (``--loss`` replaces them one by one)
ADAPT_LOSS = {"photometric": 1.0, "smoothness": 0.1}


def parse_mix(text: str) -> tuple[str, float]:
    """``"synth:500@320x640@0.3"`` → ``("synth:500@320x640", 0.3)``: a spec and, after its last ``@``, the share.

    Raises:
        ConfigError: no ``@FRACTION`` at the end, or a fraction outside (0, 1).
    """
    spec, sep, tail = text.rpartition("@")
    try:
        fraction = float(tail) if sep and spec else None
    except ValueError:
        fraction = None
    if fraction is None:
        raise ConfigError(f"--mix '{text}': expected SPEC@FRACTION, e.g. synth@0.3")
    if not 0 < fraction < 1:
        raise ConfigError(f"--mix '{text}': the fraction must lie strictly between 0 and 1, got {tail}")
    return spec, fraction


def adapt_command(
    ctx: typer.Context,
    from_: Annotated[Optional[Path], typer.Option("--from", help="The checkpoint to adapt (its config is the model's).")] = None,
    data: Annotated[str, typer.Option(help="The real pairs: proxy:DIR (ninet proxies), or any dataset spec.")] = "",
    mix: Annotated[Optional[str], typer.Option(help="Supervised pairs mixed in, SPEC@FRACTION (e.g. synth@0.3).")] = None,
    val: Annotated[Optional[list[str]], typer.Option(help="Validation dataset spec; repeat for several.")] = None,
    select: Annotated[str, typer.Option(help=f"Metric picking best.safetensors: {', '.join(SELECT_METRICS)}.")] = "bad2",
    steps: Annotated[int, typer.Option(help="Optimiser steps.", min=1)] = 300,
    batch_size: Annotated[int, typer.Option(help="Batch size.")] = 2,
    crop: Annotated[str, typer.Option(help="Random crop HxW, multiples of 64.")] = "256x448",
    lr: Annotated[float, typer.Option(help="Base learning rate.")] = 2e-4,
    milestones: Annotated[str, typer.Option(help="lr milestones as fractions of the run (factors 0.4, 0.1, 0.04).")] = "0.5,0.75,0.9",
    loss: Annotated[Optional[list[str]], typer.Option("--loss", help=(
        "A loss weight KEY=VALUE; adapt's defaults are photometric=1 smoothness=0.1 (0 switches one off)."
    ))] = None,  # fmt: skip
    augment: AugmentOption = None,
    reinit: ReinitOption = None,
    freeze_bn: FreezeBnOption = False,
    ema: EmaOption = 0.0,
    teacher_forcing: TeacherForcingOption = 0.0,
    teacher_noise: TeacherNoiseOption = TrainConfig.teacher_noise,
    lr_scale: LrScaleOption = None,
    warmup: WarmupOption = 0,
    set_: Annotated[Optional[list[str]], typer.Option("--set", help=(
        "A model option KEY=VALUE changed from the checkpoint's config (e.g. correlation_norm=domain); options that"
        " reshape weights fail to load, except local_cost_radius=R, window_match=true and coarse_window_match=true from a checkpoint without them (new inputs and modules start at zero)."
    ))] = None,  # fmt: skip
    precision: Precision = "auto",
    device: Device = "auto",
    seed: Annotated[int, typer.Option(help="Seed of data order and augmentation.")] = 0,
    checkpoint_every: Annotated[int, typer.Option(help="Steps between checkpoints.")] = 100,
    keep_checkpoints: KeepOption = TrainConfig.keep_checkpoints,
    log_every: Annotated[int, typer.Option(help="Steps between metrics.jsonl rows.", min=1)] = 10,
    val_count: ValCountOption = TrainConfig.val_count,
    val_every: Annotated[int, typer.Option(help="Steps between validations (0: epoch ends only).")] = 50,
    out: Annotated[str, typer.Option(help="Folder of runs.")] = "runs",
    name: Annotated[Optional[str], typer.Option(help="Run name (default VARIANT-TIME).")] = None,
    resume: Annotated[Optional[Path], typer.Option(help="Continue this adapt run from its last checkpoint (only --steps may be given).")] = None,
) -> int:
    """Adapt a checkpoint to real pairs: proxies + photometric + smoothness, with supervised pairs mixed in.

    Writes a run folder as ``ninet train`` does (config, metrics.jsonl, checkpoints, best.safetensors).
    """
    given = given_options(ctx)
    if resume is not None:
        return resume_run(resume, given, steps)
    if from_ is None or not data:
        raise ConfigError("ninet adapt needs --from CKPT and --data SPEC (e.g. --data proxy:DIR from ninet proxies)")
    from ninet.checkpoint import read_config

    model = read_config(from_)  # a missing or foreign file → one line naming it, before anything is created
    if set_:
        model = model.replace(**parse_assignments(set_))
    mix_spec, fraction = parse_mix(mix) if mix is not None else (None, 0.0)
    config = TrainConfig(
        model=model, data=data, mix=mix_spec, mix_fraction=fraction, val=tuple(val or ()), select=select, steps=steps,
        batch_size=batch_size, crop=parse_crop(crop), lr=lr, milestones=parse_milestones(milestones), precision=precision, device=device, seed=seed,
        checkpoint_every=checkpoint_every, keep_checkpoints=keep_checkpoints, log_every=log_every, val_every=val_every, val_count=val_count, out=out, name=name,
        init_checkpoint=str(from_), loss={**ADAPT_LOSS, **parse_loss_weights(loss or [])},
        augment=parse_assignments(augment or [], "--augment"), reinit=tuple(reinit or ()), freeze_bn=freeze_bn,
        ema=ema, teacher_forcing=teacher_forcing, teacher_noise=teacher_noise, lr_scale=parse_lr_scale(lr_scale), warmup=warmup,
    )  # fmt: skip
    warn_about_roles(config)
    return run_training(config)
