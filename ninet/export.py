"""Export a ninet model to ONNX: fp32, CPU, dynamic batch, height and width.

The exported graph is the network on images **already padded** to :attr:`NINet.multiple` (64):

- inputs ``left``, ``right``: (B, 3, H, W) float32 RGB in [0, 1], H and W multiples of 64
  (pad the bottom and right edges by replication, as :class:`ninet.models.padding.InputPadder` does);
- outputs ``disparity`` (B, 1, H, W) full-resolution pixels, then ``normals`` (B, 3, H, W) unit
  true-derivative disparity-space normals (converted from the network's kernel gain) and
  ``confidence`` (B, 1, H, W) in (0, 1) when the variant has them.

The ImageNet normalisation is inside the graph; padding and cropping are not (they are shape
arithmetic, done in numpy by :class:`ninet.predict.onnx.OnnxPredictor`), so the graph holds no
shape-dependent Python and one file serves every size. The model's self-description (format,
variant, width, source checkpoint, ninet version, input multiple, outputs, config) is stored in
the ONNX ``metadata_props`` under ``ninet.*`` keys.

Exporter: the TorchScript-based ``torch.onnx.export(..., dynamo=False, dynamic_axes=...)``, ≈10 s for
the lite model. (``dynamo=True`` took ≈70 s, needs onnxscript, and still baked the traced width into
the correlation.) The exported copy is switched to its ONNX-traceable paths by
:meth:`ninet.models.ninet.NINet.for_export`; each module chooses its path in its own forward:

- the correlation (Eq. 1) and the optional squeezed volume read the shifted right features through
  ``Tensor.unfold`` with the feature width as window size, which the TorchScript exporter cannot
  express for a dynamic width ("Unfold, input size not accessible") and the dynamo exporter bakes in
  as the traced width: their export path takes D shifted slices of the zero-padded right features
  (the same values, summed in another order);
- the dynamic filter (Eq. 8) accumulates in place into sub-rectangles, which exports as ScatterND
  chains (≈60 % of onnxruntime's time at 384×1280): its export path is the same sum over a zero-padded copy.

One rewrite is the exporter's, for the export only: ``torch.sigmoid`` is exported as
1 / (1 + exp(−x)): onnxruntime's CPU Sigmoid is an approximation that is 0 below x ≈ −18 and 2× off
at −17, and the confidences it produces there feed the propagation's normalisation max(ε, Σ|a c|)
(Eq. 5), which turned that into 0.4–0.8 px of disparity.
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
from ninet.geometry import rescale_normals
from ninet.onnx_format import DEFAULT_OPSET, FORMAT, INPUT_NAMES, MAX_OPSET, META_PREFIX, MIN_OPSET

__all__ = ["DEFAULT_OPSET", "FORMAT", "INPUT_NAMES", "MAX_OPSET", "META_PREFIX", "MIN_OPSET", "PaddedNINet",
           "export_model", "export_onnx", "export_ready"]  # fmt: skip
#: the traced sample size: multiples of 64 whose 1/8 sizes differ from each other and from max_disp/8
TRACE_SIZE = (128, 320)


class PaddedNINet(nn.Module):
    """The graph that is exported: NINet on padded [0, 1] images, full-resolution outputs only.

    Args:
        model: a :class:`ninet.models.ninet.NINet` (its ``normalise`` and ``forward_padded``).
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
        disparities, normals, confidences = m.forward_padded(m.normalise(left), m.normalise(right))
        outputs = [disparities[0]]
        if normals is not None:  # true-derivative normals, whatever kernel the network learnt (§5)
            outputs.append(rescale_normals(normals[0], m.config.normal_gain, 1.0, axis=1))
        if confidences is not None:
            outputs.append(confidences[0])
        return tuple(outputs)


def export_ready(model: nn.Module) -> PaddedNINet:
    """A float32 CPU eval-mode copy of ``model`` on its ONNX-traceable paths, wrapped in :class:`PaddedNINet`."""
    model = copy.deepcopy(model).to("cpu").float().eval().for_export()
    return PaddedNINet(model).eval()


def _symbolic_sigmoid(g, x):
    one = g.op("Constant", value_t=torch.tensor(1.0, dtype=torch.float32))
    return g.op("Div", one, g.op("Add", one, g.op("Exp", g.op("Neg", x))))


@contextmanager
def _sigmoid_symbolic(opset: int) -> Iterator[None]:
    """During the export only: this module's Sigmoid symbolic for ``opset`` (the exporter's registry is global)."""
    torch.onnx.register_custom_op_symbolic("aten::sigmoid", _symbolic_sigmoid, opset)
    try:
        yield
    finally:
        torch.onnx.unregister_custom_op_symbolic("aten::sigmoid", opset)


def _metadata(model: nn.Module, source: str, opset: int, outputs: list[str]) -> dict[str, str]:
    from ninet._version import __version__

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
    from ninet.io.files import write_bytes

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
        with warnings.catch_warnings(), torch.no_grad(), _sigmoid_symbolic(opset):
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

    Raises:
        OnnxError: a bad opset, no ``onnx`` package, an operator that does not export.
        DataError: ``output`` cannot be written (checked before the export).
        CheckpointError: the checkpoint is missing or rejected.
    """
    from ninet.checkpoint import load_checkpoint
    from ninet.predict import default_checkpoint
    from ninet.io.files import check_output_file
    from ninet.registry import create_model

    _require_onnx()
    _check_opset(opset)
    check_output_file(output, (".onnx",), "ONNX")
    if checkpoint is None and variant is not None:
        return export_model(create_model(variant).eval(), output, opset, source=f"untrained {variant}")
    path = Path(checkpoint) if checkpoint is not None else default_checkpoint()
    model, _ = load_checkpoint(path)
    return export_model(model, output, opset, source=str(path))
