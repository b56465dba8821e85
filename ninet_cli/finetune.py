"""``ninet finetune``: the paper's KITTI protocol, mixed 2012+2015 then per dataset, lr 1e-5."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ninet.train.finetune import FINETUNE_DEFAULTS, finetune
from ninet_cli._progress import TrainingProgress
from ninet_cli._util import Device, Precision, console
from ninet_cli.train import DIVERGED_EXIT, parse_crop


def finetune_command(
    from_: Annotated[Path, typer.Option("--from", help="Checkpoint to start from (e.g. SceneFlow-trained).")],
    kitti2012: Annotated[Optional[str], typer.Option(help="KITTI 2012 root.")] = None,
    kitti2015: Annotated[Optional[str], typer.Option(help="KITTI 2015 root.")] = None,
    normals: Annotated[Optional[str], typer.Option(help="Pseudo-normal cache (ninet pseudo-normals -o DIR).")] = None,
    epochs: Annotated[float, typer.Option(help="Epochs per stage (the paper's).")] = FINETUNE_DEFAULTS["epochs"],
    steps: Annotated[Optional[int], typer.Option(help="Steps per stage (wins over --epochs).")] = None,
    batch_size: Annotated[int, typer.Option(help="Batch size.")] = FINETUNE_DEFAULTS["batch_size"],
    crop: Annotated[str, typer.Option(help="Random crop HxW, multiples of 64.")] = "{}x{}".format(*FINETUNE_DEFAULTS["crop"]),
    precision: Precision = "auto",
    device: Device = "auto",
    freeze_bn: Annotated[bool, typer.Option(help="Keep BatchNorm statistics fixed (small batches).")] = False,
    out: Annotated[str, typer.Option(help="Folder of runs.")] = "runs",
    name: Annotated[str, typer.Option(help="Run name.")] = "finetune",
) -> int:
    """Fine-tune on KITTI: D1-all and EPE on the held-out split after each stage; each stage's best kept."""
    from rich.table import Table

    from ninet.checkpoint import read_metadata

    crop_hw = parse_crop(crop)
    read_metadata(from_)  # a missing, foreign or pickle file → one error line, before anything is shown or created
    with TrainingProgress("fine-tuning") as progress:
        results = finetune(
            from_, kitti2012, kitti2015, out=out, name=name, normals=normals, events=progress,
            epochs=epochs, steps=steps, batch_size=batch_size, crop=crop_hw,
            precision=precision, device=device, freeze_bn=freeze_bn,
        )  # fmt: skip
    table = Table(title=f"KITTI fine-tuning ({out}/{name})")
    for column in ("stage", "steps", "val D1-all %", "val EPE px", "checkpoint"):
        table.add_column(column)
    fmt = lambda v: "–" if v is None else f"{v:.3f}"  # noqa: E731
    for r in results:
        v = r.validation or {}
        table.add_row(r.stage, str(r.result.step), fmt(v.get("d1")), fmt(v.get("epe")), str(r.checkpoint))
    console.print(table)
    if any(r.result.status == "diverged" for r in results):
        return DIVERGED_EXIT
    return 0 if all(r.result.status == "completed" for r in results) else 1
