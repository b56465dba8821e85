"""The ONNX backend: a ``ninet export`` file on onnxruntime (CPU), and its check against PyTorch fp32.

:class:`OnnxPredictor` is a :class:`ninet.predict.Predictor`: ``predict(left, right)`` on (H, W, 3)
images of any size returns a :class:`~ninet.io.prediction.Prediction` at that size, so
:func:`ninet.io.prediction.write_prediction` writes the same files. Padding (replicate, bottom and
right, to the multiple in the file's metadata) and cropping happen here, in numpy; the graph sees
padded images only (:mod:`ninet.export`).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ninet.errors import OnnxError
from ninet.onnx_format import FORMAT, META_PREFIX
from ninet.io.prediction import Prediction
from ninet.predict.base import check_max_disp, check_pair, unit_float

_INSTALL = "pip install 'ninet[onnx]'"


def band_options(config: dict[str, Any]) -> dict[str, Any] | None:
    """The band match's options (:func:`ninet.models.band_sgm.band_sgm`'s keywords) of an exported config, or None."""
    if not config.get("band_sgm_radius"):
        return None
    options = {key: config[f"band_sgm_{key}"] for key in ("radius", "window", "p1", "p2")}
    # a config from before Eq. B0 / B5 / B6 has none of them
    options |= {key: float(config.get(f"band_sgm_{key}") or 0.0) for key in ("fill", "lr_check", "sgbm_gap")}
    return options | {"max_disp": config.get("max_disp") or 192}


def normal_sigma(config: dict[str, Any]) -> float:
    """σ of the output disparity's own normals (``disparity_normal_sigma``) of an exported config; 0: the graph's."""
    return float(config.get("disparity_normal_sigma") or 0.0)


def disparity_normals(disparity: np.ndarray, sigma: float) -> np.ndarray:
    """(H, W, 3) true-derivative normals of a (1, H, W) disparity by :func:`ninet.disparity_normals.surface_normals`."""
    import torch

    from ninet.disparity_normals import surface_normals

    normals = surface_normals(torch.from_numpy(disparity[None].astype(np.float32)), sigma)
    return np.ascontiguousarray(normals[0].permute(1, 2, 0).numpy())


def band_match(left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
               options: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """(1, H, W) ``disparity`` re-matched on the (H, W, 3) views by :func:`ninet.models.band_sgm.band_sgm`,
    and the match's (1, H, W) confidence."""
    import torch

    from ninet.models.band_sgm import band_sgm

    views = [torch.from_numpy(unit_float(a).transpose(2, 0, 1)[None].copy()) for a in (left, right)]
    matched, confidence = band_sgm(*views, torch.from_numpy(disparity[None].copy()), **options)
    return matched[0].numpy(), confidence[0].numpy()


def _require_onnxruntime():
    try:
        import onnxruntime
    except ImportError:
        raise OnnxError(f"running an ONNX model needs onnxruntime: {_INSTALL}") from None
    return onnxruntime


def _check_file(path: Path) -> None:
    """One :class:`OnnxError` line naming ``path`` for a missing, empty or obviously wrong file."""
    from ninet.io.files import describe_start

    if not path.exists():
        raise OnnxError(f"{path}: no such file (expected a ninet ONNX export)")
    if not path.is_file():
        raise OnnxError(f"{path}: not a file (expected a ninet ONNX export)")
    with open(path, "rb") as handle:
        head = handle.read(512)
    if not head:
        raise OnnxError(f"{path}: empty file (0 bytes), expected a ninet ONNX export")
    if head.startswith((b"version https://git-lfs", b"{")) or head.lstrip().startswith(b"<"):
        raise OnnxError(f"{path}: not an ONNX model: {describe_start(head)}")


