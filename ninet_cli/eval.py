"""``ninet eval SPEC``: benchmark a checkpoint (or OpenCV SGBM) on a dataset, per region and per image."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from ninet_cli._util import Device, KeepWeightsSetOption, Precision, console, err_console, parse_assignments, plural, print_json

if TYPE_CHECKING:
    from rich.table import Table

    from ninet.eval import EvalReport
    from ninet.eval.breakdown import BreakdownRun

#: how the table prints each metric (EPE is Middlebury's "avgerr", RMSE its "rms")
_LABELS = {
    "epe": "EPE (avgerr) px", "rmse": "RMSE (rms) px", "bad1": "bad-1 % (P1)", "bad2": "bad-2 %",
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


def confidence_line(c: dict[str, Any]) -> str:
    """``confidence > 0.5 on 12.3 % of the pixels: bad-2 20.1 % vs 60.2 % below (×0.33); sparsification AUC …``."""
    pct = lambda v: "–" if v is None else f"{v:.1f} %"  # noqa: E731
    ratio = f" (×{c['ratio']:.2f})" if c["ratio"] is not None else ""
    return (
        f"confidence > {c['threshold']:g} on {pct(c['high_share'])} of the pixels: bad-{c['tau']:g} {pct(c['high_bad'])}"
        f" vs {pct(c['low_bad'])} below{ratio}; sparsification AUC {c['auc']:.1f} % (oracle {c['oracle_auc']:.1f},"
        f" no ranking {c['bad']:.1f})"
    )


def method_line(report: EvalReport) -> str:
    """What ran: ``"network PATH (variant V, width W), fp32 on cpu"`` or ``"OpenCV SGBM, holes filled"``."""
    if report.method == "network":
        return f"network {report.checkpoint}, {report.precision} on {report.device}"
    return "OpenCV SGBM, holes filled"


def totals_table(report: EvalReport) -> Table:
    """Rows = metrics, columns = the regions the data had; the title names the spec and the method."""
    from rich.table import Table

    from ninet.eval import METRICS

    table = Table(title=f"ninet eval {report.spec}: {method_line(report)}")
    table.add_column("metric")
    for region in report.totals:
        table.add_column(region, justify="right")
    for metric in METRICS:
        if any(metric in values for values in report.totals.values()):
            table.add_row(
                _LABELS.get(metric, metric), *(_fmt(metric, values.get(metric)) for values in report.totals.values())
            )
    return table


def breakdown_table(run: BreakdownRun) -> Table:
    """Rows = ground-truth disparity bins and regions, columns = metrics, the methods side by side."""
    from rich import box
    from rich.table import Table

    short = {"share": "share %", "epe": "EPE px", "bad2": "bad-2 %", "bad3": "bad-3 %", "d1": "D1 %"}
    columns, rows = run.table()
    table = Table(title=f"error breakdown: {' vs '.join(run.breakdowns)}", box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("pixels", no_wrap=True)
    for metric, method in columns:
        table.add_column(short[metric] if metric == "share" else f"{method}\n{short[metric]}", justify="right")
    share = lambda v: "–" if v is None else f"{v:.1f}"  # noqa: E731
    for name, cells in rows:
        table.add_row(name, *(share(v) if m == "share" else _fmt(m, v) for (m, _), v in zip(columns, cells)))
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
    precision: Precision = "fp32",  # eval's defaults are fp32 on the CPU: reproducible numbers
    device: Device = "cpu",
    limit: Annotated[int | None, typer.Option(help="Evaluate only the first N pairs.", min=1)] = None,
    border_px: Annotated[
        int, typer.Option(help="Border region: pixels within this distance of a ground-truth discontinuity.", min=0)
    ] = 2,
    breakdown: Annotated[
        bool,
        typer.Option(
            "--breakdown", help="Also break the errors down by ground-truth disparity and region (in --json too)."
        ),
    ] = False,
    compare: Annotated[
        str | None,
        typer.Option(help="Run this method too (sgbm) on the same pairs, side by side; implies --breakdown."),
    ] = None,
    set_: KeepWeightsSetOption = None,
    breakdown_png: Annotated[
        Path | None,
        typer.Option(
            "--breakdown-png",
            help="Write the error maps and charts here (default with --breakdown: next to --csv); implies --breakdown.",
        ),
    ] = None,
) -> None:
    """Evaluate a checkpoint or SGBM on SPEC: EPE, RMSE, bad-1…4, D1 and normal error per region."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

    from ninet.eval import evaluate
    from ninet.eval.breakdown import evaluate_breakdown
    from ninet.io.files import check_output_file

    options = {
        "checkpoint": checkpoint,
        "method": method,
        "split": split,
        "max_disp": max_disp,
        "precision": precision,
        "device": device,
        "limit": limit,
        "border_px": border_px,
        "overrides": parse_assignments(set_) if set_ else None,
    }
    breakdown = breakdown or compare is not None or breakdown_png is not None
    methods = [method, *([compare] if compare is not None else [])]
    png = (breakdown_png or csv.with_name(csv.stem + "_breakdown.png")) if breakdown and (breakdown_png or csv) else None
    if csv is not None:  # the outputs, before any work
        check_output_file(csv, (csv.suffix.lower(),), "CSV")
    if png is not None:
        check_output_file(png, (".png",), "breakdown picture")

    def measure(**progress):  # the report, or the breakdown run whose .report it is
        if not breakdown:
            return evaluate(spec, **options, **progress)
        return evaluate_breakdown(spec, methods, **{k: v for k, v in options.items() if k != "method"}, **progress)

    if json_output:
        result = measure()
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
            result = measure(progress=lambda done, total: bar.update(task, completed=done, total=total))
    report = result.report if breakdown else result
    if csv is not None:
        report.write_csv(csv)
    if png is not None:
        result.write_picture(png, f"ninet eval {spec} --breakdown: {' vs '.join(methods)}")
        err_console.print(f"wrote the breakdown picture to {png}", highlight=False)
    if json_output:
        print_json(report.to_json())
        if csv is not None:
            err_console.print(f"wrote {plural(len(report.rows), 'row')} to {csv}", highlight=False)
        return
    console.print(totals_table(report))
    splits = ", ".join(f"{s}" for s in report.splits.values())
    console.print(
        f"{plural(len(report.rows), 'image')} ({splits}) in {report.seconds:.1f} s; occlusion: {_counts(report.occlusion_sources)}; border: {_counts(report.border_sources)}",
        highlight=False,
    )
    if report.density is not None:
        console.print(f"raw SGBM density {100 * report.density:.1f} % (the rest filled)", highlight=False)
    if report.normal_source is not None:
        console.print(f"normals: {report.normal_source}", highlight=False)
    if report.confidence is not None:
        console.print(confidence_line(report.confidence), highlight=False)
    spread = report.normal_spread or {}
    if spread.get("pred") is not None:
        gt = f", ground truth {spread['gt']:.1f}°" if spread.get("gt") is not None else ""
        console.print(
            f"normal spread (median angle to the mean normal, at the gain normals.png shows): predicted {spread['pred']:.1f}°{gt}",
            highlight=False,
        )
    for skipped in report.skipped:
        console.print(f"[yellow]•[/] skipped {skipped}", highlight=False)
    if csv is not None:
        console.print(f"wrote {plural(len(report.rows), 'row')} to {csv}", highlight=False)
    if breakdown:
        console.print(breakdown_table(result))
        fits = (
            f"{m} a = {b['fit']['a']:.3f}, b = {b['fit']['b']:+.2f} px"
            for m, b in result.breakdowns.items()
            if b["fit"]["a"] is not None
        )
        console.print(f"least squares pred = a·gt + b: {'; '.join(fits)}", highlight=False)
