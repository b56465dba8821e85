"""``ninet data check SPEC``: pairs, splits, sizes, disparity range and density, and every problem, by file."""

from __future__ import annotations

from typing import Annotated

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
from rich.table import Table

from ninet_cli._util import console, err_console, plural, print_json

app = typer.Typer(help="Inspect datasets.", no_args_is_help=True)


def _fmt(value, digits: int = 1) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


@app.command("check")
def check_command(
    spec: Annotated[str, typer.Argument(help="Dataset spec, e.g. kitti2015:/data/kitti2015 (see ninet.data.spec).")],
    split: Annotated[str, typer.Option(help="Split to list: all, train, val, test, training.")] = "all",
    samples: Annotated[int, typer.Option(help="Ground-truth files read for range and density.", min=0)] = 100,
    json_output: Annotated[bool, typer.Option("--json", help="Print the report as JSON.")] = False,
) -> None:
    """Validate a dataset folder: pairs per split, image sizes, disparity range and density, problems."""
    from ninet.data.check import check_dataset

    if json_output:
        print_json(check_dataset(spec, split, samples))
        return
    columns = (TextColumn("checking pairs"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn())
    # off when stderr is not a terminal: rich would leave an empty line there, before any error line
    with Progress(*columns, console=err_console, transient=True, disable=not err_console.is_terminal) as bar:
        task = bar.add_task("check", total=None)
        report = check_dataset(spec, split, samples, progress=lambda: bar.advance(task))
    table = Table(title=f"ninet data check {spec}")
    for column in ("dataset", "split", "pairs", "with GT", "sizes W×H (pairs)", "disparity px", "density"):
        keep = column in ("dataset", "split")  # names and splits are never cut in two; the rest may wrap
        table.add_column(column, justify="right" if column in ("pairs", "with GT", "density") else "left",
                         overflow="fold", no_wrap=keep)
    for part in report["datasets"]:
        d = part["disparity"]
        ranked = sorted(part["sizes"].items(), key=lambda kv: -kv[1])
        sizes = ", ".join(f"{k.replace('x', '×')} ({v})" for k, v in ranked[:2]) + (f" +{len(ranked) - 2} more" if len(ranked) > 2 else "")
        first = True
        for split_name, n in part["splits"].items():
            table.add_row(
                part["name"] if first else "", split_name, str(n), str(part["with_disparity"]) if first else "",
                sizes if first else "", (f"{_fmt(d['min'])}–{_fmt(d['max'])}" if d["min"] is not None else "no ground truth") if first else "",
                f"{d['density'] * 100:.0f} %" if first and d["density"] is not None else "",
            )  # fmt: skip
            first = False
    console.print(table)
    console.print(f"{plural(report['pairs'], 'pair')}, {report['with_disparity']} with disparity ground truth")
    for problem in report["problems"]:
        console.print(f"[yellow]•[/] {problem}", highlight=False)
