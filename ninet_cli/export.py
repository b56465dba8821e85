"""``ninet export [CKPT] -o model.onnx``: an fp32 ONNX file with dynamic size, checked against PyTorch."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from ninet.errors import OnnxError
from ninet.onnx_format import DEFAULT_OPSET, MAX_OPSET, MIN_OPSET
from ninet_cli._util import console

#: the check's pass mark, max |ONNX − PyTorch fp32| disparity on the sample pair (px). Rounding alone gives
#: up to ≈3e-3 px at isolated pixels (the network amplifies 1-ulp differences; PyTorch fp32 vs fp64 differs
#: by up to ≈6e-3 px on KITTI), a broken export 0.1 px and more (onnxruntime's approximate Sigmoid: 0.4–0.8 px).
DEFAULT_TOLERANCE = 1e-2


def export_command(
    output: Annotated[Path, typer.Option("-o", "--output", help="The .onnx file to write (replaced atomically).")],
    checkpoint: Annotated[Path | None, typer.Argument(help="A ninet checkpoint (default: the bundled model).")] = None,
    opset: Annotated[int, typer.Option(help=f"ONNX opset ({MIN_OPSET}…{MAX_OPSET}).")] = DEFAULT_OPSET,
    check: Annotated[
        bool, typer.Option("--check/--no-check", help="Compare onnxruntime with PyTorch fp32 on a sample pair.")
    ] = True,
    tolerance: Annotated[
        float, typer.Option(help="Largest disparity difference (px) the check accepts.")
    ] = DEFAULT_TOLERANCE,
) -> None:
    """Export to ONNX (fp32, dynamic batch/height/width; inputs padded to a multiple of 64) for `ninet infer --onnx`.

    The export is fp32 on the CPU by definition and checked against PyTorch fp32 on the CPU, so it
    takes no --device or --precision.
    """
    from ninet.export import export_onnx

    if not tolerance > 0:
        raise OnnxError(f"--tolerance {tolerance}: must be a positive number of pixels")
    result = export_onnx(checkpoint, output, opset)
    meta = result["metadata"]
    console.print(
        f"{output}: {meta['variant']} ({meta['width']}) from {meta['source_checkpoint']}, opset {opset},"
        f" outputs {meta['outputs']}, {result['bytes'] / 1e6:.1f} MB, exported in {result['seconds']:.1f} s"
    )
    if not check:
        return
    from ninet.predict.onnx import compare_with_pytorch

    report = compare_with_pytorch(output, checkpoint)
    h, w = report["size"]
    others = ", ".join(f"{key} {report[key]:.1e}" for key in ("normals", "confidence") if report[key] is not None)
    console.print(
        f"check on a {w}×{h} synthetic pair: max |Δ disparity| {report['disparity_px']:.2e} px"
        f" (99.9th percentile {report['disparity_p999_px']:.1e})"
        + (f", max |Δ| {others}" if others else "")
        + f"; onnxruntime {report['onnx_s']:.3f} s, PyTorch fp32 {report['torch_s']:.3f} s"
    )
    if report["disparity_px"] > tolerance:
        raise OnnxError(
            f"{output}: onnxruntime disparity differs from PyTorch fp32 by {report['disparity_px']:.2e} px"
            f" (> {tolerance:g} px); the file is kept, inspect it or re-export with --no-check"
        )
