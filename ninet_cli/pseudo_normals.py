"""``ninet pseudo-normals SPEC``: KITTI pseudo normal ground truth from a dense teacher, cached for training."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from ninet.data.kitti import PSEUDO_NORMALS_DIR
from ninet.data.pseudo_normals import compute_pseudo_normals
from ninet.data.spec import StereoConcat, open_dataset, parse_specs
from ninet.errors import DataError
from ninet_cli._util import console, err_console


def pseudo_normals_command(
    spec: Annotated[str, typer.Argument(help="kitti2012:PATH, kitti2015:PATH or kitti:PATH2012,PATH2015.")],
    teacher: Annotated[str, typer.Option(help="'sgbm' or a ninet checkpoint (.safetensors).")] = "sgbm",
    out: Annotated[Optional[Path], typer.Option("-o", "--out", help="Cache folder (default: ROOT/pseudo_normals).")] = None,
) -> None:
    """Compute N_gt = N_pseudo·(1−M) + N_sparse·M with weights 1.5/1.0/0.5 (paper §4.2) for every KITTI training frame."""
    specs = parse_specs(spec)
    if any(s.kind not in ("kitti2012", "kitti2015", "kitti") for s in specs):
        raise DataError(f"pseudo normals are for KITTI specs (kitti2012:, kitti2015:, kitti:), not '{spec}'")
    if teacher != "sgbm" and not Path(teacher).is_file():
        raise DataError(f"{teacher}: teacher must be 'sgbm' or an existing checkpoint file")
    if out is None and len(specs[0].paths) != 1:
        raise DataError("give -o DIR for the mixed kitti: spec (two roots)")
    target = out or Path(specs[0].paths[0]) / PSEUDO_NORMALS_DIR
    dataset = open_dataset(spec, split="training")
    parts = dataset.datasets if isinstance(dataset, StereoConcat) else [dataset]
    total = sum(len(p) for p in parts)
    with Progress(TextColumn("pseudo normals"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=err_console) as bar:
        task = bar.add_task("pn", total=total)
        written = [p for part in parts for p in compute_pseudo_normals(part, target, teacher, lambda: bar.advance(task))]
    console.print(f"wrote {len(written)} frames to {target}")
    if out is not None:
        console.print(f"use them with the spec {specs[0].text}@normals={out}")