class OnnxPredictor:
    """A ninet ONNX export on onnxruntime's CPU execution provider.

    Args:
        path: a file written by :func:`ninet.export.export_onnx` (``ninet export``).
        max_disp: predictions above this many pixels are marked invalid (0), as in ``NetworkPredictor``.
        threads: onnxruntime intra-op threads; None → onnxruntime's default (the physical cores).
        variant: if given, the file must hold this variant.
        graph_only: the graph's outputs alone, without the steps the source config runs after the network
            (the band match, the disparity's own normals): what ``ninet export``'s check compares.

    Attributes:
        metadata: the file's ``ninet.*`` metadata, prefix stripped (variant, width, source_checkpoint, …).
        source, device, precision, notice: as on every predictor ("cpu", "fp32", None).

    Raises:
        ConfigError: ``max_disp`` ≤ 0.
        OnnxError: onnxruntime is missing, ``path`` is not a readable ninet ONNX export (names the file),
            or it holds another variant than ``variant``.
    """

    def __init__(self, path: str | Path, max_disp: float | None = None, threads: int | None = None,
                 variant: str | None = None, graph_only: bool = False):  # fmt: skip
        self.max_disp = check_max_disp(max_disp)
        ort = _require_onnxruntime()
        self.path = Path(path)
        _check_file(self.path)
        options = ort.SessionOptions()
        options.log_severity_level = 3  # errors only: onnxruntime warns on stderr about unused initialisers
        if threads is not None:
            options.intra_op_num_threads = threads
        try:
            self.session = ort.InferenceSession(str(self.path), options, providers=["CPUExecutionProvider"])
        except Exception as exc:  # noqa: BLE001 (onnxruntime's own types: InvalidProtobuf, Fail, NoSuchFile, …)
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise OnnxError(f"{self.path}: not a loadable ONNX model ({reason})") from None
        custom = self.session.get_modelmeta().custom_metadata_map
        self.metadata = {k[len(META_PREFIX) :]: v for k, v in custom.items() if k.startswith(META_PREFIX)}
        if self.metadata.get("format") != FORMAT:
            found = f"format '{self.metadata['format']}'" if "format" in self.metadata else "no ninet metadata"
            raise OnnxError(f"{self.path}: an ONNX model but not a ninet export ({found}; expected {FORMAT})")
        self.multiple = int(self.metadata["input_multiple"])
        self.outputs = [o.name for o in self.session.get_outputs()]
        self.variant = self.metadata.get("variant", "")
        self.source = f"{self.path} (onnxruntime, from {self.metadata.get('source_checkpoint', '?')})"
        if variant is not None and self.variant != variant:
            raise OnnxError(f"{self.path}: holds variant '{self.variant}', not the requested '{variant}'")
        self.device, self.precision, self.notice = "cpu", "fp32", None
        # what the source checkpoint's config runs after the network, not in the graph: the band match (or None)
        # and the σ of the output disparity's own normals (0: the graph's normals)
        config = {} if graph_only else json.loads(self.metadata.get("config", "{}"))
        self.band, self.normal_sigma = band_options(config), normal_sigma(config)

    def run_padded(self, left: np.ndarray, right: np.ndarray) -> dict[str, np.ndarray]:
        """The raw graph: (B, 3, H, W) float32 in [0, 1], H and W multiples of ``multiple`` → outputs by name."""
        values = self.session.run(None, {"left": left, "right": right})
        return dict(zip(self.outputs, values))

    def predict(self, left: np.ndarray, right: np.ndarray) -> Prediction:
        """``left``, ``right``: (H, W, 3) uint8, or float in [0, 1], RGB of the same size → :class:`Prediction` at H×W."""
        h, w = check_pair(left, right)
        pad = ((0, 0), (0, 0), (0, (-h) % self.multiple), (0, (-w) % self.multiple))
        # uint8 → float32 / 255 exactly as the network backend does; replicate padding commutes with the
        # in-graph normalisation
        l, r = (np.pad(unit_float(a).transpose(2, 0, 1)[None], pad, mode="edge") for a in (left, right))
        start = time.perf_counter()
        out = self.run_padded(l, r)
        disparity = out["disparity"][0, :, :h, :w]
        confidence = out["confidence"][0, :, :h, :w] if "confidence" in out else None
        if self.band is not None:  # Eq. B0–B6 on the unpadded views, as NINet.forward runs it
            disparity, confidence = band_match(left, right, disparity, self.band)
        normals = np.ascontiguousarray(out["normals"][0, :, :h, :w].transpose(1, 2, 0)) if "normals" in out else None
        if self.normal_sigma:  # as NINet.forward: the normals of the disparity itself, after the band
            normals = disparity_normals(disparity, self.normal_sigma)
        seconds = time.perf_counter() - start
        disparity = disparity[0]
        if self.max_disp is not None:
            disparity = np.where(disparity <= self.max_disp, disparity, 0)
        confidence = np.ascontiguousarray(confidence[0]) if confidence is not None else None
        return Prediction(np.ascontiguousarray(disparity, dtype=np.float32), normals, confidence, seconds)


