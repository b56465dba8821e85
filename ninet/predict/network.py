"""The network backend: a ninet model on PyTorch, any image size, CPU or GPU; and the bundled default model.

The network pads to its multiple and crops back, so outputs always have the input's exact size. A pair
whose forward pass would not fit the memory runs in tiles (:mod:`ninet.predict.tiling`).
"""

from __future__ import annotations

import time
from typing import Any
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from ninet.errors import CheckpointError, ConfigError
from ninet.geometry import rescale_normals
from ninet.io.prediction import Prediction
from ninet.predict.base import check_max_disp, check_pair
from ninet.predict.tiling import TilePlan, parse_tile, plan_tiles, run_tiled

#: the bundled default model, inside the ``ninet.weights`` package
DEFAULT_WEIGHTS = "default.safetensors"


def default_checkpoint() -> Path:
    """Path of the bundled default model (lite arl-ndp trained on synthetic scenes).

    Raises:
        CheckpointError: this installation has none (asks for ``--checkpoint``).
    """
    path = Path(str(resources.files("ninet.weights") / DEFAULT_WEIGHTS))
    if not path.is_file():
        raise CheckpointError(f"{path}: this installation has no bundled default model; pass --checkpoint")
    return path


def bundled_variant() -> tuple[str, str] | None:
    """(variant, width) of the bundled default model, read from its metadata; None if there is none."""
    from ninet.checkpoint import read_metadata

    try:
        meta = read_metadata(default_checkpoint())
    except CheckpointError:
        return None
    return meta["variant"], meta["config"]["width"]


def describe_checkpoint(path: Path, meta: dict) -> str:
    """``"PATH (variant V, width W)"``: a checkpoint as reports name it."""
    width = meta.get("config", {}).get("width")
    return f"{path} (variant {meta.get('variant', '?')}" + (f", width {width}" if width is not None else "") + ")"


