"""``ninet proxies SPEC -o DIR``: SGBM proxies (left-right checked) for real pairs without ground truth."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ninet.errors import DataError
from ninet_cli._util import console, err_console, plural

#: pairs shown in DIR/preview.png
PREVIEW_PAIRS = 4


def proxies_command(
    spec: Annotated[str, typer.Argument(help="Dataset spec(s) of the pairs, comma-joined (ground truth is used only to report quality).")],
    out: Annotated[Path, typer.Option("-o", "--out", help="The proxy folder to write (train on it with --data proxy:DIR).")],
    max_disp: Annotated[int, typer.Option(help="SGBM's search range, pixels.", min=16)] = 192,
    overwrite: Annotated[bool, typer.Option(help="Replace an existing proxy folder's index and files.")] = False,
) -> None:
    """SGBM disparities that a left-right check confirms, one sparse KITTI-format PNG per pair, for
    training on real pairs (``ninet train --data proxy:DIR``). Reports each dataset's density and,
    where it has ground truth, the proxies' EPE and bad-2 on it; DIR/preview.png shows the first pairs."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn
    from rich.table import Table

    from ninet.data.proxies import INDEX
    from ninet.data.roles import test_folders
    from ninet.data.spec import open_dataset
    from ninet.predict.batch import check_output_folder
    from ninet.pseudo_labels import compute_proxies

    if (out / INDEX).exists() and not overwrite:
        raise DataError(f"{out}: already a proxy folder ({INDEX}); pass --overwrite to replace it, or another -o")
    check_output_folder(out)
    for folder in test_folders(spec):
        err_console.print(f"[yellow]warning:[/] {spec}: '{folder}' is a test folder of the fixtures (report only);"
                          " training on its proxies makes its numbers optimistic")  # fmt: skip
    total = len(open_dataset(spec, split="all"))
    with Progress(TextColumn("proxies"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=err_console,
                  disable=not err_console.is_terminal) as bar:  # fmt: skip
        task = bar.add_task("proxies", total=total)
        rows = compute_proxies(spec, out, max_disp, lambda: bar.advance(task))
    table = Table(title=f"SGBM proxies, left-right checked ({plural(total, 'pair')})")
    for column in ("dataset", "pairs", "density %", "GT coverage %", "EPE px", "bad-2 %"):
        table.add_column(column, justify="left" if column == "dataset" else "right")
    fmt = lambda value, digits: "–" if value is None else f"{value:.{digits}f}"  # noqa: E731
    for row in rows:
        table.add_row(row["dataset"], str(row["pairs"]), fmt(row["density"], 1), fmt(row.get("coverage"), 1),
                      fmt(row.get("epe"), 2), fmt(row.get("bad2"), 1))  # fmt: skip
    console.print(table)
    preview = _preview(out)
    console.print(f"wrote {out / INDEX} and {preview}; train on them with --data proxy:{out}", highlight=False)


def _preview(out: Path) -> Path:
    """DIR/preview.png: left image and proxy disparity (black: no proxy) of the first pairs."""
    from ninet import io, viz
    from ninet.data.proxies import proxy_records

    cells, labels = [], []
    for record in proxy_records(out)[:PREVIEW_PAIRS]:
        disparity, valid = io.read_kitti_disparity(record.disparity)
        cells += [io.read_image(record.left), viz.colorize_disparity(disparity, valid)]
        labels += [record.name, f"proxy ({100 * valid.mean():.0f} % of pixels)"]
    return viz.save_png(out / "preview.png", viz.tile(cells, columns=2, labels=labels, width=480))
