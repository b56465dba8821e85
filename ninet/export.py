"""Export a ninet model to ONNX: fp32, CPU, dynamic batch, height and width.

The exported graph is the network on images **already padded** to :attr:`NINet.multiple` (64):

- inputs ``left``, ``right``: (B, 3, H, W) float32 RGB in [0, 1], H and W multiples of 64
  (pad the bottom and right edges by replication, as :class:`ninet.models.padding.InputPadder` does);
- outputs ``disparity`` (B, 1, H, W) full-resolution pixels, then ``normals`` (B, 3, H, W) unit
  disparity-space normals and ``confidence`` (B, 1, H, W) in (0, 1) when the variant has them.

The ImageNet normalisation is inside the graph; padding and cropping are not (they are shape
arithmetic, done in numpy by :class:`ninet.onnx_runtime.OnnxPredictor`), so the graph holds no
shape-dependent Python and one file serves every size. The model's self-description (format,
variant, width, source checkpoint, ninet version, input multiple, outputs, config) is stored in
the ONNX ``metadata_props`` under ``ninet.*`` keys.

Exporter: the TorchScript-based ``torch.onnx.export(..., dynamo=False, dynamic_axes=...)``, ≈10 s for
the lite model. (``dynamo=True`` took ≈70 s, needs onnxscript, and still baked the traced width into
the correlation.) Three parts of the network are rewritten for the export only (``ninet/models`` is
untouched; the rewrites are undone when the export returns):

- the correlation (and the optional squeezed volume) use ``Tensor.unfold`` with the feature width
  as window size, which the TorchScript exporter cannot express for a dynamic width ("Unfold, input
  size not accessible") and the dynamo exporter bakes in as the traced width: both become D
  shifted slices of the zero-padded right features (the same values, summed in another order);
- the dynamic filter (Eq. 8) accumulates in place into sub-rectangles, which exports as ScatterND
  chains (≈60 % of onnxruntime's time at 384×1280): it becomes the same sum over a zero-padded copy;
- ``torch.sigmoid`` is exported as 1 / (1 + exp(−x)): onnxruntime's CPU Sigmoid is an approximation
  that is 0 below x ≈ −18 and 2× off at −17, and the confidences it produces there feed the
  propagation's normalisation max(ε, Σ|a c|) (Eq. 5), which turned that into 0.4–0.8 px of disparity.
"""

from __future__ import annotations

import copy
import io
import json
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from torch import nn

from ninet.errors import OnnxError

#: ``ninet.format`` value of the files this module writes (bump on incompatible graph changes)
FORMAT = "ninet-onnx/1"
META_PREFIX = "ninet."
#: GridSample (warps, deformable convolution, propagation) needs opset 16; 20 is the TorchScript exporter's last
MIN_OPSET, MAX_OPSET, DEFAULT_OPSET = 16, 20, 17
INPUT_NAMES = ("left", "right")
#: the traced sample size: multiples of 64 whose 1/8 sizes differ from each other and from max_disp/8
TRACE_SIZE = (128, 320)


class PaddedNINet(nn.Module):
    """The graph that is exported: NINet on padded [0, 1] images, full-resolution outputs only.

    Args:
        model: a :class:`ninet.models.ninet.NINet` (its ``mean``/``std`` buffers and ``forward_padded``).
    """

    def __init__(self, model: nn.Module):
        super().__init__()
        self.model = model

    def output_names(self) -> list[str]:
        """``["disparity"]`` plus ``"normals"`` and ``"confidence"`` when the variant has them."""
        config = self.model.config
        return ["disparity"] + ["normals"] * bool(config.normal_branch) + ["confidence"] * bool(config.has_confidence)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """``left``, ``right`` (B, 3, H, W) in [0, 1], H and W multiples of 64 → the outputs of :meth:`output_names`."""
        m = self.model
        disparities, normals, confidences = m.forward_padded((left - m.mean) / m.std, (right - m.mean) / m.std)
        outputs = [disparities[0]]
        if normals is not None:
            outputs.append(normals[0])
        if confidences is not None:
            outputs.append(confidences[0])
        return tuple(outputs)


def _shifted(padded: torch.Tensor, levels: int, d: int) -> torch.Tensor:
    """``padded`` = right features with ``levels − 1`` zero columns on the left → f_r(x − d), (B, C, H, W).

    Both slice ends are constants relative to the tensor's ends, so the slice follows any width.
    """
    return padded[..., levels - 1 - d : (-d if d else None)]


