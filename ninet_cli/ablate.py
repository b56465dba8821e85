"""``ninet ablate``: every variant on the same budget, data and seed → the paper's Table 1 (+ Table 3's EPEs)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path
from typing import Annotated, Optional

import typer

from ninet.ablate import AblationPlan
from ninet_cli._progress import TrainingProgress
from ninet_cli._util import Precision, console, plural
from ninet_cli.train import DIVERGED_EXIT, parse_crop, parse_milestones


def ablate_command(
    budget: Annotated[int, typer.Option(help="Training steps per variant (equal for all).")] = 300,
    variants: Annotated[str, typer.Option(help="Comma-separated variants, or 'all' (Table 1's nine).")] = "all",
    data: Annotated[str, typer.Option(help="Training dataset spec (default: synthetic scenes).")] = "synth",
    val: Annotated[Optional[str], typer.Option(help="Held-out evaluation spec (default: held-out synthetic scenes).")] = None,
    val_count: Annotated[int, typer.Option(help="Held-out synthetic scenes when --val is not given.", min=1)] = 16,
    seed: Annotated[int, typer.Option(help="Seed shared by every variant.")] = 0,
    width: Annotated[str, typer.Option(help="lite or full.")] = "lite",
    crop: Annotated[str, typer.Option(help="Training crop HxW (multiples of 64).")] = "192x384",
    batch_size: Annotated[int, typer.Option(help="Batch size.", min=1)] = 4,
    precision: Precision = "auto",
    workers: Annotated[int, typer.Option(help="Data-loader worker processes.", min=0)] = 0,
    out: Annotated[Path, typer.Option(help="Folder of the per-variant runs (resumable).")] = Path("runs/ablation"),
    milestones: Annotated[Optional[str], typer.Option(help="lr milestones as fractions of the budget, e.g. 0.6,0.8,0.9 (default: the paper's, scaled).")] = None,
    table: Annotated[Optional[Path], typer.Option(help="Write the markdown table here (default OUT/ablation.md).")] = None,
) -> None:
    """Train every variant on equal budgets, evaluate each on the same held-out set, write the ablation table.

    Each variant runs in OUT/<variant>/: run it again to resume, or with a larger --budget to continue.
    """
    from rich.table import Table

    from ninet.ablate import markdown_table, run_ablation
    from ninet.io.files import check_output_file, write_bytes
    from ninet.registry import list_variants

    names = list_variants() if variants == "all" else [v.strip() for v in variants.split(",") if v.strip()]
    plan = AblationPlan(tuple(names), budget, data, val, val_count, seed, width, parse_crop(crop), batch_size,
                        precision, workers, str(out), parse_milestones(milestones))  # fmt: skip
    path = Path(table or out / "ablation.md")
    if table is not None:  # before any training (run_ablation checks OUT itself); any name
        check_output_file(table, (table.suffix.lower(),), "markdown table")
    try:
        with TrainingProgress("ablation") as progress:
            rows = run_ablation(
                plan, events=progress,
                on_variant=lambda name, i, n: progress.print(f"[bold]{name}[/] ({i + 1}/{n})"),
            )  # fmt: skip
    except InterruptedError as stop:  # Ctrl-C / SIGTERM: that variant checkpointed; the same command resumes
        console.print(f"{stop}; rerun the same ninet ablate command to resume")
        raise typer.Exit(DIVERGED_EXIT if "training diverged" in str(stop) else 0) from None
    command = "ninet " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[0].endswith("ninet") else None
    write_bytes(path, markdown_table(rows, plan, command).encode())
    view = Table(title=f"ablation: {plural(budget, 'step')} each, evaluated on {plan.eval_spec()}")
    for column in ("variant", "EPE px", "P1 %", "P3 %", "border EPE", "occ. EPE", "train min"):
        view.add_column(column, justify="left" if column == "variant" else "right")
    fmt = lambda v, d=3: "–" if v is None else f"{v:.{d}f}"  # noqa: E731
    for r in rows:
        view.add_row(r.variant, fmt(r.epe), fmt(r.p1, 2), fmt(r.p3, 2), fmt(r.border_epe), fmt(r.occ_epe), f"{r.train_seconds / 60:.1f}")
    console.print(view)
    console.print(f"table → {path}")
