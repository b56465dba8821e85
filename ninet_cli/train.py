"""``ninet train``: train a variant (synthetic scenes by default), or resume a run."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Annotated, Optional

import typer

from ninet.config import DEFAULT_WIDTH
from ninet.errors import ConfigError, DataError
from ninet.registry import DEFAULT_VARIANT
from ninet.train.config import DEFAULT_STEPS, PRESETS, SELECT_METRICS, TrainConfig
from ninet_cli._progress import TrainingProgress
from ninet_cli._util import Device, Precision, console, err_console, parse_assignments, parse_size, plural

#: exit code of a run stopped by consecutive bad steps (distinct from 1, a crash, and 2, bad input)
DIVERGED_EXIT = 3

_SCENEFLOW = PRESETS["sceneflow"]
_METRIC_NAMES = {"bad1": "bad-1", "bad2": "bad-2", "bad3": "bad-3", "d1": "D1", "epe": "EPE"}
_CROP = f"{TrainConfig.crop[0]}x{TrainConfig.crop[1]}"
#: ``--augment``, ``--freeze-bn``, ``--ema``, ``--teacher-forcing``, ``--teacher-noise``, ``--lr-scale``, ``--warmup``, ``--val-count``, ``--keep-checkpoints`` and ``--reinit``, declared once for ``ninet train`` and ``ninet adapt``
AugmentOption = Annotated[Optional[list[str]], typer.Option("--augment", help=(
    "An augmentation KEY=VALUE (a field of ninet.data.augment.Augment: greyscale=0.1, blur=0.3, noise=3,"
    " jpeg=0.3, vertical_shift=1, scale=0.8:1.2, …; ranges as min:max); repeat for several."
))]  # fmt: skip
WarmupOption = Annotated[int, typer.Option(help=(
    "Steps of linear lr warm-up from the run's start (0: none)."
), min=0)]  # fmt: skip
KeepOption = Annotated[int, typer.Option("--keep-checkpoints", help=(
    "Checkpoints kept under checkpoints/, the newest (2: one to fall back to); more keep the history for ninet average."
), min=1)]  # fmt: skip
ValCountOption = Annotated[int, typer.Option(help=(
    "Pairs of each --val set scored at each validation, evenly spaced through it (a set with fewer is scored whole)."
), min=1)]  # fmt: skip
FreezeBnOption = Annotated[bool, typer.Option(help=(
    "Keep BatchNorm statistics fixed (the running mean and variance the checkpoint brought; batch-2 crops otherwise"
    " move them every step)."
))]  # fmt: skip
EmaOption = Annotated[float, typer.Option(help=(
    "Decay β in [0, 1) of a moving average of the weights; validation, best.safetensors and the checkpoints hold"
    " the average (0: off). β is ramped up from 0.1 and reached after about 9/(1 − β) steps (0.99: 891), from"
    " where the average spans about the last 1/(1 − β) steps."
))]  # fmt: skip
TeacherForcingOption = Annotated[float, typer.Option(help=(
    "Share of each batch whose disparity enters one residual scale (1/4, 1/2 or full) at the target plus noise, so the"
    " refinement learns to keep and sharpen a near-correct input (0: off; e.g. 0.5)."
), min=0.0, max=1.0)]  # fmt: skip
TeacherNoiseOption = Annotated[float, typer.Option(help=(
    "The largest σ of the teacher-forcing noise, in pixels of the forced scale (an i.i.d. and a smooth part)."
), min=0.0)]  # fmt: skip
LrScaleOption = Annotated[Optional[list[str]], typer.Option("--lr-scale", help=(
    "An lr factor PREFIX=FACTOR for the parameters whose names start with PREFIX (e.g. window_match=20: a module"
    " new to the --init/--from checkpoint learns faster than the rest); repeat for several."
))]  # fmt: skip
ReinitOption = Annotated[Optional[list[str]], typer.Option("--reinit", help=(
    "A part of the model to start afresh after --init/--from loads (e.g. confidence: every scale's confidence head);"
    " repeat for several."
))]  # fmt: skip


def given_options(ctx: typer.Context) -> dict[str, str]:
    """The options typed on the command line: parameter name → its option (``"batch_size"`` → ``"--batch-size"``)."""
    given = {}
    for param in ctx.command.params:
        source = ctx.get_parameter_source(param.name)
        if source is not None and source.name in ("COMMANDLINE", "ENVIRONMENT"):
            given[param.name] = param.opts[0]
    return given


def parse_crop(text: str, option: str = "--crop") -> tuple[int, int]:
    """``"256x512"`` → (256, 512); a bad size → one ConfigError line naming ``option``."""
    try:
        return parse_size(text)
    except DataError as exc:
        raise ConfigError(f"{option}: {exc}") from None


def run_training(job: TrainConfig | Path, steps: int | None = None) -> int:
    """Start (a config) or resume (a run folder) a run with its progress shown; the exit code of how it ended."""
    from ninet.train import run

    # one display per job: under torchrun only rank 0 shows (RANK is set before the process group exists)
    events = TrainingProgress() if int(os.environ.get("RANK", "0")) == 0 else None
    try:
        result = run(job, steps, events=events, handle_signals=True)
    finally:
        if events is not None:
            events.close()
    if events is None:  # another rank: rank 0 reports
        return DIVERGED_EXIT if result.status == "diverged" else 0
    if result.status == "diverged":
        err_console.print(f"[bold red]error:[/] {result.message}")
        return DIVERGED_EXIT
    if result.status == "interrupted":
        console.print(result.message)
        return 0
    best = ""
    if result.best_score is not None:
        select = result.info.get("select", "bad2")
        unit = "px" if select == "epe" else "%"
        epe = f" (EPE {result.best_epe:.3f} px)" if select != "epe" and result.best_epe is not None else ""
        best = f", best val {_METRIC_NAMES.get(select, select)} {result.best_score:.3f} {unit}{epe}"
    console.print(f"done: {plural(result.step, 'step')}{best}, {result.skipped_steps} skipped; checkpoints in {result.run_dir}")
    return 0


def train_command(
    ctx: typer.Context,
    variant: Annotated[str, typer.Option(help="Variant name (ninet variants).")] = DEFAULT_VARIANT,
    data: Annotated[str, typer.Option(help="Dataset spec(s), comma-joined; default synthetic scenes.")] = "synth",
    val: Annotated[Optional[list[str]], typer.Option(
        help="Validation dataset spec; repeat for several, each logged apart (default: held-out synthetic scenes).",
    )] = None,  # fmt: skip
    select: Annotated[str, typer.Option(
        help=f"The validation metric whose mean over the --val sets picks best.safetensors: {', '.join(SELECT_METRICS)}.",
    )] = TrainConfig.select,  # fmt: skip
    epochs: Annotated[Optional[float], typer.Option(help="Run length in epochs, instead of the --steps default.")] = None,
    steps: Annotated[int, typer.Option(
        help=f"Run length: the total number of optimiser steps (wins over --epochs). The default, {DEFAULT_STEPS},"
             " is about an hour on a 2-core CPU at the default width, crop and batch; --epochs or --preset replace it.",
    )] = DEFAULT_STEPS,  # fmt: skip
    batch_size: Annotated[int, typer.Option(help=f"Batch size per process (--preset sceneflow: {_SCENEFLOW['batch_size']}).")] = TrainConfig.batch_size,
    crop: Annotated[str, typer.Option(help="Random crop HxW, multiples of 64 (--preset sceneflow: {}x{}).".format(*_SCENEFLOW["crop"]))] = _CROP,
    lr: Annotated[float, typer.Option(help="Base learning rate (a finite number > 0).")] = TrainConfig.lr,
    width: Annotated[str, typer.Option(help="lite | full | a multiplier.")] = DEFAULT_WIDTH,
    precision: Precision = "auto",
    device: Device = "auto",
    workers: Annotated[int, typer.Option(help="Data-loader worker processes.")] = 0,
    seed: Annotated[int, typer.Option(help="Seed of weights, data order and augmentation.")] = 0,
    preset: Annotated[Optional[str], typer.Option(
        help=f"'sceneflow': the paper's schedule (§4.3): {_SCENEFLOW['epochs']:g} epochs, the first 40 the normal branch alone.",
    )] = None,  # fmt: skip
    freeze_bn: FreezeBnOption = False,
    ema: EmaOption = 0.0,
    teacher_forcing: TeacherForcingOption = 0.0,
    teacher_noise: TeacherNoiseOption = TrainConfig.teacher_noise,
    lr_scale: LrScaleOption = None,
    warmup: WarmupOption = 0,
    checkpoint_every: Annotated[int, typer.Option(help="Steps between checkpoints.")] = 100,
    keep_checkpoints: KeepOption = TrainConfig.keep_checkpoints,
    log_every: Annotated[int, typer.Option(help="Steps between metrics.jsonl rows (and progress lines when piped).", min=1)] = 10,
    val_count: ValCountOption = TrainConfig.val_count,
    val_every: Annotated[int, typer.Option(help="Steps between validations (0: epoch ends only).")] = 0,
    out: Annotated[str, typer.Option(help="Folder of runs.")] = "runs",
    name: Annotated[Optional[str], typer.Option(help="Run name (default VARIANT-TIME).")] = None,
    resume: Annotated[Optional[Path], typer.Option(
        help="Continue this run folder from its last checkpoint, with its own config (only --steps may be given).",
    )] = None,  # fmt: skip
    init: Annotated[Optional[Path], typer.Option(help="Start from these weights; without --variant/--width the model is the one the checkpoint describes.")] = None,
    milestones: Annotated[Optional[str], typer.Option(help="lr milestones as fractions of the run, e.g. 0.5,0.75,0.9.")] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set", help=(
        "A model option KEY=VALUE (a field of the variant's config, e.g. propagation_clamp=true); repeat for"
        " several. With --init, options that reshape weights fail to load, except local_cost_radius=R,"
        " window_match=true and coarse_window_match=true from a checkpoint without them (new inputs and modules start at zero)."
    ))] = None,  # fmt: skip
    max_bad_steps: Annotated[int, typer.Option(help="Stop (exit 3) after this many consecutive non-finite steps.", min=1)] = 10,
    loss: Annotated[Optional[list[str]], typer.Option("--loss", help=(
        "A loss weight KEY=VALUE (a field of LossWeights: disparity, normal, confidence, photometric,"
        " smoothness, …; e.g. photometric=1 smoothness=0.1 for sparse proxy ground truth); repeat for several."
    ))] = None,  # fmt: skip
    augment: AugmentOption = None,
    reinit: ReinitOption = None,
) -> int:
    """Train a variant; writes runs/NAME/ (config, metrics.jsonl, checkpoints, curves and prediction PNGs).

    Exit codes: 0 done or interrupted (SIGTERM/SIGINT: a checkpoint at the next step), 1 a lost
    distributed peer, 2 bad input, 3 diverged. Under torchrun with --name, a restarted job resumes
    its run from the newest intact checkpoint.
    """
    given = given_options(ctx)
    if resume is not None:
        return resume_run(resume, given, steps)
    from ninet.registry import get_config

    model = get_config(variant, width=width)  # unknown variant → the known names
    explicit = lambda key, value: value if key in given else None  # noqa: E731  (else the preset's, or the config's)
    crop_hw = parse_crop(crop) if "crop" in given else None
    if init is not None:
        from ninet.checkpoint import read_config

        checkpoint_model = read_config(init)  # a missing or foreign file → one line naming it, before anything is created
        if "variant" not in given and "width" not in given:
            model = checkpoint_model  # the architecture the weights were trained as (its config, old defaults included)
    if set_:
        model = model.replace(**parse_assignments(set_))
    length = steps if "steps" in given or not ("epochs" in given or preset) else None
    config = TrainConfig.with_preset(
        preset, model=model, data=data, val=tuple(val or ()), select=select, epochs=epochs, steps=length, batch_size=explicit("batch_size", batch_size),
        crop=crop_hw, lr=explicit("lr", lr), precision=precision, device=device, workers=workers, seed=seed,
        freeze_bn=freeze_bn, ema=ema, teacher_forcing=teacher_forcing, teacher_noise=teacher_noise, lr_scale=parse_lr_scale(lr_scale), warmup=warmup, checkpoint_every=checkpoint_every, keep_checkpoints=keep_checkpoints, log_every=log_every, val_every=val_every, val_count=val_count, out=out,
        name=name, init_checkpoint=str(init) if init is not None else None, milestones=parse_milestones(milestones),
        max_bad_steps=max_bad_steps, loss=parse_loss_weights(loss) if loss else None,
        augment=parse_assignments(augment, "--augment") if augment else None, reinit=tuple(reinit or ()),
    )  # fmt: skip
    warn_about_roles(config)
    return run_training(config)


def parse_lr_scale(items: list[str] | None) -> dict[str, float]:
    """``["window_match=20"]`` → {"window_match": 20.0}; a non-numeric factor → ConfigError."""
    values = parse_assignments(items or [], "--lr-scale")
    for key, value in values.items():
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"--lr-scale {key}={value}: the factor must be a number")
    return {key: float(value) for key, value in values.items()}


def resume_run(resume: Path, given: dict[str, str], steps: int) -> int:
    """``--resume RUN`` (of ``train`` or ``adapt``): the run's own config; only ``--steps`` may be given with it."""
    conflicts = [option for key, option in given.items() if key not in ("resume", "steps")]
    if conflicts:
        raise ConfigError(f"--resume {resume}: a resumed run keeps the config it started with; drop"
                          f" {', '.join(conflicts)} (only --steps, the run's new total length, may be given)")  # fmt: skip
    return run_training(resume, steps if "steps" in given else None)