def _sliced_correlation(left: torch.Tensor, right: torch.Tensor, levels: int) -> torch.Tensor:
    """:func:`ninet.models.correlation.correlation_1d` without ``unfold``: Corr(d) = mean_c f_l · f_r(x − d), d < D.

    ``left``, ``right`` (B, C, H, W) → (B, D, H, W).
    """
    padded = nn.functional.pad(right, (levels - 1, 0))
    costs = [(left * _shifted(padded, levels, d)).sum(1) for d in range(levels)]
    return torch.stack(costs, 1) / left.shape[1]


def _padded_dynamic_filter(x: torch.Tensor, affinity: torch.Tensor, kernel: int) -> torch.Tensor:
    """:func:`ninet.models.dynamic_filter.dynamic_filter` (Eq. 8) on a zero-padded copy, out of place.

    The same products added in the same order (centre tap, then row-major); the in-place updates of
    sub-rectangles that the original uses become ScatterND chains in ONNX, 5× slower on onnxruntime.
    ``x`` (B, C, H, W), ``affinity`` (B, k², H, W) → (B, C, H, W).
    """
    r = kernel // 2
    padded = nn.functional.pad(x, (r, r, r, r))
    affinity = affinity.to(x.dtype)
    centre = r * kernel + r
    out = x * affinity[:, centre : centre + 1]
    for index in range(kernel * kernel):
        a, b = divmod(index, kernel)
        if index != centre:  # slice ends relative to the padded size: valid for any H, W
            window = padded[:, :, a : (a - 2 * r) or None, b : (b - 2 * r) or None]
            out = out + window * affinity[:, index : index + 1]
    return out


class _SliceSqueezedVolume(nn.Module):
    """:class:`ninet.models.squeezed_volume.SqueezedVolume` without ``unfold``, sharing the original's layers."""

    def __init__(self, original: nn.Module):
        super().__init__()
        self.levels, self.squeeze, self.aggregate = original.levels, original.squeeze, original.aggregate

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """``left``, ``right`` (B, C, H, W) → (B, D, H, W)."""
        fl, fr = self.squeeze(left), self.squeeze(right)
        padded = nn.functional.pad(fr, (self.levels - 1, 0))
        shifted = torch.stack([_shifted(padded, self.levels, d) for d in range(self.levels)], 2)  # (B, c, D, H, W)
        volume = torch.cat([fl.unsqueeze(2).expand(-1, -1, self.levels, -1, -1), shifted], 1)
        return self.aggregate(volume)[:, 0]


def export_ready(model: nn.Module) -> PaddedNINet:
    """A float32 CPU eval-mode copy of ``model`` with the export rewrites applied, wrapped in :class:`PaddedNINet`."""
    from ninet.models.squeezed_volume import SqueezedVolume

    model = copy.deepcopy(model).to("cpu").float().eval()
    for name, module in list(model.named_modules()):
        if isinstance(module, SqueezedVolume):
            parent_name, _, attr = name.rpartition(".")
            setattr(model.get_submodule(parent_name) if parent_name else model, attr, _SliceSqueezedVolume(module))
    return PaddedNINet(model).eval()


def _symbolic_sigmoid(g, x):
    one = g.op("Constant", value_t=torch.tensor(1.0, dtype=torch.float32))
    return g.op("Div", one, g.op("Add", one, g.op("Exp", g.op("Neg", x))))


@contextmanager
def _export_patches(opset: int) -> Iterator[None]:
    """During the export only: this module's Sigmoid symbolic for ``opset`` and its two function rewrites.

    Both are process-global (the exporter's registry, two module attributes) and are undone on exit.
    """
    from ninet.models import correlation, dynamic_filter

    symbolics = {"aten::sigmoid": _symbolic_sigmoid}
    functions = [
        (correlation, "correlation_1d", _sliced_correlation),
        (dynamic_filter, "dynamic_filter", _padded_dynamic_filter),
    ]
    saved = [(module, name, getattr(module, name)) for module, name, _ in functions if hasattr(module, name)]
    for name, function in symbolics.items():
        torch.onnx.register_custom_op_symbolic(name, function, opset)
    for module, name, replacement in functions:
        if hasattr(module, name):  # looked up at call time by Correlation / DynamicLocalFilter.forward
            setattr(module, name, replacement)
    try:
        yield
    finally:
        for module, name, original in saved:
            setattr(module, name, original)
        for name in symbolics:
            torch.onnx.unregister_custom_op_symbolic(name, opset)


