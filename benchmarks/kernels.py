"""Fused C++ sampling kernels vs the reference PyTorch ops: median milliseconds, forward and forward+backward.

Shapes of lite arl-ndp (width 0.25: DCNv2 at 16 and 32 channels) at the training size (256×512, batch 4:
timed forward+backward) and the inference size (576×960, batch 1: timed forward under inference_mode).
``--precision bf16`` (default) runs as the fast path does: bf16 autocast, channels_last bf16 feature
maps, float32 offsets, masks, disparities and images.

    python benchmarks/kernels.py [-n 7] [--threads 2] [--precision bf16|fp32] [--only deform,propagate,warp]
"""

from __future__ import annotations

import argparse
import contextlib
import os
import statistics
import time
from collections.abc import Callable

#: (name, batch, height, width) of the two settings: training forward+backward, inference forward
SETTINGS = (("train 256×512 b4", "train", 4, 256, 512), ("infer 576×960 b1", "infer", 1, 576, 960))


def _median_ms(fn: Callable[[], None], repeats: int) -> float:
    fn()  # warm-up (and the first-use build)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def _cases(torch, batch: int, height: int, width: int, bf16: bool):
    """(label, inputs builder, reference fn, fused fn) at the sizes lite arl-ndp uses at scale 0."""
    from ninet.models import kernels
    from ninet.models import deform_conv, propagation, warp

    layout = torch.channels_last if bf16 else torch.contiguous_format
    feature_dtype = torch.bfloat16 if bf16 else torch.float32

    def deform_inputs(channels: int, h: int, w: int):
        x = torch.randn(batch, channels, h, w).to(feature_dtype).contiguous(memory_format=layout)
        offset = 2 * torch.randn(batch, 18, h, w)
        mask = 2 * torch.sigmoid(torch.randn(batch, 9, h, w))
        weight, bias = 0.1 * torch.randn(channels, channels, 3, 3), torch.zeros(channels)
        return x, offset, mask, weight, bias

    def propagate_inputs():
        d = 50 * torch.rand(batch, 1, height, width)
        c = torch.rand(batch, 1, height, width)
        out = torch.randn(batch, 24, height, width)
        offsets = out[:, :16].reshape(batch, 8, 2, height, width)  # a view, as the model slices it
        return d, c, torch.tanh(out[:, -8:]) / 0.5, offsets

    def warp_inputs():
        right = torch.rand(batch, 3, height, width).contiguous(memory_format=layout)
        return right, 40 * torch.rand(batch, 1, height, width)

    # deform1 runs at 1/2 of the stage's input, deform2 at 1/4 (DeformableHourglass at s = 0)
    for channels, div in ((16, 2), (32, 4)):
        h, w = height // div, width // div
        yield (
            f"deform C{channels} {h}×{w}",
            lambda c=channels, h=h, w=w: deform_inputs(c, h, w),
            deform_conv.deform_conv2d,
            kernels.deform_conv2d,
        )
    yield (
        f"propagate {height}×{width}",
        propagate_inputs,
        lambda d, c, a, o: propagation.propagate(d, c, a, o, "paper", 1e-6),
        lambda d, c, a, o: kernels.propagate(d, c, a, o, 1e-6),
    )
    yield f"warp C3 {height}×{width}", warp_inputs, warp.warp_right_to_left, kernels.warp_right_to_left


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", "--repeats", type=int, default=7, help="timed runs per case (default 7)")
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--precision", choices=("bf16", "fp32"), default="bf16")
    parser.add_argument("--only", default="deform,propagate,warp", help="comma-separated op names")
    args = parser.parse_args()

    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import torch

    from ninet.models import kernels

    torch.set_num_threads(args.threads)
    if not kernels.available():
        raise SystemExit(f"the fused kernels are unavailable: {kernels.reason()}")
    bf16 = args.precision == "bf16"
    wanted = args.only.split(",")
    os.environ[kernels.loader.ENV_SWITCH] = "0"  # the reference functions must not dispatch to the fused ops
    print(f"{args.precision}, {args.threads} thread(s), median of {args.repeats}; times in ms")
    print(f"{'setting':<18} {'op':<26} {'reference':>10} {'fused':>10} {'speed-up':>9}")
    for setting, mode, batch, height, width in SETTINGS:
        torch.manual_seed(0)
        for label, make_inputs, reference, fused in _cases(torch, batch, height, width, bf16):
            if label.split()[0] not in wanted:
                continue
            inputs = make_inputs()
            if mode == "train":
                inputs = [t.detach().requires_grad_(t.is_floating_point()) for t in inputs]

            def run(fn, inputs=inputs):
                amp = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
                if mode == "infer":
                    with torch.inference_mode(), amp:
                        fn(*inputs)
                    return
                with amp:
                    out = fn(*inputs)
                out.float().sum().backward()

            ref_ms = _median_ms(lambda: run(reference), args.repeats)
            fused_ms = _median_ms(lambda: run(fused), args.repeats)
            step = "fwd+bwd" if mode == "train" else "fwd"
            name = f"{label} {step}"
            print(f"{setting:<18} {name:<26} {ref_ms:>10.2f} {fused_ms:>10.2f} {ref_ms / fused_ms:>8.2f}×")


if __name__ == "__main__":
    main()