def parse_loss_weights(items: list[str]) -> dict[str, float]:
    """``["photometric=1", "smoothness=0.1"]`` → LossWeights overrides; an unknown or non-numeric one → ConfigError."""
    from dataclasses import fields

    from ninet.train.losses import LossWeights

    numeric = {f.name for f in fields(LossWeights) if f.type in ("float", float)}
    values = parse_assignments(items, "--loss")
    for key, value in values.items():
        if key not in numeric:
            raise ConfigError(f"--loss {key}: not a loss weight; known: {', '.join(sorted(numeric))}")
        if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
            raise ConfigError(f"--loss {key}={value}: needs a number ≥ 0")
    return {key: float(value) for key, value in values.items()}


def warn_about_roles(config: TrainConfig) -> None:
    """A warning line for each test folder of the fixtures that a run would train or select on."""
    from ninet.data.roles import test_folders

    mixed = (config.mix,) if config.mix else ()
    for option, specs in (("--data", (config.data,)), ("--mix", mixed), ("--val", config.val)):
        for spec in specs:
            for folder in test_folders(spec):
                err_console.print(f"[yellow]warning:[/] {option} {spec}: '{folder}' is a test folder of the fixtures"
                                  " (report only): numbers on it after this run are no longer held out")  # fmt: skip


def parse_milestones(text: str | None) -> tuple[float, ...] | None:
    """``"0.5,0.75,0.9"`` → (0.5, 0.75, 0.9): increasing fractions in (0, 1), one per lr factor."""
    if text is None:
        return None
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        raise ConfigError(f"--milestones '{text}' is not comma-separated fractions (e.g. 0.5,0.75,0.9)") from None
    if len(values) != 3 or not 0 < values[0] < values[1] < values[2] < 1:
        raise ConfigError(f"--milestones '{text}': need 3 increasing fractions in (0, 1), one per lr factor 0.4, 0.1, 0.04")
    return values
