"""``ninet train``: train a variant (synthetic scenes by default), or resume a run."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Annotated, Any, Optional

import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from ninet.checkpoint import read_metadata
from ninet.config import DEFAULT_WIDTH
from ninet.errors import ConfigError
from ninet.registry import DEFAULT_VARIANT, get_config
from ninet.train.config import TrainConfig
from ninet.train.run_dir import CONFIG
from ninet.train import distributed as dist_utils
from ninet.train.trainer import Trainer
from ninet_cli._util import console, err_console
from ninet_cli._util import parse_size


#: exit code of a run stopped by consecutive bad steps (distinct from 1, a crash, and 2, bad input)
DIVERGED_EXIT = 3


class ProgressEvents:
    """Draws the run as a rich progress bar: loss, EPE, lr, samples/s, ETA; validation lines above it."""

    def __init__(self, progress: Progress):
        self.progress = progress
        self.task = None

    def started(self, info: dict[str, Any]) -> None:
        console.print(
            f"run {info['run_dir']}: {info['total_steps']} steps from {info['start_step']}"
            f" ({info['normal_steps']} normal pre-training), {info['train_pairs']} training pairs,"
            f" effective batch {info['effective_batch']} on {info['world_size']} process(es),"
            f" {info['device']} {info['precision']}"
        )
        self.task = self.progress.add_task("train", total=info["total_steps"], completed=info["start_step"], stats="")

    def stepped(self, row: dict[str, Any]) -> None:
        stats = f"loss {row['loss']:.3f}  EPE {row['epe']:.2f}  lr {row['lr']:.1e}  {row['samples_per_s']:.1f} samples/s"
        self.progress.update(self.task, completed=row["step"], stats=stats)

    def validated(self, row: dict[str, Any]) -> None:
        fmt = lambda v: "–" if v is None else f"{v:.3f}"  # noqa: E731
        self.progress.console.print(f"step {row['step']}: val EPE {fmt(row['epe'])}  bad-1 {fmt(row['bad1'])} %  bad-3 {fmt(row['bad3'])} %")

    def note(self, text: str) -> None:
        self.progress.console.print(f"[yellow]{escape(text)}[/]")  # a note may hold paths with [brackets]


def training_progress(label: str = "training") -> Progress:
    """The progress bar of a training run: steps, loss/EPE/lr/samples-per-s, elapsed, ETA."""
    columns = (TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[stats]}"),
               TimeElapsedColumn(), TimeRemainingColumn())  # fmt: skip
    return Progress(*columns, console=err_console)


def run_training(config: TrainConfig, run_path: Path | None = None, resume: bool = False) -> int:
    progress = training_progress()
    # one bar per job: under torchrun only rank 0 draws (RANK is set before the process group exists)
    events = ProgressEvents(progress) if int(os.environ.get("RANK", "0")) == 0 else None
    # built before the bar is drawn, so a bad argument is one clean error line
    trainer = Trainer(config, run_path=run_path, resume=resume, events=events, handle_signals=True)
    try:
        with progress if events is not None else contextlib.nullcontext():
            result = trainer.fit()
    finally:
        dist_utils.shutdown(trainer.dist)
    if events is None:  # another rank: rank 0 reports
        return DIVERGED_EXIT if result.status == "diverged" else 0
    if result.status == "diverged":
        err_console.print(f"[bold red]error:[/] {result.message}")
        return DIVERGED_EXIT
    if result.status == "interrupted":
        console.print(result.message)
        return 0
    best = f", best val EPE {result.best_epe:.3f} px" if result.best_epe is not None else ""
    console.print(f"done: {result.step} steps{best}, {result.skipped_steps} skipped; checkpoints in {result.run_dir}")
    return 0


def train_command(
    variant: Annotated[str, typer.Option(help="Variant name (ninet variants).")] = DEFAULT_VARIANT,
    data: Annotated[str, typer.Option(help="Dataset spec(s), comma-joined; default synthetic scenes.")] = "synth",
    val: Annotated[Optional[str], typer.Option(help="Validation dataset spec (default: held-out synthetic).")] = None,
    epochs: Annotated[Optional[float], typer.Option(help="Run length in epochs.")] = None,
    steps: Annotated[Optional[int], typer.Option(help="Run length in steps (wins over --epochs).")] = None,
    batch_size: Annotated[Optional[int], typer.Option(help="Batch size per process.")] = None,
    crop: Annotated[Optional[str], typer.Option(help="Random crop HxW (multiples of 64).")] = None,
    lr: Annotated[Optional[float], typer.Option(help="Base learning rate.")] = None,
    width: Annotated[str, typer.Option(help="lite | full | a multiplier.")] = DEFAULT_WIDTH,
    precision: Annotated[str, typer.Option(help="auto | fp32 | bf16 | fp16.")] = "auto",
    device: Annotated[str, typer.Option(help="auto | cpu | cuda.")] = "auto",
    workers: Annotated[int, typer.Option(help="Data-loader worker processes.")] = 0,
    seed: Annotated[int, typer.Option(help="Seed of weights, data order and augmentation.")] = 0,
    preset: Annotated[Optional[str], typer.Option(help="'sceneflow': the paper's schedule (§4.3).")] = None,
    freeze_bn: Annotated[bool, typer.Option(help="Keep BatchNorm statistics fixed.")] = False,
    checkpoint_every: Annotated[int, typer.Option(help="Steps between checkpoints.")] = 100,
    log_every: Annotated[int, typer.Option(help="Steps between metrics.jsonl rows.", min=1)] = 10,
    val_every: Annotated[int, typer.Option(help="Steps between validations (0: epoch ends only).")] = 0,
    out: Annotated[str, typer.Option(help="Folder of runs.")] = "runs",
    name: Annotated[Optional[str], typer.Option(help="Run name (default VARIANT-TIME).")] = None,
    resume: Annotated[Optional[Path], typer.Option(help="Continue this run folder from its last checkpoint.")] = None,
    init: Annotated[Optional[Path], typer.Option(help="Start from these weights (a ninet checkpoint of the same variant).")] = None,
    milestones: Annotated[Optional[str], typer.Option(help="lr milestones as fractions of the run, e.g. 0.5,0.75,0.9.")] = None,
    max_bad_steps: Annotated[int, typer.Option(help="Stop (exit 3) after this many consecutive non-finite steps.", min=1)] = 10,
) -> int:
    """Train a variant; writes runs/NAME/ (config, metrics.jsonl, checkpoints, curves and prediction PNGs).

    Exit codes: 0 done or interrupted (SIGTERM/SIGINT: a checkpoint at the next step), 1 a lost
    distributed peer, 2 bad input, 3 diverged. Under torchrun with --name, a restarted job resumes
    its run from the newest intact checkpoint.
    """
    if resume is not None:
        config = TrainConfig.load(resume / CONFIG) if (resume / CONFIG).is_file() else None
        if config is None:
            raise ConfigError(f"{resume}: not a ninet run folder (no {CONFIG}; start one with ninet train)")
        if steps is not None:
            config.steps, config.epochs = steps, None
        return run_training(config, resume, resume=True)
    get_config(variant)  # unknown variant → the known names
    crop_hw = parse_size(crop) if crop else None
    if init is not None:
        read_metadata(init)  # a missing or foreign file → one line naming it, before anything is created
    config = TrainConfig.with_preset(
        preset, variant=variant, width=width, data=data, val=val, epochs=epochs, steps=steps, batch_size=batch_size,
        crop=crop_hw, lr=lr, precision=precision, device=device, workers=workers, seed=seed, freeze_bn=freeze_bn,
        checkpoint_every=checkpoint_every, log_every=log_every, val_every=val_every, out=out, name=name,
        init_checkpoint=str(init) if init is not None else None, milestones=parse_milestones(milestones),
        max_bad_steps=max_bad_steps,
    )  # fmt: skip
    return run_training(config)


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