def sample_pair(height: int = 200, width: int = 300, seed: int = 2026) -> tuple[np.ndarray, np.ndarray]:
    """A synthetic (H, W, 3) uint8 stereo pair (procedural textures only) for checking an export."""
    from ninet.data.synth.scene import SynthConfig, render_scene

    scene = render_scene(seed, SynthConfig.for_size(height, width))
    return scene["left"], scene["right"]


def compare_with_pytorch(onnx_path: str | Path, checkpoint: str | Path | None = None, left: np.ndarray | None = None,
                         right: np.ndarray | None = None, threads: int | None = None) -> dict[str, Any]:  # fmt: skip
    """Max abs differences between the ONNX file on onnxruntime and the checkpoint on PyTorch fp32 CPU, both
    without the band match that follows the graph where the checkpoint's config has one.

    Args:
        onnx_path: the export.
        checkpoint: what it was exported from (None → the bundled model).
        left, right: (H, W, 3) uint8 pair; None → :func:`sample_pair`.
        threads: onnxruntime threads (None: its default).

    Returns:
        ``{"disparity_px", "normals", "confidence"}`` max abs differences (None where the variant has
        no such output), ``"disparity_p999_px"`` (99.9th percentile), ``"onnx_s"`` and ``"torch_s"`` (network time of one warm call each) and ``"size"`` (H, W).
    """
    from ninet.predict.network import NetworkPredictor

    if left is None or right is None:
        left, right = sample_pair()
    # the graph alone: the steps after it (the band match, the disparity's own normals) are the same PyTorch code
    # on both sides, and the band would turn the graph's rounding, where it moves round(d_0) across a half
    # pixel, into whole-pixel differences
    onnx_predictor = OnnxPredictor(onnx_path, threads=threads, graph_only=True)
    overrides = {"band_sgm_radius": 0, "disparity_normal_sigma": 0.0}
    torch_predictor = NetworkPredictor.from_checkpoint(checkpoint, device="cpu", precision="fp32", overrides=overrides)
    onnx_predictor.predict(left, right)  # warm-up: onnxruntime allocates its arenas on the first call
    torch_predictor.predict(left, right)
    a, b = onnx_predictor.predict(left, right), torch_predictor.predict(left, right)

    def diff(x: np.ndarray | None, y: np.ndarray | None) -> float | None:
        return None if x is None or y is None else float(np.abs(x.astype(np.float64) - y).max())

    return {
        "disparity_px": diff(a.disparity, b.disparity),
        "disparity_p999_px": float(np.quantile(np.abs(a.disparity.astype(np.float64) - b.disparity), 0.999)),
        "normals": diff(a.normals, b.normals),
        "confidence": diff(a.confidence, b.confidence),
        "onnx_s": a.seconds,
        "torch_s": b.seconds,
        "size": left.shape[:2],
    }
