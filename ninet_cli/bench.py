"""``ninet bench``: how fast and how big inference is on this machine, against the machine's own peak."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from ninet.errors import ConfigError
from ninet_cli._util import (
    Device,
    KeepWeightsSetOption,
    Precision,
    console,
    err_console,
    parse_assignments,
    parse_size,
    plural,
    print_json,
)


def bench_command(
    variant: Annotated[str, typer.Option(help="Model variant (see `ninet variants`).")] = "arl-ndp",
    width: Annotated[str, typer.Option(help="lite or full channel width.")] = "lite",
    size: Annotated[str, typer.Option(help="Pair size HxW.")] = "576x960",
    precision: Precision = "auto",
    device: Device = "auto",
    repeats: Annotated[int, typer.Option(help="Timed calls (after the warm-up).")] = 10,
    warmup: Annotated[int, typer.Option(help="Untimed calls first.")] = 2,
    checkpoint: Annotated[Optional[Path], typer.Option(help="Time this checkpoint instead.")] = None,
    threads: Annotated[Optional[int], typer.Option(help="CPU threads, at least 1 (default: every usable core).")] = None,
    compile_model: Annotated[bool, typer.Option("--compile", help="torch.compile the model first.")] = False,
    cuda_graphs: Annotated[bool, typer.Option("--cuda-graphs", help="torch.compile mode reduce-overhead (CUDA).")] = False,
    profile: Annotated[bool, typer.Option("--profile", help="Print the top operators of one call.")] = False,
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
    set_: KeepWeightsSetOption = None,
) -> None:
    """Median end-to-end inference latency, spread, throughput, peak memory and % of measured peak GFLOP/s."""
    from ninet.bench import run_bench

    if width not in ("lite", "full"):
        raise ConfigError(f"--width must be lite or full, not '{width}'")
    mode = "reduce-overhead" if cuda_graphs else ("default" if compile_model else None)
    with Progress(TextColumn("bench"), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                  console=err_console, transient=True, disable=json_output) as bar:  # fmt: skip
        task = bar.add_task("bench", total=warmup + repeats)
        result, rows = run_bench(
            variant, width, parse_size(size), precision, device, repeats, warmup,
            str(checkpoint) if checkpoint else None, threads, mode, profile,
            progress=lambda done, total: bar.update(task, completed=done),
            overrides=parse_assignments(set_) if set_ else None,
        )  # fmt: skip
    if json_output:
        print_json({**result.to_dict(), "profile": rows})
        return
    table = Table(title=f"ninet bench: {result.variant} ({result.width}, {result.weights}) at {result.size[1]}×{result.size[0]}", show_header=False)
    table.add_column("what", style="bold")
    table.add_column("value")
    table.add_row("device", f"{result.device} · {result.machine.get('gpu') or result.machine.get('cpu')} · {plural(result.threads, 'thread')}")
    table.add_row("precision", f"{result.precision}{' · compiled ' + result.compiled if result.compiled != 'no' else ''}")
    table.add_row("median (end to end)", f"{result.median_s * 1e3:.1f} ms  (network {result.network_median_s * 1e3:.1f} ms)")
    table.add_row("spread", f"min {result.min_s * 1e3:.1f} · p25 {result.p25_s * 1e3:.1f} · p75 {result.p75_s * 1e3:.1f} · "
                  f"max {result.max_s * 1e3:.1f} ms over {plural(result.repeats, 'call')}")  # fmt: skip
    table.add_row("throughput", f"{result.pairs_per_s:.2f} pairs/s")
    table.add_row("peak memory", f"{result.peak_mem_mb:.0f} MB ({'max allocated' if 'cuda' in result.device else 'process RSS'}; "
                  f"{result.activation_mem_mb:.0f} MB added by inference)")  # fmt: skip
    table.add_row("compute", f"{result.model_gflops:.1f} GFLOP/pair → {result.gflops:.0f} GFLOP/s = "
                  f"{result.percent_of_peak:.1f} % of the measured {result.peak_gflops:.0f} GFLOP/s peak")  # fmt: skip
    console.print(table)
    if result.notice:
        err_console.print(f"note: {result.notice}")
    if rows:
        ops = Table(title="top operators (self time, one call)")
        for column in ("op", "calls", "self ms", "%"):
            ops.add_column(column, justify="left" if column == "op" else "right")
        for row in rows:
            ops.add_row(row["op"], str(row["calls"]), f"{row['self_ms']:.1f}", f"{row['percent']:.1f}")
        console.print(ops)
