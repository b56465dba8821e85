"""``ninet info CKPT``: what a checkpoint is, read from its own metadata."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from ninet_cli._util import console, print_json


def info_command(
    checkpoint: Annotated[Path, typer.Argument(help="A ninet .safetensors checkpoint.")],
    json_output: Annotated[bool, typer.Option("--json", help="Print the metadata as JSON.")] = False,
) -> None:
    """Show a checkpoint's variant, config, versions, metrics and size."""
    from rich.table import Table

    from ninet.checkpoint import read_metadata, read_tensors

    meta = read_metadata(checkpoint)
    tensors = read_tensors(checkpoint)
    meta = {**meta, "tensors": len(tensors), "values": sum(t.numel() for t in tensors.values())}
    if json_output:
        print_json(meta)
        return
    table = Table(title=str(checkpoint), show_header=False)
    table.add_column("key", style="bold")
    table.add_column("value")
    for key in ("variant", "created", "format_version", "tensors", "values"):
        table.add_row(key, str(meta.get(key)))
    for key, value in (meta.get("versions") or {}).items():
        table.add_row(f"{key} version", str(value))
    for key, value in meta["config"].items():
        table.add_row(f"config.{key}", str(value))
    for key, value in (meta.get("metrics") or {}).items():
        table.add_row(f"metrics.{key}", str(value))
    for key, value in meta.items():
        if key not in ("variant", "created", "format_version", "tensors", "values", "versions", "config", "metrics"):
            table.add_row(key, str(value))
    console.print(table)