def _metadata(model: nn.Module, source: str, opset: int, outputs: list[str]) -> dict[str, str]:
    from ninet import __version__

    config = model.config
    return {
        "format": FORMAT,
        "variant": config.name,
        "width": str(config.width),
        "max_disp": str(config.max_disp),
        "source_checkpoint": source,
        "ninet_version": __version__,
        "torch_version": torch.__version__,
        "input_multiple": str(model.multiple),
        "inputs": ",".join(INPUT_NAMES),
        "outputs": ",".join(outputs),
        "opset": str(opset),
        "config": json.dumps(config.to_dict()),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }


def _require_onnx():
    try:
        import onnx
    except ImportError:
        raise OnnxError("ONNX export needs the 'onnx' package: pip install 'ninet[onnx]'") from None
    return onnx


def _check_opset(opset: int) -> None:
    if not MIN_OPSET <= opset <= MAX_OPSET:
        raise OnnxError(
            f"opset {opset} is not supported: use {MIN_OPSET}…{MAX_OPSET} (GridSample, used by the warps,"
            f" the deformable convolution and the propagation, needs opset {MIN_OPSET})"
        )


def export_model(model: nn.Module, output: str | Path, opset: int = DEFAULT_OPSET, source: str = "") -> dict[str, Any]:
    """Export ``model`` (a NINet) to ``output`` as described in the module docstring, atomically.

    Args:
        model: a :class:`ninet.models.ninet.NINet`; it is copied, not changed.
        output: the ``.onnx`` file to write (parent folders created; replaced atomically).
        opset: ONNX opset, ``MIN_OPSET`` … ``MAX_OPSET``.
        source: where the weights came from, stored as ``ninet.source_checkpoint``.

    Returns:
        ``{"path", "bytes", "seconds", "metadata"}`` (metadata without the ``ninet.`` prefix).

    Raises:
        OnnxError: a bad opset, a missing ``onnx`` package, or an operator that does not export (named).
        DataError: ``output`` cannot be written.
    """
    from ninet.io._files import write_bytes

    onnx = _require_onnx()
    _check_opset(opset)
    output = Path(output)
    wrapper = export_ready(model)
    outputs = wrapper.output_names()
    sample = tuple(torch.rand(1, 3, *TRACE_SIZE, generator=torch.Generator().manual_seed(i)) for i in range(2))
    dynamic_axes = {name: {0: "batch", 2: "height", 3: "width"} for name in (*INPUT_NAMES, *outputs)}
    buffer = io.BytesIO()
    start = time.perf_counter()
    try:
        with warnings.catch_warnings(), torch.no_grad(), _export_patches(opset):
            warnings.simplefilter("ignore")  # TracerWarnings on the shape checks, the exporter's deprecation notice
            torch.onnx.export(wrapper, sample, buffer, dynamo=False, opset_version=opset, input_names=list(INPUT_NAMES),
                              output_names=outputs, dynamic_axes=dynamic_axes, do_constant_folding=True)  # fmt: skip
    except Exception as exc:  # the exporter raises many types; its first line names the operator
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise OnnxError(f"{source or 'model'}: cannot export to ONNX opset {opset}: {first}") from exc
    proto = onnx.load_from_string(buffer.getvalue())
    meta = _metadata(model, source, opset, outputs)
    del proto.metadata_props[:]
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = META_PREFIX + key, value
    proto.producer_name, proto.producer_version = "ninet", meta["ninet_version"]
    try:
        onnx.checker.check_model(proto)
    except onnx.checker.ValidationError as exc:
        raise OnnxError(f"{output}: the exported graph is not valid ONNX: {str(exc).splitlines()[0]}") from exc
    data = proto.SerializeToString()
    write_bytes(output, data)
    return {"path": output, "bytes": len(data), "seconds": time.perf_counter() - start, "metadata": meta}


def export_onnx(checkpoint: str | Path | None, output: str | Path, opset: int = DEFAULT_OPSET,
                variant: str | None = None) -> dict[str, Any]:  # fmt: skip
    """Export a checkpoint (None → the bundled default model) to ONNX; see :func:`export_model`.

    Args:
        checkpoint: a ninet ``.safetensors`` checkpoint, or None for the bundled default model.
        output: the ``.onnx`` file to write.
        opset: ONNX opset (16 … 20).
        variant: with no checkpoint, export an untrained ``variant`` instead (for tests and timing).

    Returns:
        :func:`export_model`'s dict.
    """
    from ninet.checkpoint import load_checkpoint
    from ninet.inference import default_checkpoint
    from ninet.registry import create_model

    _require_onnx()
    _check_opset(opset)
    if checkpoint is None and variant is not None:
        return export_model(create_model(variant).eval(), output, opset, source=f"untrained {variant}")
    path = Path(checkpoint) if checkpoint is not None else default_checkpoint()
    model, _ = load_checkpoint(path)
    return export_model(model, output, opset, source=str(path))
