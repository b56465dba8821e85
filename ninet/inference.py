"""Inference on user pairs: the bundled default model or any checkpoint, any image size, CPU or GPU.

The network pads to its multiple and crops back, so outputs always have the input's exact size.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from ninet.errors import CheckpointError, ConfigError, DataError

DEFAULT_WEIGHTS = "default.safetensors"


def default_checkpoint() -> Path:
    """Path of the bundled default model (lite arl-ndp trained on synthetic scenes)."""
    path = Path(str(resources.files("ninet.weights") / DEFAULT_WEIGHTS))
    if not path.is_file():
        raise CheckpointError(f"{path}: this installation has no bundled default model; pass --checkpoint")
    return path


@dataclass
class Prediction:
    """One pair's outputs at the input's size.

    Attributes:
        disparity: (H, W) float32, pixels (left view).
        normals: (H, W, 3) float32 unit disparity-space normals, or None.
        confidence: (H, W) float32 in (0, 1), or None.
        seconds: wall time of the network call (pre/post-processing excluded).
    """

    disparity: np.ndarray
    normals: np.ndarray | None
    confidence: np.ndarray | None
    seconds: float


def bundled_variant() -> tuple[str, str] | None:
    """(variant, width) of the bundled default model, read from its metadata; None if there is none."""
    from ninet.checkpoint import read_metadata

    try:
        meta = read_metadata(default_checkpoint())
    except CheckpointError:
        return None
    return meta["variant"], meta["config"]["width"]


class Predictor:
    """Loads a model once and predicts pairs: the fast path (bf16 autocast + channels_last on CPUs with
    native bf16, ``torch.inference_mode``, one thread per core) unless ``precision`` says otherwise.

    Args:
        checkpoint: a ninet ``.safetensors`` checkpoint; None → the bundled default model.
        variant: with no checkpoint, an untrained ``variant`` (for timing and tests) instead of the default.
        width: the untrained variant's width ("lite" or "full").
        device: "auto", "cpu", "cuda" or "cuda:N".
        precision: "auto" (bf16 where native, else fp32 with :attr:`notice` set), "fp32", "bf16" or "fp16" (CUDA).
        max_disp: predictions above this many pixels are marked invalid (0) in the outputs.
        threads: CPU threads (default: every usable core).
        compile_mode: None, or a ``torch.compile`` mode ("default", "reduce-overhead" = CUDA graphs, …).
    """

    def __init__(self, checkpoint: str | Path | None = None, variant: str | None = None, device: str = "auto",
                 precision: str = "auto", max_disp: float | None = None, width: str = "lite",
                 threads: int | None = None, compile_mode: str | None = None):  # fmt: skip
        from ninet.checkpoint import load_checkpoint
        from ninet.registry import create_model
        from ninet.runtime import configure_cpu
        from ninet.train.precision import memory_format, resolve_device, resolve_precision

        configure_cpu(threads)
        self.device = resolve_device(device)
        self.precision = resolve_precision(precision, self.device)
        self.notice = None
        if precision == "auto" and self.device.type == "cpu" and self.precision == "fp32":
            self.notice = "this CPU has no native bf16 (AMX / AVX512-BF16): running in fp32, expect ≈3× slower"
        if compile_mode == "reduce-overhead" and self.device.type != "cuda":
            raise ConfigError("--cuda-graphs needs --device cuda")
        if checkpoint is None and variant is not None:
            self.model, self.source = create_model(variant, width=width).eval(), f"untrained {variant} ({width})"
        else:
            path = Path(checkpoint) if checkpoint is not None else default_checkpoint()
            self.model, meta = load_checkpoint(path)
            self.source = str(path)
            if variant is not None and meta["variant"] != variant:
                raise CheckpointError(f"{path}: holds variant '{meta['variant']}', not the requested '{variant}'")
        self.memory_format = memory_format(self.precision, self.device)
        self.model = self.model.to(self.device, memory_format=self.memory_format).float()
        self.max_disp = max_disp
        self._forward = self.model
        if compile_mode is not None:
            self._forward = torch.compile(self.model, mode=None if compile_mode == "default" else compile_mode, dynamic=False)

    def predict(self, left: np.ndarray, right: np.ndarray) -> Prediction:
        """``left``, ``right``: (H, W, 3) uint8 RGB of the same size → :class:`Prediction`."""
        from ninet.train.precision import autocast

        if left.shape != right.shape:
            raise DataError(f"left and right views differ in size: {left.shape[1]}×{left.shape[0]} vs {right.shape[1]}×{right.shape[0]}")
        to_tensor = lambda a: (torch.from_numpy(np.ascontiguousarray(a)).permute(2, 0, 1)[None].float().div_(255)
                               .to(self.device).contiguous(memory_format=self.memory_format))  # fmt: skip
        l, r = to_tensor(left), to_tensor(right)
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)
        start = time.perf_counter()
        with torch.inference_mode(), autocast(self.precision, self.device):
            out = self._forward(l, r)
        disparity = out.disparity[0, 0].float().cpu().numpy()
        seconds = time.perf_counter() - start
        if self.max_disp is not None:
            disparity = np.where(disparity <= self.max_disp, disparity, 0).astype(np.float32)
        normals = out.normals[0].float().permute(1, 2, 0).cpu().numpy() if out.normals is not None else None
        confidence = out.confidence[0, 0].float().cpu().numpy() if out.confidence is not None else None
        return Prediction(disparity.astype(np.float32), normals, confidence, seconds)


def _atomic_save_npy(path: Path, array: np.ndarray) -> None:
    import io as stdio

    from ninet.io._files import write_bytes

    buffer = stdio.BytesIO()
    np.save(buffer, array)
    write_bytes(path, buffer.getvalue())


def write_prediction(out_dir: str | Path, prediction: Prediction, left: np.ndarray | None = None) -> dict[str, Path]:
    """Write ``disp.npy``, ``disp.png`` (colour + scale bar), ``disp_kitti.png`` (uint16 ×256), ``normals.npy``,
    ``normals.png``, ``confidence.npy`` into ``out_dir``; every file replaced atomically, nothing else touched."""
    from ninet import io, viz

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    written = {}
    _atomic_save_npy(out / "disp.npy", prediction.disparity)
    written["disp.npy"] = out / "disp.npy"
    written["disp.png"] = viz.save_png(out / "disp.png", viz.colorize_disparity(prediction.disparity))
    written["disp_kitti.png"] = io.write_kitti_disparity(out / "disp_kitti.png", prediction.disparity, prediction.disparity > 0)
    if prediction.normals is not None:
        _atomic_save_npy(out / "normals.npy", prediction.normals)
        written["normals.npy"] = out / "normals.npy"
        written["normals.png"] = viz.save_png(out / "normals.png", viz.colorize_normals(prediction.normals))
    if prediction.confidence is not None:
        _atomic_save_npy(out / "confidence.npy", prediction.confidence)
        written["confidence.npy"] = out / "confidence.npy"
    return written
