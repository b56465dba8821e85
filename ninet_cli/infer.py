"""``ninet infer LEFT RIGHT -o OUT``: disparity, normals and confidence for one pair, two folders, or two globs."""

from __future__ import annotations

import statistics
import time
from pathlib import Path
from typing import Annotated, Optional

import typer
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

from ninet.data.folder import glob_by_key, images_by_stem
from ninet.errors import DataError, OnnxError
from ninet.inference import Predictor, write_prediction
from ninet.onnx_runtime import OnnxPredictor
from ninet_cli._util import console, err_console


def find_pairs(left: Optional[Path], right: Optional[Path], left_glob: Optional[str], right_glob: Optional[str]) -> list[tuple[str, Path, Path]]:
    """``[(name, left, right)]``; name "" for a single pair (outputs go straight into OUT)."""
    if left_glob or right_glob:
        if not (left_glob and right_glob):
            raise DataError("give both --left GLOB and --right GLOB")
        lefts, rights = glob_by_key(left_glob), glob_by_key(right_glob)
    elif left is None or right is None:
        raise DataError("give LEFT and RIGHT (two images or two folders), or --left GLOB --right GLOB")
    elif left.is_dir() and right.is_dir():
        lefts, rights = images_by_stem(left), images_by_stem(right)
    else:
        for path in (left, right):
            if not path.exists():
                raise DataError(f"{path}: no such file")
        return [("", left, right)]
    missing = sorted(set(lefts) - set(rights))
    if missing:
        raise DataError(f"{lefts[missing[0]]}: no matching right image ({len(missing)} left images unmatched)")
    if not lefts:
        raise DataError(f"no images matched {left_glob or left}")
    return [(key, lefts[key], rights[key]) for key in lefts]


def check_onnx_options(onnx: Path, checkpoint: Path | None, device: str, precision: str) -> None:
    """Refuse the options that do not apply to ``--onnx`` (before any file is read)."""
    if checkpoint is not None:
        raise OnnxError(f"{onnx}: --onnx and --checkpoint are mutually exclusive (the ONNX file holds the weights)")
    if device not in ("auto", "cpu"):
        raise OnnxError(f"{onnx}: --onnx runs on onnxruntime's CPU provider; --device {device} is not available")
    if precision not in ("auto", "fp32"):
        raise OnnxError(f"{onnx}: the ONNX export is fp32; --precision {precision} is not available")


def onnx_predictor(onnx: Path, variant: str | None, max_disp: float | None) -> OnnxPredictor:
    """An :class:`OnnxPredictor` for ``--onnx``; ``--variant`` checks the file's variant."""
    predictor = OnnxPredictor(onnx, max_disp)
    if variant is not None and predictor.variant != variant:
        raise OnnxError(f"{onnx}: holds variant '{predictor.variant}', not the requested '{variant}'")
    return predictor


def infer_command(
    left: Annotated[Optional[Path], typer.Argument(help="Left image, or a folder of left images.")] = None,
    right: Annotated[Optional[Path], typer.Argument(help="Right image, or a folder of right images.")] = None,
    out: Annotated[Path, typer.Option("-o", "--out", help="Output folder.")] = Path("out"),
    left_glob: Annotated[Optional[str], typer.Option("--left", help="Glob of left images (one '*').")] = None,
    right_glob: Annotated[Optional[str], typer.Option("--right", help="Glob of right images (one '*').")] = None,
    checkpoint: Annotated[Optional[Path], typer.Option(help="A ninet checkpoint (default: the bundled model).")] = None,
    onnx: Annotated[Path | None, typer.Option("--onnx", help="A `ninet export` ONNX file, run on onnxruntime (CPU).")] = None,
    variant: Annotated[Optional[str], typer.Option(help="Check the checkpoint is this variant (alone: untrained).")] = None,
    device: Annotated[str, typer.Option(help="auto | cpu | cuda.")] = "auto",
    precision: Annotated[str, typer.Option(help="auto | fp32 | bf16 | fp16.")] = "auto",
    max_disp: Annotated[Optional[float], typer.Option(help="Mark predictions above this many px invalid.")] = None,
) -> None:
    """Predict disparity (disp.npy/.png, disp_kitti.png), normals and confidence at the input's exact size."""
    from ninet import io

    if onnx is not None:
        check_onnx_options(onnx, checkpoint, device, precision)
    pairs = find_pairs(left, right, left_glob, right_glob)
    if onnx is not None:
        predictor = onnx_predictor(onnx, variant, max_disp)
    else:
        predictor = Predictor(checkpoint, variant, device, precision, max_disp)
        if predictor.notice:
            err_console.print(f"note: {predictor.notice}")
    seconds, total_start = [], time.perf_counter()
    with Progress(TextColumn("inferring"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(), console=err_console,
                  disable=len(pairs) == 1) as bar:  # fmt: skip
        task = bar.add_task("infer", total=len(pairs))
        for name, left_path, right_path in pairs:
            left_image, right_image = io.read_image(left_path), io.read_image(right_path)
            if left_image.shape != right_image.shape:
                raise DataError(f"{right_path}: {right_image.shape[1]}×{right_image.shape[0]}, but the left view {left_path} is {left_image.shape[1]}×{left_image.shape[0]}")
            prediction = predictor.predict(left_image, right_image)
            written = write_prediction(out / name if name else out, prediction, left_image)
            seconds.append(prediction.seconds)
            bar.advance(task)
    h, w = prediction.disparity.shape
    where = out if len(pairs) == 1 else f"{out}/<name>/"
    console.print(f"{len(pairs)} pair(s) at {w}×{h} → {where}: {', '.join(written)}")
    console.print(
        f"model {predictor.source} on {predictor.device} {predictor.precision}: median {statistics.median(seconds):.3f} s/pair"
        f" (network), {(time.perf_counter() - total_start) / len(pairs):.3f} s/pair end to end"
    )
