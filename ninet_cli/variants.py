"""``ninet variants``: the model zoo as a table (or JSON), or one variant's resolved config."""

from __future__ import annotations

from typing import Annotated, Optional

import typer
from ninet.config import DEFAULT_WIDTH, WIDTHS
from ninet_cli._util import console, print_json

_PROPAGATION = {"none": "–", "local": "LDP", "nonlocal": "NDP"}


def variants_command(
    name: Annotated[Optional[str], typer.Argument(help="Show one variant's full resolved config.")] = None,
    width: Annotated[str, typer.Option(help=f"Width: {' | '.join(WIDTHS)} (or a multiplier).")] = DEFAULT_WIDTH,
    json_output: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """List the paper's Table 1 variants: modules on, parameters, GFLOPs at 576×960."""
    from rich.table import Table

    from ninet.models.complexity import summarize
    from ninet.registry import DEFAULT_VARIANT, get_config, list_variants

    if name is not None:
        config = get_config(name, width=width)
        if json_output:
            print_json(config.to_dict())
            return
        table = Table(title=f"variant {name} ({width})")
        table.add_column("option")
        table.add_column("value")
        for key, value in config.to_dict().items():
            table.add_row(key, str(value))
        console.print(table)
        return
    rows = [summarize(get_config(v, width=width)) for v in list_variants()]
    if json_output:
        print_json(rows)
        return
    table = Table(title=f"NINet model zoo, width {width} (default model: {DEFAULT_VARIANT}, {DEFAULT_WIDTH})",
        caption="normal branch · attention (Eq. 7) · dynamic filtering (Eq. 8) · propagation; GFLOPs of one forward pass at 576×960",)
    for column in ("variant", "paper", "normal", "attn", "dynfilt", "prop", "params", "GFLOPs"):
        table.add_column(column, no_wrap=True, justify="right" if column in ("params", "GFLOPs") else "left")
    tick = lambda flag: "✓" if flag else "–"  # noqa: E731
    for row in rows:
        table.add_row(
            row["name"], row["paper_row"], tick(row["normal_branch"]), tick(row["attention"]),
            tick(row["dynamic_filtering"]), _PROPAGATION[row["propagation"]],
            f"{row['params'] / 1e6:.2f} M", f"{row['gflops']:.1f}",
        )  # fmt: skip
    console.print(table)
