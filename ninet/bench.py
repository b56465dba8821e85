"""``ninet bench``: end-to-end inference latency, throughput, peak memory and % of the machine's measured peak.

Every number comes from this process on this machine: the peak is a large convolution in the same
precision, layout and thread count, timed in the same run, so "% of peak" compares like with like.
"""

from __future__ import annotations

import platform
import resource
import statistics
import time
from dataclasses import asdict, dataclass, field
from typing import Any

import torch

from ninet.errors import ConfigError

#: the peak probe: a 3×3 convolution 256 → 256 channels on a 1×256×96×160 map (≈ 36 GFLOP per call)
PEAK_SHAPE = (1, 256, 96, 160)


@dataclass
class BenchResult:
    """One ``ninet bench`` measurement. Times in seconds, memory in MB (10^6 bytes), rates in GFLOP/s."""

    variant: str
    width: str
    weights: str
    size: tuple[int, int]
    precision: str
    device: str
    threads: int
    repeats: int
    median_s: float
    min_s: float
    max_s: float
    p25_s: float
    p75_s: float
    network_median_s: float
    pairs_per_s: float
    peak_mem_mb: float
    activation_mem_mb: float
    model_gflops: float
    gflops: float
    peak_gflops: float
    percent_of_peak: float
    machine: dict[str, Any] = field(default_factory=dict)
    compiled: str = "no"
    notice: str | None = None

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def machine_description(device: torch.device) -> dict[str, Any]:
    """CPU model / GPU name, core count, torch version: what a benchmark row must name."""
    info: dict[str, Any] = {"torch": torch.__version__, "python": platform.python_version()}
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        info["cpu"] = names[0] if names else platform.processor()
    except OSError:
        info["cpu"] = platform.processor()
    from ninet.runtime import usable_cores

    info["cores"] = usable_cores()
    if device.type == "cuda":
        info["gpu"] = torch.cuda.get_device_name(device)
        info["cuda"] = torch.version.cuda
    return info


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def measure_peak_gflops(precision: str, device: torch.device, repeats: int = 5) -> float:
    """GFLOP/s of a large 3×3 convolution in ``precision`` (channels_last where the fast path uses it)."""
    from ninet.runtime import autocast, memory_format

    fmt = memory_format(precision, device)
    x = torch.randn(*PEAK_SHAPE, device=device).contiguous(memory_format=fmt)
    conv = torch.nn.Conv2d(PEAK_SHAPE[1], PEAK_SHAPE[1], 3, padding=1, bias=False).to(device, memory_format=fmt)
    flops = 2 * PEAK_SHAPE[1] * PEAK_SHAPE[1] * 9 * PEAK_SHAPE[0] * PEAK_SHAPE[2] * PEAK_SHAPE[3]
    times = []
    with torch.inference_mode(), autocast(precision, device):
        for i in range(repeats + 1):
            _sync(device)
            start = time.perf_counter()
            conv(x)
            _sync(device)
            if i:  # the first call is warm-up (oneDNN primitive creation)
                times.append(time.perf_counter() - start)
    return flops / statistics.median(times) / 1e9


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 / 1e6  # Linux reports KiB


def _bench_pair(height: int, width: int, seed: int = 0):
    """A rendered synthetic pair (realistic structure for the sampling stages), uint8 (H, W, 3) each."""
    from ninet.data.synth.scene import SynthConfig, render_scene

    scene = render_scene(seed, SynthConfig.for_size(height, width))
    return scene["left"], scene["right"]


def _quantile(values: list[float], q: float) -> float:
    ordered = sorted(values)
    pos = q * (len(ordered) - 1)
    low = int(pos)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (pos - low)


