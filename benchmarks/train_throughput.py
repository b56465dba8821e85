"""Training throughput: samples/s of full training steps (forward, loss, backward, Adam) at 256×512, batch 4.

    python benchmarks/train_throughput.py [--steps 8] [--json]

Lite baseline and lite arl-ndp, fp32 NCHW and bf16 autocast + channels_last, on pre-generated
synthetic batches (data generation excluded; see synth_speed.py), each configuration in its own process.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

CONFIGS = [("baseline", "fp32"), ("baseline", "bf16"), ("arl-ndp", "fp32"), ("arl-ndp", "bf16")]


def measure(variant: str, precision: str, steps: int, height: int, width: int, batch: int) -> dict:
    import torch

    from ninet.data.sample import collate
    from ninet.data.synth.dataset import SyntheticDataset
    from ninet.train.losses import NINetLoss
    from ninet.registry import create_model
    from ninet.runtime import autocast, configure_cpu, memory_format

    configure_cpu()  # every core, tuned malloc: as the trainer runs
    torch.manual_seed(0)
    device = torch.device("cpu")
    fmt = memory_format(precision, device)
    model = create_model(variant).to(memory_format=fmt).train()
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)
    loss_fn = NINetLoss()
    data = SyntheticDataset(batch, height, width)
    batch_data = collate([data[i] for i in range(batch)])
    left = batch_data.left.contiguous(memory_format=fmt)
    right = batch_data.right.contiguous(memory_format=fmt)
    times = []
    for i in range(steps + 2):
        start = time.perf_counter()
        with autocast(precision, device):
            out = model(left, right)
        loss = loss_fn(out, batch_data).total
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        if i >= 2:  # two warm-up steps
            times.append(time.perf_counter() - start)
    median = statistics.median(times)
    return {"variant": variant, "width": "lite", "precision": precision, "size": [height, width], "batch": batch,
            "median_step_s": median, "min_step_s": min(times), "max_step_s": max(times), "samples_per_s": batch / median,
            "steps": steps}  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=8)
    parser.add_argument("--size", default="256x512")
    parser.add_argument("--batch", type=int, default=4)
    parser.add_argument("--json", action="store_true")
    parser.add_argument("--one", nargs=2, help=argparse.SUPPRESS)
    args = parser.parse_args()
    height, width = (int(v) for v in args.size.split("x"))
    if args.one:
        print(json.dumps(measure(*args.one, args.steps, height, width, args.batch)))
        return
    rows = []
    for variant, precision in CONFIGS:
        cmd = [sys.executable, __file__, "--one", variant, precision, "--steps", str(args.steps), "--size", args.size, "--batch", str(args.batch)]
        rows.append(json.loads(subprocess.check_output(cmd, text=True).strip().splitlines()[-1]))
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    print(f"training step (fwd + loss + bwd + Adam), lite, batch {args.batch}, {args.size}, {os.cpu_count()} threads, median of {args.steps}")
    print(f"{'variant':10} {'precision':9} {'median s':>9} {'min-max s':>13} {'samples/s':>10}")
    for r in rows:
        print(f"{r['variant']:10} {r['precision']:9} {r['median_step_s']:9.3f} {r['min_step_s']:6.3f}-{r['max_step_s']:6.3f} {r['samples_per_s']:10.2f}")
    by = {(r["variant"], r["precision"]): r["samples_per_s"] for r in rows}
    for variant in ("baseline", "arl-ndp"):
        print(f"{variant}: bf16/fp32 = {by[(variant, 'bf16')] / by[(variant, 'fp32')]:.2f}x")


if __name__ == "__main__":
    main()
