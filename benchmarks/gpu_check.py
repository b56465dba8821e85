"""The prepared GPU check (run by ``benchmarks/gpu.sh`` on a lent CUDA machine, one call).

1. Agreement: the bundled model on CUDA in fp32 / bf16 / fp16 against the same model on the CPU in
   fp32, on the real fixture pairs when present (``$NINET_FIXTURES`` or ``../shared/data``), else on
   rendered synthetic pairs: mean and max |Δd| in pixels.
2. Timing: full-width arl-ndp at 384×1248 (KITTI size) in each precision, eager, then ``torch.compile``
   and CUDA graphs (``reduce-overhead``) for the fastest precision. Goal from the speed issue: ≤ 20 ms
   on an H100.

Writes one JSON object (``--out``) and prints a line per measurement.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch


def fixture_pairs(limit: int = 4) -> list[tuple[str, np.ndarray, np.ndarray]]:
    from ninet import io

    root = Path(os.environ.get("NINET_FIXTURES", Path(__file__).resolve().parents[2] / "shared" / "data"))
    pairs = []
    for left in sorted((root / "kitti2015/training/image_2").glob("*_10.png"))[:2]:
        pairs.append((left.name, io.read_image(left), io.read_image(str(left).replace("image_2", "image_3"))))
    for left in sorted((root / "flyingthings3d/frames_cleanpass/TEST").rglob("left/*.png"))[:1]:
        pairs.append((left.name, io.read_image(left), io.read_image(str(left).replace("/left/", "/right/"))))
    if not pairs:
        from ninet.data.synth.scene import SynthConfig, render_scene

        for seed in range(limit):
            scene = render_scene(seed, SynthConfig.for_size(384, 1248))
            pairs.append((f"synthetic-{seed}", scene["left"], scene["right"]))
    return pairs[:limit]


def agreement(report: dict) -> None:
    from ninet.predict import open_predictor

    cpu = open_predictor("network", device="cpu", precision="fp32")
    for name, left, right in fixture_pairs():
        reference = cpu.predict(left, right).disparity
        for precision in ("fp32", "bf16", "fp16"):
            got = open_predictor("network", device="cuda", precision=precision).predict(left, right).disparity
            diff = np.abs(got - reference)
            row = {"pair": name, "precision": precision, "mean_abs_px": float(diff.mean()), "max_abs_px": float(diff.max())}
            report["agreement"].append(row)
            print(json.dumps(row), flush=True)


def timing(report: dict, size: tuple[int, int], repeats: int) -> None:
    from ninet.bench import run_bench

    runs = [("fp32", None), ("bf16", None), ("fp16", None), ("fp16", "default"), ("fp16", "reduce-overhead"), ("bf16", "reduce-overhead")]
    for precision, mode in runs:
        start = time.perf_counter()
        try:
            result, _ = run_bench("arl-ndp", "full", size, precision, "cuda", repeats=repeats, warmup=3, compile_mode=mode)
        except Exception as exc:  # a compile failure must not lose the other rows
            row = {"precision": precision, "compile": mode, "error": f"{type(exc).__name__}: {exc}"[:500]}
        else:
            row = {k: v for k, v in result.to_dict().items() if k != "machine"} | {"wall_s": time.perf_counter() - start}
            report["machine"] = result.machine
        report["timing"].append(row)
        print(json.dumps(row), flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    if not torch.cuda.is_available():
        raise SystemExit("no CUDA device: run this through the device tool")
    report = {"device": torch.cuda.get_device_name(0), "torch": torch.__version__, "cuda": torch.version.cuda,
              "agreement": [], "timing": []}  # fmt: skip
    for stage in (agreement, lambda r: timing(r, (384, 1248), args.repeats)):
        stage(report)
        args.out.write_text(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