def run_bench(
    variant: str = "arl-ndp",
    width: str = "lite",
    size: tuple[int, int] = (576, 960),
    precision: str = "auto",
    device: str = "auto",
    repeats: int = 10,
    warmup: int = 2,
    checkpoint: str | None = None,
    threads: int | None = None,
    compile_mode: str | None = None,
    profile: bool = False,
    progress=None,
    overrides: dict[str, Any] | None = None,
) -> tuple[BenchResult, list[dict[str, Any]] | None]:
    """Time ``NetworkPredictor.predict`` (uint8 arrays in, NumPy disparity/normals/confidence out) ``repeats`` times.

    Args:
        variant, width: the model; the bundled weights are used when they match, else an untrained model
            of that config (same cost). ``checkpoint`` overrides both.
        size: (H, W) of the pair. precision: "auto" | "fp32" | "bf16" | "fp16". device: "auto" | "cpu" | "cuda".
        compile_mode: None, "default" or "reduce-overhead" (CUDA graphs) for ``torch.compile``.
        profile: also return the top operators of one extra profiled call.
        progress: optional callable(done, total) for a progress bar.
        overrides: config fields that keep the weights (``--set``, e.g. ``window_match_steps``), for a
            checkpoint or the bundled model; the result's ``weights`` names them.

    Raises:
        ConfigError: bad repeats/warmup/size, an unknown device or precision, ``threads`` < 1, no CUDA.
        DataError: the pair would not fit the available memory (bench never tiles).

    Returns:
        (:class:`BenchResult`, profile rows or None).
    """
    from ninet.checkpoint import describe_options
    from ninet.models.complexity import forward_gflops
    from ninet.predict import NetworkPredictor, bundled_variant
    from ninet.registry import get_config

    if repeats < 1 or warmup < 0:
        raise ConfigError(f"--repeats must be ≥ 1 and --warmup ≥ 0 (got {repeats}, {warmup})")
    height, width_px = size
    if height < 32 or width_px < 32:
        raise ConfigError(f"--size {height}x{width_px}: both sides must be at least 32 pixels")
    config = get_config(variant, width=width)
    # never tiled: a pair that does not fit is refused (DataError) rather than timed as something else
    options = {"device": device, "precision": precision, "threads": threads, "compile_mode": compile_mode, "tile": "off"}
    if checkpoint is not None:
        weights, predictor = str(checkpoint), NetworkPredictor.from_checkpoint(checkpoint, overrides=overrides, **options)
    elif bundled_variant() == (config.name, config.width):
        weights, predictor = "bundled default", NetworkPredictor.from_checkpoint(None, overrides=overrides, **options)
    elif overrides:
        raise ConfigError(f"--set {', '.join(overrides)}: sets a checkpoint's options; {variant} {width} has no weights here")
    else:
        weights, predictor = "untrained", NetworkPredictor.untrained(variant, width=width, **options)
    if overrides:
        weights += f" with {describe_options(overrides)}"
    config = predictor.model.config
    predictor.plan(height, width_px)  # the size guard, before the pair is even rendered
    left, right = _bench_pair(height, width_px)
    dev = predictor.device
    if dev.type == "cuda":
        torch.cuda.reset_peak_memory_stats(dev)
    rss_before = _rss_mb()
    total, wall, network = warmup + repeats, [], []
    for i in range(total):
        _sync(dev)
        start = time.perf_counter()
        prediction = predictor.predict(left, right)
        _sync(dev)
        if i >= warmup:
            wall.append(time.perf_counter() - start)
            network.append(prediction.seconds)
        if progress is not None:
            progress(i + 1, total)
    if dev.type == "cuda":
        peak_mem = torch.cuda.max_memory_allocated(dev) / 1e6
        activation = peak_mem
    else:
        peak_mem = _rss_mb()
        activation = max(0.0, peak_mem - rss_before)
    rows = _profile(predictor, left, right) if profile else None
    peak = measure_peak_gflops(predictor.precision, dev)
    median = statistics.median(wall)
    model_gflops = forward_gflops(config, height, width_px)
    result = BenchResult(
        variant=config.name, width=config.width, weights=weights, size=(height, width_px),
        precision=predictor.precision, device=str(dev), threads=torch.get_num_threads(), repeats=repeats,
        median_s=median, min_s=min(wall), max_s=max(wall), p25_s=_quantile(wall, 0.25), p75_s=_quantile(wall, 0.75),
        network_median_s=statistics.median(network), pairs_per_s=1.0 / median,
        peak_mem_mb=peak_mem, activation_mem_mb=activation, model_gflops=model_gflops,
        gflops=model_gflops / median, peak_gflops=peak, percent_of_peak=100.0 * model_gflops / median / peak,
        machine=machine_description(dev), compiled=compile_mode or "no", notice=predictor.notice,
    )  # fmt: skip
    return result, rows


def _profile(predictor, left, right, limit: int = 15) -> list[dict[str, Any]]:
    """Top operators of one ``predict`` call by self time (torch.profiler)."""
    from torch.profiler import ProfilerActivity, profile

    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if predictor.device.type == "cuda" else [])
    with profile(activities=activities) as prof:
        predictor.predict(left, right)
    events = sorted(prof.key_averages(), key=lambda e: e.self_cpu_time_total, reverse=True)
    total = sum(e.self_cpu_time_total for e in events) or 1.0
    return [
        {"op": e.key, "calls": e.count, "self_ms": e.self_cpu_time_total / 1e3,
         "percent": 100.0 * e.self_cpu_time_total / total}  # fmt: skip
        for e in events[:limit]
    ]