class NetworkPredictor:
    """A model loaded once, predicting pairs: the fast path (bf16 autocast + channels_last on CPUs with
    native bf16, ``torch.inference_mode``, one thread per core) unless ``precision`` says otherwise.

    Build one with :meth:`from_checkpoint` (a checkpoint, or the bundled default model) or
    :meth:`untrained` (random weights of a variant, for timing and tests); the constructor takes a model.

    Args:
        model: a ninet model (its ``forward(left, right)`` returns the network's outputs).
        source: what the model is, for reports.
        device: "auto", "cpu", "cuda" or "cuda:N".
        precision: "auto" (bf16 where native, else fp32 with :attr:`notice` set), "fp32", "bf16" or "fp16" (CUDA).
        max_disp: predictions above this many pixels (> 0) are marked invalid (0) in the outputs.
        threads: CPU threads (default: every usable core).
        compile_mode: None, or a ``torch.compile`` mode ("default", "reduce-overhead" = CUDA graphs, …).
        tile: "auto" (tile a pair only when its forward pass would not fit the available memory), "off"
            (never; refuse such a pair) or (H, W) / "HxW" tile cores (:mod:`ninet.predict.tiling`).

    Raises:
        ConfigError: an unknown device or precision name, no CUDA for a CUDA device, fp16 on CPU, CUDA
            graphs off CUDA, ``threads`` < 1, ``max_disp`` ≤ 0, a bad ``tile``.
    """

    def __init__(self, model: torch.nn.Module, source: str, device: str = "auto", precision: str = "auto",
                 max_disp: float | None = None, threads: int | None = None, compile_mode: str | None = None,
                 tile: str | tuple[int, int] = "auto"):  # fmt: skip
        from ninet.runtime import configure_cpu, memory_format, resolve_device, resolve_precision

        self.max_disp = check_max_disp(max_disp)
        self.tile = parse_tile(tile)
        configure_cpu(threads)
        self.device = resolve_device(device)
        self.precision = resolve_precision(precision, self.device)
        self.notice = None
        if precision == "auto" and self.device.type == "cpu" and self.precision == "fp32":
            self.notice = "no native bf16 on this CPU (AMX-BF16 / AVX512-BF16): fp32, the faster choice here"
        if compile_mode == "reduce-overhead" and self.device.type != "cuda":
            raise ConfigError("--cuda-graphs needs --device cuda")
        self.source = source
        self.memory_format = memory_format(self.precision, self.device)
        self.model = model.to(self.device, memory_format=self.memory_format).float()
        if self.device.type == "cpu":
            from ninet.models import kernels

            kernels.available()  # a first build of the fused kernels (once per machine) here, not inside a timed forward
        self._forward = self.model
        if compile_mode is not None:
            self._forward = torch.compile(self.model, mode=None if compile_mode == "default" else compile_mode, dynamic=False)

    @classmethod
    def from_checkpoint(cls, checkpoint: str | Path | None = None, variant: str | None = None,
                        overrides: dict[str, Any] | None = None, **options) -> "NetworkPredictor":  # fmt: skip
        """The model of a ninet ``.safetensors`` checkpoint (None: the bundled default model).

        Args:
            checkpoint: the file, or None.
            variant: if given, the checkpoint must hold this variant.
            overrides: config fields that keep the weights, e.g. ``{"window_match_steps": "1,1,1,1"}``
                (faster, the default model's v12 path) or ``propagation_iterations``; named in the source.
            **options: the constructor's ``device``, ``precision``, ``max_disp``, ``threads``, ``compile_mode``, ``tile``.

        Raises:
            CheckpointError: no such checkpoint (or no bundled default), one the loader rejects, another variant.
        """
        from ninet.checkpoint import describe_options, load_checkpoint

        path = Path(checkpoint) if checkpoint is not None else default_checkpoint()
        model, meta = load_checkpoint(path, **(overrides or {}))
        if variant is not None and meta["variant"] != variant:
            raise CheckpointError(f"{path}: holds variant '{meta['variant']}', not the requested '{variant}'")
        source = describe_checkpoint(path, meta)
        if overrides:
            source += f" with {describe_options(overrides)}"
        return cls(model, source, **options)

    @property
    def normal_sigma(self) -> float:
        """The model's ``disparity_normal_sigma`` (px; 0: its normals are the normal branch's)."""
        return float(self.model.config.disparity_normal_sigma)

    @classmethod
    def untrained(cls, variant: str, width: str | float = "lite", **options) -> "NetworkPredictor":
        """Random weights of ``variant`` at ``width`` (same cost as trained ones: for timing and tests).

        Raises:
            UnknownVariantError: ``variant`` is not registered (lists the known ones).
        """
        from ninet.registry import create_model

        return cls(create_model(variant, width=width).eval(), f"untrained {variant} ({width})", **options)

    def plan(self, height: int, width: int) -> TilePlan:
        """How an H×W pair runs here: whole, or in tiles when it would not fit (``tile``).

        Raises:
            DataError: the pair cannot fit even in tiles (or with ``tile="off"``): names the size, the
                estimate and the available memory, and how to downscale.
        """
        from ninet.predict.memory import available_bytes

        config = self.model.config
        return plan_tiles(height, width, self.tile, config.width_multiplier, config.max_disp, available_bytes(self.device),
                          band_radius=config.band_sgm_radius)  # fmt: skip

    def predict(self, left: np.ndarray, right: np.ndarray) -> Prediction:
        """``left``, ``right``: (H, W, 3) uint8, or float in [0, 1], RGB of the same size → :class:`Prediction`.

        Returns the disparity (H, W) float32 px (0 above ``max_disp``), normals (H, W, 3) and confidence
        (H, W) where the variant has them; ``seconds`` is the network call alone (device synchronised),
        summed over the tiles of a tiled pair (:meth:`plan`).

        Raises:
            DataError: the views differ in size, or the pair does not fit the memory (:meth:`plan`).
        """
        height, width = check_pair(left, right)
        plan = self.plan(height, width)
        prediction = run_tiled(self._predict_whole, left, right, plan.tiles) if plan.tiled else self._predict_whole(left, right)
        if self.max_disp is not None:
            prediction.disparity = np.where(prediction.disparity <= self.max_disp, prediction.disparity, 0).astype(np.float32)
        return prediction

    def _predict_whole(self, left: np.ndarray, right: np.ndarray) -> Prediction:
        """One forward pass on the whole (H, W, 3) pair → its :class:`Prediction` (no ``max_disp`` cut)."""
        from ninet.runtime import autocast

        l, r = self._to_tensor(left), self._to_tensor(right)
        self.synchronize()
        start = time.perf_counter()
        with torch.inference_mode(), autocast(self.precision, self.device):
            out = self._forward(l, r)
        disparity = out.disparity[0, 0].float().cpu().numpy()
        seconds = time.perf_counter() - start
        normals = None
        if out.normals is not None:  # the network's kernel gain → true-derivative normals, as every Prediction holds
            normals = rescale_normals(out.normals[0].float(), out.normal_gain, 1.0, axis=0).permute(1, 2, 0).cpu().numpy()
        confidence = out.confidence[0, 0].float().cpu().numpy() if out.confidence is not None else None
        return Prediction(disparity.astype(np.float32), normals, confidence, seconds)

    def synchronize(self) -> None:
        """Wait for the device (a no-op on CPU): what a timer around :meth:`predict` calls first."""
        if self.device.type == "cuda":
            torch.cuda.synchronize(self.device)

    def _to_tensor(self, image: np.ndarray) -> torch.Tensor:
        """(H, W, 3) uint8 (divided by 255 here) or float in [0, 1] → (1, 3, H, W) float32 on the device."""
        tensor = torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1)[None].float()
        if image.dtype == np.uint8:
            tensor = tensor.div_(255)
        return tensor.to(self.device).contiguous(memory_format=self.memory_format)
