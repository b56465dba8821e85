"""``ninet demo``: the whole chain on a generated sample pair — infer, point cloud, rendered preview."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from ninet_cli._util import Device, Precision, console, print_json


def demo_command(
    out: Annotated[Path, typer.Option("-o", "--out", help="Output folder.")] = Path("demo"),
    checkpoint: Annotated[Optional[Path], typer.Option(help="A checkpoint instead of the bundled model.")] = None,
    device: Device = "auto",
    precision: Precision = "auto",
    json_output: Annotated[bool, typer.Option("--json", help="Print the result as JSON.")] = False,
) -> None:
    """Render a synthetic pair with exact ground truth, infer it, build and render its point cloud."""
    from ninet.demo import run_demo

    start = time.perf_counter()
    result = run_demo(out, checkpoint, device, precision)
    result["timings"]["total_s"] = time.perf_counter() - start
    if json_output:
        print_json(result)
        return
    m, c, t = result["metrics"], result["cloud"], result["timings"]
    console.print(f"model {result['model']} on {result['device']} {result['precision']}")
    console.print(f"disparity vs exact ground truth: EPE {m['epe']:.2f} px, bad-3 {m['bad3']:.1f} %")
    console.print(f"point cloud: {c['points']:,} points, depth {c['depth_min']:.2f}–{c['depth_max']:.2f} m")
    for name in ("panel.png", "disp.png", "normals.png", "preview.png", "cloud.ply"):
        console.print(f"  {name:12} {result['paths'][name]}")
    console.print(f"network {t['network_s']:.2f} s, point cloud + preview {t['point_cloud_s']:.2f} s, total {t['total_s']:.1f} s")
