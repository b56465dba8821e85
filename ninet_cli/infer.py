"""``ninet infer LEFT RIGHT -o OUT``: disparity, normals and confidence for one pair, two folders, or two globs."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.markup import escape

from ninet.errors import ConfigError, DataError
from ninet_cli._util import Device, KeepWeightsSetOption, Precision, console, err_console, parse_assignments, plural


def open_infer_predictor(checkpoint: Path | None, onnx: Path | None, variant: str | None, device: str, precision: str,
                         max_disp: float | None, tile: str = "auto", overrides: dict | None = None):  # fmt: skip
    """The options' predictor: ``--onnx`` FILE, ``--checkpoint`` (default: the bundled model), or with
    ``--variant`` alone an untrained model of that variant; ``--variant`` otherwise checks the file's.
    ``overrides`` (``--set``): config options that keep a checkpoint's weights."""
    from ninet.predict import NetworkPredictor, open_predictor

    if onnx is None and checkpoint is None and variant is not None:
        if overrides:
            raise ConfigError(f"--set {', '.join(overrides)}: sets a checkpoint's options; --variant alone has none")
        return NetworkPredictor.untrained(variant, device=device, precision=precision, max_disp=max_disp, tile=tile)
    method = "onnx" if onnx is not None else "network"
    return open_predictor(method, checkpoint, onnx, variant, device=device, precision=precision, max_disp=max_disp,
                          tile=tile, overrides=overrides)  # fmt: skip


def infer_command(
    left: Annotated[Optional[Path], typer.Argument(help="Left image, or a folder of left images.")] = None,
    right: Annotated[Optional[Path], typer.Argument(help="Right image, or a folder of right images.")] = None,
    out: Annotated[Path, typer.Option("-o", "--out", help="Output folder.")] = Path("out"),
    left_glob: Annotated[Optional[str], typer.Option("--left", help="Glob of left images (one '*').")] = None,
    right_glob: Annotated[Optional[str], typer.Option("--right", help="Glob of right images (one '*').")] = None,
    checkpoint: Annotated[Optional[Path], typer.Option(help="A ninet checkpoint (default: the bundled model).")] = None,
    onnx: Annotated[Path | None, typer.Option("--onnx", help="A `ninet export` ONNX file, run on onnxruntime (CPU).")] = None,
    variant: Annotated[Optional[str], typer.Option(help="Check the checkpoint is this variant (alone: untrained).")] = None,
    device: Device = "auto",
    precision: Precision = "auto",
    max_disp: Annotated[Optional[float], typer.Option(help="Mark predictions above this many px (> 0) invalid.")] = None,
    tile: Annotated[str, typer.Option(
        help="auto: run a pair too large for the memory in overlapping tiles; off: never (refuse it); HxW: tiles of that size.",
    )] = "auto",  # fmt: skip
    adapt: Annotated[int, typer.Option(
        help="Test-time adaptation: this many self-supervised steps (photometric + smoothness) on each pair before"
             " predicting it, from the loaded weights every time (0: off).", min=0,
    )] = 0,  # fmt: skip
    adapt_lr: Annotated[float, typer.Option(help="Adam's learning rate of --adapt.")] = 5e-5,
    set_: KeepWeightsSetOption = None,
) -> None:
    """Predict disparity (disp.npy/.png, disp_kitti.png), normals and confidence at the input's exact size.

    Everything is checked before the network runs (the images exist, the output folder can be
    written, the options); a bad pair in a folder batch is listed at the end, the others are written.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    from ninet.predict.batch import check_output_folder, find_pairs, infer_pairs

    pairs = find_pairs(left, right, left_glob, right_glob)
    check_output_folder(out, [name for name, _, _ in pairs])
    overrides = parse_assignments(set_) if set_ else None
    predictor = open_infer_predictor(checkpoint, onnx, variant, device, precision, max_disp, tile, overrides)
    if adapt:
        from ninet.train.pair_adaptation import AdaptingPredictor

        predictor = AdaptingPredictor(predictor, adapt, lr=adapt_lr)
    total_start = time.perf_counter()
    with Progress(TextColumn("inferring"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=err_console,
                  transient=True, disable=len(pairs) == 1 or not err_console.is_terminal) as bar:  # fmt: skip
        task = bar.add_task("infer", total=len(pairs))
        result = infer_pairs(predictor, pairs, out, note=lambda line: err_console.print(f"note: {line}", highlight=False),
                             done=lambda: bar.advance(task))  # fmt: skip
    done = len(result.seconds)
    if done:
        h, w = result.size
        where = out if len(pairs) == 1 else f"{out}/<name>/"
        console.print(f"{plural(done, 'pair')} at {w}×{h} → {where}: {', '.join(result.written)}", highlight=False)
        console.print(
            f"model {predictor.source} on {predictor.device} {predictor.precision}"
            f"{f' ({predictor.notice})' if predictor.notice else ''}: median {statistics.median(result.seconds):.3f} s/pair"
            f" (network), {(time.perf_counter() - total_start) / len(pairs):.3f} s/pair end to end",
            highlight=False,
        )
    if adapt and predictor.log.step_seconds:
        first, last = statistics.mean(predictor.log.first_loss), statistics.mean(predictor.log.last_loss)
        console.print(f"adapted {adapt} step{'s' if adapt > 1 else ''} per pair: median {predictor.log.median_step_seconds():.3f} s/step,"
                      f" self-supervised loss {first:.4f} → {last:.4f} (mean over pairs)", highlight=False)  # fmt: skip
    if result.failures:
        for line in result.failures:
            err_console.print(f"[bold red]error:[/] {escape(line)}", markup=True, highlight=False)
        raise DataError(f"{len(result.failures)} of {plural(len(pairs), 'pair')} failed (listed above); {done} written to {out}")
