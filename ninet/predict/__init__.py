"""One predictor, three backends: a NumPy stereo pair in, a :class:`Prediction` out.

>>> from ninet.predict import open_predictor
>>> predictor = open_predictor("network", checkpoint=None)           # the bundled default model  # doctest: +SKIP
>>> prediction = predictor.predict(left, right)                      # (H, W, 3) uint8 each       # doctest: +SKIP
>>> prediction.disparity.shape                                       # (H, W), pixels             # doctest: +SKIP

Backends: :class:`NetworkPredictor` (a checkpoint on PyTorch, CPU or GPU), :class:`OnnxPredictor` (a
``ninet export`` file on onnxruntime) and :class:`SGBMPredictor` (OpenCV semi-global matching, holes
filled). ``infer``, ``eval``, ``bench`` and the pseudo-label jobs use them through :class:`Predictor`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from ninet.errors import ConfigError, OnnxError
from ninet.io.prediction import Prediction
from ninet.predict.base import Predictor
from ninet.predict.network import NetworkPredictor, bundled_variant, default_checkpoint
from ninet.predict.onnx import OnnxPredictor
from ninet.predict.sgbm import SGBMPredictor, fill_holes, sgbm_disparity

#: the backends :func:`open_predictor` knows
METHODS = ("network", "onnx", "sgbm")


def open_predictor(method: str = "network", checkpoint: str | Path | None = None, onnx: str | Path | None = None,
                   variant: str | None = None, device: str = "auto", precision: str = "auto",
                   max_disp: float | None = None, threads: int | None = None,
                   compile_mode: str | None = None, tile: str | tuple[int, int] = "auto",
                   overrides: dict[str, Any] | None = None) -> Predictor:  # fmt: skip
    """The predictor of ``method``.

    Args:
        method: "network" (``checkpoint``, None → the bundled default model), "onnx" (the ``onnx`` file) or
            "sgbm".
        checkpoint: a ninet ``.safetensors`` checkpoint (network only).
        onnx: a ``ninet export`` file (onnx only).
        variant: if given, the checkpoint or ONNX file must hold this variant. (Random weights of a variant:
            :meth:`NetworkPredictor.untrained`.)
        device: "auto", "cpu", "cuda" or "cuda:N"; ONNX runs on the CPU ("auto" or "cpu"); SGBM ignores it.
        precision: "auto", "fp32", "bf16" or "fp16" (CUDA); ONNX is fp32 ("auto" or "fp32"); SGBM ignores it.
        max_disp: network and ONNX: predictions above this many pixels are marked invalid (0); SGBM: the
            search range (default 192 px).
        threads: CPU threads (network: torch's; ONNX: onnxruntime's intra-op threads).
        compile_mode: ``torch.compile`` mode for the network (None: eager).
        tile: network only: "auto", "off" or (H, W) tile cores for pairs too large for the memory
            (:mod:`ninet.predict.tiling`).
        overrides: network only: config fields that keep the checkpoint's weights (e.g.
            ``window_match_steps``, ``propagation_iterations``; :meth:`NetworkPredictor.from_checkpoint`).

    Raises:
        ConfigError: unknown method, device or precision name, options of another backend, no CUDA,
            fp16 on CPU, ``max_disp`` ≤ 0.
        OnnxError: ``--onnx`` options that do not apply to it, onnxruntime missing, not a ninet export.
        CheckpointError: no such checkpoint (or no bundled default), a rejected one, another variant.
    """
    from ninet.runtime import check_precision

    if method not in METHODS:
        raise ConfigError(f"unknown method '{method}'; known methods: {', '.join(METHODS)}")
    check_precision(precision)
    if method != "network" and tile != "auto":
        raise ConfigError(f"--tile {tile}: tiling is for the network backend, not {method}")
    if method != "network" and overrides:
        raise ConfigError(f"--set {', '.join(overrides)}: config options are for the network backend, not {method}")
    if method == "onnx":
        if onnx is None:
            raise ConfigError("method onnx needs the ONNX file")
        _check_onnx_options(Path(onnx), checkpoint, device, precision)
        return OnnxPredictor(onnx, max_disp, threads, variant=variant)
    if onnx is not None:
        raise ConfigError(f"{onnx}: an ONNX file is for method onnx, not {method}")
    if method == "sgbm":
        if checkpoint is not None or variant is not None:
            raise ConfigError(f"--checkpoint/--variant {checkpoint or variant}: SGBM has no checkpoint or variant (method sgbm)")
        return SGBMPredictor(max_disp)
    return NetworkPredictor.from_checkpoint(checkpoint, variant, overrides=overrides, device=device, precision=precision,
                                            max_disp=max_disp, threads=threads, compile_mode=compile_mode, tile=tile)  # fmt: skip


def _check_onnx_options(onnx: Path, checkpoint: str | Path | None, device: str, precision: str) -> None:
    """Refuse the options that do not apply to an ONNX file (before any file is read)."""
    if checkpoint is not None:
        raise OnnxError(f"{onnx}: --onnx and --checkpoint are mutually exclusive (the ONNX file holds the weights)")
    if device not in ("auto", "cpu"):
        raise OnnxError(f"{onnx}: --onnx runs on onnxruntime's CPU provider; --device {device} is not available")
    if precision not in ("auto", "fp32"):
        raise OnnxError(f"{onnx}: the ONNX export is fp32; --precision {precision} is not available")


__all__ = [
    "METHODS",
    "NetworkPredictor",
    "OnnxPredictor",
    "Prediction",
    "Predictor",
    "SGBMPredictor",
    "bundled_variant",
    "default_checkpoint",
    "fill_holes",
    "open_predictor",
    "sgbm_disparity",
]
