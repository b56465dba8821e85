"""Forward latency and peak memory of lite/full baseline and arl-ndp at 576×960, fp32, on this CPU.

Each configuration runs in its own process so that its peak RSS is its own.

    python benchmarks/forward_latency.py [--size 576x960] [--repeats 5] [--json]

This is the record for the model-zoo issue (speed work comes later, with ``ninet bench``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import statistics
import subprocess
import sys
import time

CONFIGS = [("baseline", "lite"), ("arl-ndp", "lite"), ("baseline", "full"), ("arl-ndp", "full")]


def measure(variant: str, width: str, height: int, width_px: int, repeats: int) -> dict:
    import torch

    import ninet
    from ninet.complexity import count_parameters, forward_gflops

    torch.set_num_threads(os.cpu_count() or 1)
    torch.manual_seed(0)
    model = ninet.create_model(variant, width=width).eval()
    left, right = torch.rand(1, 3, height, width_px), torch.rand(1, 3, height, width_px)
    rss_model_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    times = []
    with torch.inference_mode():
        model(left, right)  # warm-up
        for _ in range(repeats):
            start = time.perf_counter()
            model(left, right)
            times.append(time.perf_counter() - start)
    gflops = forward_gflops(model.config, height, width_px)
    median = statistics.median(times)
    return {
        "variant": variant,
        "width": width,
        "size": [height, width_px],
        "precision": "fp32",
        "params": count_parameters(model),
        "median_s": median,
        "min_s": min(times),
        "max_s": max(times),
        "repeats": repeats,
        "gflops": gflops,
        "achieved_gflops_per_s": gflops / median,
        "rss_after_model_mb": rss_model_mb,
        "peak_rss_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", default="576x960")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--one", nargs=2, metavar=("VARIANT", "WIDTH"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    height, width_px = (int(v) for v in args.size.lower().split("x"))
    if args.one:
        print(json.dumps(measure(*args.one, height, width_px, args.repeats)))
        return
    rows = []
    for variant, width in CONFIGS:
        out = subprocess.check_output(
            [sys.executable, __file__, "--one", variant, width, "--size", args.size, "--repeats", str(args.repeats)], text=True
        )
        rows.append(json.loads(out.strip().splitlines()[-1]))
    machine = {"cpu": platform.processor() or platform.machine(), "cores": os.cpu_count(), "python": platform.python_version()}
    if args.json:
        print(json.dumps({"machine": machine, "results": rows}, indent=2))
        return
    print(f"forward pass, fp32, batch 1, {args.size}, torch threads = {machine['cores']}, {args.repeats} runs after 1 warm-up")
    print(f"{'variant':10} {'width':5} {'params':>9} {'GFLOPs':>8} {'median s':>9} {'min-max s':>13} {'GFLOP/s':>8} {'peak RSS MB':>12}")
    for r in rows:
        print(
            f"{r['variant']:10} {r['width']:5} {r['params'] / 1e6:8.2f}M {r['gflops']:8.1f} {r['median_s']:9.3f}"
            f" {r['min_s']:6.3f}-{r['max_s']:6.3f} {r['achieved_gflops_per_s']:8.0f} {r['peak_rss_mb']:12.0f}"
        )


if __name__ == "__main__":
    main()
