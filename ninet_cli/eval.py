"""``ninet eval SPEC``: benchmark a checkpoint (or OpenCV SGBM) on a dataset, per region and per image."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn
from rich.table import Table

from ninet.eval_metrics import METRICS
from ninet.evaluate import EvalReport, evaluate
from ninet_cli._util import console, err_console, print_json

#: how the table prints each metric
_LABELS = {
    "epe": "EPE px", "avgerr": "AvgErr px", "rmse": "RMSE px", "bad1": "bad-1 % (P1)", "bad2": "bad-2 %",
    "bad3": "bad-3 % (P3)", "bad4": "bad-4 %", "d1": "D1 %", "pixels": "pixels", "normal_mean": "normal mean °",
    "normal_median": "normal median °", "normal_pixels": "normal pixels",
}  # fmt: skip


def _fmt(metric: str, value: Any) -> str:
    if value is None:
        return "–"
    if metric.endswith("pixels"):
        return f"{int(value):,}"
    if metric.startswith(("bad", "d1")):
        return f"{value:.2f}"
    return f"{value:.3f}"


def _counts(counts: dict[str, int]) -> str:
    return ", ".join(f"{k} ×{v}" for k, v in counts.items())


def totals_table(report: EvalReport) -> Table:
    """Rows = metrics, columns = the regions the data had."""
    table = Table(title=f"ninet eval {report.spec}")
    table.add_column("metric")
    for region in report.totals:
        table.add_column(region, justify="right")
    for metric in METRICS:
        if any(metric in values for values in report.totals.values()):
            table.add_row(
                _LABELS.get(metric, metric), *(_fmt(metric, values.get(metric)) for values in report.totals.values())
            )
    return table


def eval_command(
    spec: Annotated[str, typer.Argument(help="Dataset spec, e.g. kitti2015:/data/kitti2015 (see ninet.data.spec).")],
    checkpoint: Annotated[
        Path | None, typer.Option("--checkpoint", "-c", help="A .safetensors checkpoint (method network).")
    ] = None,
    method: Annotated[
        str, typer.Option(help="network (the checkpoint) or sgbm (OpenCV semi-global matching, holes filled).")
    ] = "network",
    split: Annotated[
        str | None,
        typer.Option(
            help="Split: train, val, test, training, all. Default: Scene Flow test, KITTI val, synth val, else all."
        ),
    ] = None,
    json_output: Annotated[
        bool, typer.Option("--json", help="Print the report as one JSON object, nothing else.")
    ] = False,
    csv: Annotated[Path | None, typer.Option("--csv", help="Write one row per image to this CSV file.")] = None,
    max_disp: Annotated[
        int | None,
        typer.Option(
            help="Evaluate only ground truth below this disparity (px; 192 = the Scene Flow protocol); also SGBM's range.",
            min=1,
        ),
    ] = None,
    precision: Annotated[str, typer.Option(help="fp32, bf16, fp16 (CUDA) or auto.")] = "fp32",
    device: Annotated[str, typer.Option(help="cpu, cuda, cuda:N or auto.")] = "cpu",
    limit: Annotated[int | None, typer.Option(help="Evaluate only the first N pairs.", min=1)] = None,
    border_px: Annotated[
        int, typer.Option(help="Border region: pixels within this distance of a ground-truth discontinuity.", min=0)
    ] = 2,
) -> None:
    """Evaluate a checkpoint or SGBM on SPEC: EPE, RMSE, bad-1…4, D1, AvgErr and normal error per region."""
    options = {
        "checkpoint": checkpoint,
        "method": method,
        "split": split,
        "max_disp": max_disp,
        "precision": precision,
        "device": device,
        "limit": limit,
        "border_px": border_px,
    }
    if json_output:
        report = evaluate(spec, **options)
    else:
        columns = (
            TextColumn("evaluating"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        # off when stderr is not a terminal: rich would leave an empty line there, before any error line
        with Progress(*columns, console=err_console, transient=True, disable=not err_console.is_terminal) as bar:
            task = bar.add_task("eval", total=None)
            report = evaluate(
                spec, **options, progress=lambda done, total: bar.update(task, completed=done, total=total)
            )
    if csv is not None:
        report.write_csv(csv)
    if json_output:
        print_json(report.to_json())
        if csv is not None:
            err_console.print(f"wrote {len(report.rows)} rows to {csv}", highlight=False)
        return
    console.print(totals_table(report))
    what = report.checkpoint if report.method == "network" else "OpenCV SGBM, holes filled"
    console.print(f"{report.method}: {what}", highlight=False)
    splits = ", ".join(f"{s}" for s in report.splits.values())
    console.print(
        f"{len(report.rows)} images ({splits}) in {report.seconds:.1f} s; occlusion: {_counts(report.occlusion_sources)}; border: {_counts(report.border_sources)}",
        highlight=False,
    )
    if report.density is not None:
        console.print(f"raw SGBM density {100 * report.density:.1f} % (the rest filled)", highlight=False)
    if report.normal_source is not None:
        console.print(f"normals: {report.normal_source}", highlight=False)
    for skipped in report.skipped:
        console.print(f"[yellow]•[/] skipped {skipped}", highlight=False)
    if csv is not None:
        console.print(f"wrote {len(report.rows)} rows to {csv}", highlight=False)
