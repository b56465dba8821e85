"""``ninet synth OUT``: write synthetic stereo scenes with exact disparity, normals and occlusion."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

from ninet.errors import DataError
from ninet_cli._util import console, err_console, parse_size


def synth_command(
    out: Annotated[Path, typer.Argument(help="Output folder (FlyingThings3D layout).")],
    count: Annotated[int, typer.Option(help="Number of scenes.", min=1)] = 100,
    size: Annotated[str, typer.Option(help="Scene size HxW.")] = "320x640",
    seed: Annotated[int, typer.Option(help="Seed of the first scene; scene i uses seed + i.")] = 0,
    textures: Annotated[Optional[Path], typer.Option(help="A folder of photos to texture surfaces with.")] = None,
    split: Annotated[str, typer.Option(help="TRAIN or TEST folder.")] = "TRAIN",
    overwrite: Annotated[bool, typer.Option(help="Replace the scenes of a folder that already holds some.")] = False,
) -> None:
    """Render synthetic scenes to OUT; read them back with the spec sceneflow:OUT."""
    from ninet.data.synth.writer import check_output, write_synthetic

    height, width = parse_size(size)
    if split not in ("TRAIN", "TEST"):
        raise DataError(f"--split must be TRAIN or TEST, not '{split}'")
    check_output(out, height, width, split, overwrite)  # before the bar: a refusal is one line
    columns = (TextColumn("rendering"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(), TimeRemainingColumn())
    with Progress(*columns, console=err_console) as bar:
        task = bar.add_task("synth", total=count)
        write_synthetic(out, count, height, width, seed, textures, split, progress=lambda: bar.advance(task), overwrite=overwrite)
    console.print(f"wrote {count} scene{'s' if count != 1 else ''} to {out} (read them with sceneflow:{out})")
