"""``ninet average CKPT CKPT… -o OUT``: one checkpoint whose weights are the mean of several of one run's."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ninet_cli._util import console


def average_command(
    checkpoints: Annotated[list[Path], typer.Argument(help="Checkpoints of one model (e.g. a run's last few), two or more.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="The .safetensors file to write (replaced atomically).")],
) -> None:
    """Average the weights of several checkpoints of one model (stochastic weight averaging, Izmailov et al. 2018).

    Averaging the checkpoints along the end of a run smooths the step-to-step noise of small-batch
    training; score the result with `ninet eval` before trusting it.
    """
    from ninet.checkpoint import average_checkpoints

    average_checkpoints(checkpoints, output)
    console.print(f"{output}: the mean of {len(checkpoints)} checkpoints ({', '.join(p.name for p in checkpoints)})")
