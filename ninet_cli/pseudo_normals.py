"""``ninet pseudo-normals SPEC``: KITTI pseudo normal ground truth from a dense teacher, cached for training."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer

from ninet.errors import DataError
from ninet_cli._util import Device, Precision, console, err_console, plural


def pseudo_normals_command(
    spec: Annotated[str, typer.Argument(help="kitti2012:PATH, kitti2015:PATH or kitti:PATH2012,PATH2015.")],
    teacher: Annotated[str, typer.Option(help="'sgbm' or a ninet checkpoint (.safetensors).")] = "sgbm",
    out: Annotated[Optional[Path], typer.Option("-o", "--out", help="Cache folder (default: ROOT/pseudo_normals).")] = None,
    device: Device = "cpu",  # a checkpoint teacher's; SGBM runs on the CPU
    precision: Precision = "fp32",
) -> None:
    """Compute N_gt = N_pseudo·(1−M) + N_sparse·M with weights 1.5/1.0/0.5 (paper §4.2) for every KITTI training frame."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from ninet.data.kitti import PSEUDO_NORMALS_DIR
    from ninet.data.spec import StereoConcat, open_dataset, parse_specs
    from ninet.pseudo_labels import compute_pseudo_normals, make_teacher

    specs = parse_specs(spec)
    if any(s.kind not in ("kitti2012", "kitti2015", "kitti") for s in specs):
        raise DataError(f"pseudo normals are for KITTI specs (kitti2012:, kitti2015:, kitti:), not '{spec}'")
    if teacher != "sgbm" and not Path(teacher).is_file():
        raise DataError(f"{teacher}: teacher must be 'sgbm' or an existing checkpoint file")
    if teacher == "sgbm":
        make_teacher(teacher, device, precision)  # refuses --device/--precision for SGBM before any work
    if out is None and len(specs[0].paths) != 1:
        raise DataError("give -o DIR for the mixed kitti: spec (two roots)")
    target = out or Path(specs[0].paths[0]) / PSEUDO_NORMALS_DIR
    dataset = open_dataset(spec, split="training")
    parts = dataset.datasets if isinstance(dataset, StereoConcat) else [dataset]
    total = sum(len(p) for p in parts)
    with Progress(TextColumn("pseudo normals"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=err_console,
                  disable=not err_console.is_terminal) as bar:  # fmt: skip
        task = bar.add_task("pn", total=total)
        written = [p for part in parts for p in compute_pseudo_normals(part, target, teacher, lambda: bar.advance(task),
                                                                        device=device, precision=precision)]  # fmt: skip
    console.print(f"wrote {plural(len(written), 'frame')} to {target}", highlight=False)
    if out is not None:
        console.print(f"use them with the spec {specs[0].text}@normals={out}", highlight=False)
