"""Self-describing checkpoints: safetensors weights with JSON metadata in the header. Never unpickles.

A checkpoint ``model.safetensors`` holds the weights and, under the header key ``ninet``, a JSON
object: format version, variant, the full resolved config (overrides included), ninet and torch
versions, creation time and any metrics. Training state (optimizer, step, RNG) lives in its own
file (:mod:`ninet.training_state`), so a deployable checkpoint carries weights only.
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from ninet.config import NINetConfig
from ninet.errors import CheckpointError, ConfigError
from ninet.io._files import atomic_write

FORMAT_VERSION = 1
METADATA_KEY = "ninet"
_LFS_POINTER = b"version https://git-lfs"


def _versions() -> dict[str, str]:
    from ninet import __version__

    return {"ninet": __version__, "torch": torch.__version__, "python": platform.python_version()}


def save_checkpoint(path: str | Path, model: torch.nn.Module, metrics: dict[str, Any] | None = None, **info: Any) -> Path:
    """Write ``model``'s weights and self-description to ``path`` (a ``.safetensors`` file), atomically.

    Args:
        path: destination file.
        model: a NINet (anything with a ``config`` :class:`NINetConfig`).
        metrics: e.g. ``{"epe": 1.2}``; stored as JSON.
        **info: further JSON-serialisable metadata (training command, data, steps, …).
    """
    config = getattr(model, "config", None)
    if not isinstance(config, NINetConfig):
        raise CheckpointError("save_checkpoint needs a model built by ninet.create_model (it has no .config)")
    meta = {
        "format_version": FORMAT_VERSION,
        "variant": config.name,
        "config": config.to_dict(),
        "versions": _versions(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "metrics": metrics or {},
        **info,
    }
    tensors = {k: v.detach().to("cpu").contiguous() for k, v in model.state_dict().items()}
    path = Path(path)
    atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata={METADATA_KEY: json.dumps(meta)}))
    return path


def _check_file(path: Path) -> None:
    if not path.exists():
        raise CheckpointError(f"{path}: no such file")
    if not path.is_file():
        raise CheckpointError(f"{path}: not a file")
    try:
        with open(path, "rb") as handle:
            head = handle.read(64)
            size = handle.seek(0, os.SEEK_END)
            if head:
                handle.seek(-1, os.SEEK_END)
            last = handle.read(1)
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if head.startswith(_LFS_POINTER):
        raise CheckpointError(f"{path}: a Git LFS pointer, not the weights (run 'git lfs pull')")
    if len(head) < 8:
        raise CheckpointError(f"{path}: too short to be a safetensors file ({len(head)} bytes)")
    # A safetensors file is 8 bytes of header length, then the JSON header: '{'. Its length bytes can
    # look like a pickle's (640 = b"\x80\x02…", 40 = b"(…"), so only a file of another shape is named one.
    safetensors_shaped = head[8:9] == b"{" and 8 + int.from_bytes(head[:8], "little") <= size
    binary_pickle = head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05")
    text_pickle = head[:1] in (b"(", b"c", b"]", b"}") and last == b"."  # protocols 0 and 1 end with STOP
    if not safetensors_shaped and (binary_pickle or text_pickle or head[:4] == b"PK\x03\x04"):
        raise CheckpointError(
            f"{path}: a pickle / torch.save file, refused: unpickling can run arbitrary code;"
            " ninet reads safetensors checkpoints only (convert trusted weights with safetensors.torch.save_file)"
        )


#: safetensors dtypes ninet reads → bytes per element
_DTYPE_BYTES = {"BOOL": 1, "U8": 1, "I8": 1, "U16": 2, "I16": 2, "F16": 2, "BF16": 2, "U32": 4, "I32": 4, "F32": 4,
                "U64": 8, "I64": 8, "F64": 8}  # fmt: skip
#: the safetensors format's own limit on the JSON header
MAX_HEADER_BYTES = 100_000_000


def _invalid(path: Path, problem: str) -> CheckpointError:
    return CheckpointError(f"{path}: not a valid safetensors file: {problem}")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [key for key, _ in pairs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"duplicate key {next(k for k in keys if keys.count(k) > 1)!r}")
    return dict(pairs)


def check_header(path: str | Path) -> dict[str, Any]:
    """Validate a safetensors file's layout before any tensor is read; return its parsed header.

    Checks: the declared header length fits in the file (and the format's 100 MB limit), the header
    is one JSON object without duplicate keys, ``__metadata__`` maps strings to strings, every tensor
    has a known dtype, a shape of non-negative integers and ``[begin, end]`` offsets whose span is
    exactly shape × dtype size, the tensors' byte ranges neither overlap nor leave gaps, and the
    data section ends exactly where the last tensor does (no trailing bytes).

    Raises:
        CheckpointError: "PATH: not a valid safetensors file: <the problem>".
    """
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as handle:
        head = handle.read(8)
        declared = int.from_bytes(head, "little")
        if declared > size - 8:
            from ninet.io._files import describe_start

            with open(path, "rb") as again:
                start = again.read(64)
            raise _invalid(
                path,
                f"the header length in its first 8 bytes ({declared} bytes) is larger than the file ({size} bytes): "
                f"truncated, or not safetensors ({describe_start(start)})",
            )
        if declared > MAX_HEADER_BYTES:
            raise _invalid(path, f"a {declared}-byte header exceeds the format's {MAX_HEADER_BYTES}-byte limit")
        raw = handle.read(declared)
    try:
        header = json.loads(raw.decode("utf-8"), object_pairs_hook=_no_duplicates)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise _invalid(path, f"the header is not valid JSON ({str(exc)[:120]})") from None
    if not isinstance(header, dict):
        raise _invalid(path, f"the header is a JSON {type(header).__name__}, not an object")
    metadata = header.get("__metadata__", {})
    if not isinstance(metadata, dict) or not all(isinstance(v, str) for v in metadata.values()):
        raise _invalid(path, "__metadata__ must map strings to strings")
    spans = []
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        spans.append((*_tensor_span(path, name, entry), name))
    data_size = size - 8 - declared
    position, previous = 0, None
    for begin, end, name in sorted(spans):
        if begin < position:
            raise _invalid(path, f"the byte ranges of tensors {previous!r} and {name!r} overlap "
                                 f"({name!r} starts at {begin}, before {previous!r} ends at {position})")  # fmt: skip
        if begin > position:
            raise _invalid(path, f"{begin - position} unused bytes before tensor {name!r} (offsets must be contiguous)")
        position, previous = end, name
    if position > data_size:
        raise _invalid(path, f"truncated: the tensors need {position} bytes of data but only {data_size} follow")
    if position < data_size:
        raise _invalid(path, f"{data_size - position} trailing bytes after the last tensor's data")
    return header


def _tensor_span(path: Path, name: str, entry: Any) -> tuple[int, int]:
    """``(begin, end)`` of one tensor's bytes, after checking its entry is self-consistent."""
    if not isinstance(entry, dict) or set(entry) != {"dtype", "shape", "data_offsets"}:
        raise _invalid(path, f"tensor {name!r}: expected exactly dtype, shape and data_offsets, got {entry!r:.80}")
    dtype, shape, offsets = entry["dtype"], entry["shape"], entry["data_offsets"]
    if dtype not in _DTYPE_BYTES:
        raise _invalid(path, f"tensor {name!r}: dtype {dtype!r:.20} is not one ninet reads ({', '.join(_DTYPE_BYTES)})")
    def integers(values: Any) -> bool:
        return isinstance(values, list) and all(type(x) is int and x >= 0 for x in values)  # bool is not an int here

    if not integers(shape) or len(shape) > 16:
        raise _invalid(path, f"tensor {name!r}: shape {shape!r:.80} is not a list of at most 16 non-negative integers")
    if not integers(offsets) or len(offsets) != 2 or offsets[0] > offsets[1]:
        raise _invalid(path, f"tensor {name!r}: data_offsets {offsets!r:.80} are not [begin, end] with begin ≤ end")
    needed = math.prod(shape) * _DTYPE_BYTES[dtype]
    if needed != offsets[1] - offsets[0]:
        raise _invalid(path, f"tensor {name!r}: dtype {dtype} and shape {shape} need {needed} bytes, but its "
                             f"data_offsets {offsets} span {offsets[1] - offsets[0]}")  # fmt: skip
    return offsets[0], offsets[1]


def open_safetensors(
    path: str | Path, with_tensors: bool = True, device: str | torch.device = "cpu"
) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    """``(header metadata, tensors)`` of a safetensors file; any defect → CheckpointError naming the file
    (the layout is validated by :func:`check_header` first)."""
    path = Path(path)
    _check_file(path)
    check_header(path)
    try:
        with safe_open(str(path), framework="pt", device=str(device)) as handle:
            header = handle.metadata() or {}
            tensors = {key: handle.get_tensor(key) for key in handle.keys()} if with_tensors else {}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: not a valid safetensors file ({exc})") from None
    return header, tensors


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The checkpoint's JSON metadata, without loading the weights."""
    path = Path(path)
    header, _ = open_safetensors(path, with_tensors=False)
    if METADATA_KEY not in header:
        raise CheckpointError(f"{path}: a safetensors file without ninet metadata (not a ninet checkpoint)")
    try:
        meta = json.loads(header[METADATA_KEY])
    except (json.JSONDecodeError, RecursionError) as exc:
        raise CheckpointError(f"{path}: corrupt ninet metadata ({exc})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
        raise CheckpointError(f"{path}: ninet metadata has no config")
    version = meta.get("format_version", 0)
    if isinstance(version, bool) or not isinstance(version, int):
        raise CheckpointError(f"{path}: ninet metadata has a format_version that is not an integer: {version!r:.40}")
    if version > FORMAT_VERSION:
        raise CheckpointError(f"{path}: format version {version} is newer than this ninet reads ({FORMAT_VERSION})")
    for key in ("versions", "metrics"):
        if not isinstance(meta.get(key, {}), dict):
            raise CheckpointError(f"{path}: ninet metadata field {key!r} is not a JSON object")
    return meta


def read_tensors(path: str | Path, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """All tensors of a safetensors file."""
    return open_safetensors(path, device=device)[1]


def load_weights(model: torch.nn.Module, path: str | Path, device: str | torch.device = "cpu") -> None:
    """Load ``path``'s weights into ``model`` strictly.

    Raises:
        CheckpointError: naming missing, unexpected and shape-mismatched keys.
    """
    tensors = read_tensors(path, device)
    expected = model.state_dict()
    missing = sorted(set(expected) - set(tensors))
    unexpected = sorted(set(tensors) - set(expected))
    mismatched = sorted(k for k in set(expected) & set(tensors) if expected[k].shape != tensors[k].shape)
    if missing or unexpected or mismatched:
        variant = getattr(getattr(model, "config", None), "name", type(model).__name__)
        parts = [f"{len(keys)} {label} keys ({_by_module(keys)})" for label, keys in (("missing", missing), ("unexpected", unexpected)) if keys]
        if mismatched:
            first = mismatched[0]
            parts.append(
                f"{len(mismatched)} shape-mismatched keys ({_by_module(mismatched)}; e.g. {first}:"
                f" checkpoint {tuple(tensors[first].shape)} vs model {tuple(expected[first].shape)})"
            )
        raise CheckpointError(f"{path}: weights do not fit variant '{variant}': " + "; ".join(parts))
    try:
        model.load_state_dict(tensors, strict=True)
    except RuntimeError as exc:  # e.g. a dtype that cannot be copied into the parameter
        raise CheckpointError(f"{path}: weights do not load into variant: {str(exc).splitlines()[-1][:160]}") from None


def _by_module(keys: list[str], depth: int = 1, shown: int = 6) -> str:
    """``['a.b', 'a.c', 'e']`` → ``'a.* ×2, e ×1'``: which modules a key list touches."""
    groups: dict[str, int] = {}
    for key in keys:
        parts = key.split(".")
        prefix = ".".join(parts[:depth]) + (".*" if len(parts) > depth else "")
        groups[prefix] = groups.get(prefix, 0) + 1
    items = [f"{prefix} ×{count}" for prefix, count in groups.items()]
    return ", ".join(items[:shown]) + (f", +{len(items) - shown} more" if len(items) > shown else "")


def load_checkpoint(path: str | Path, device: str | torch.device = "cpu", **overrides: Any):
    """Rebuild the model a checkpoint describes and load its weights.

    Args:
        path: a ``.safetensors`` checkpoint written by :func:`save_checkpoint`.
        device: where to put the model.
        **overrides: config fields that do not change the weights (e.g. ``propagation_iterations``).

    Returns:
        ``(model, metadata)``; the model is in eval mode.
    """
    from ninet.models.ninet import NINet

    meta = read_metadata(path)
    try:
        config = NINetConfig.from_dict({**meta["config"], **overrides})
    except (ConfigError, TypeError) as exc:
        raise CheckpointError(f"{path}: config in the checkpoint is not valid here ({exc})") from None
    model = NINet(config)
    load_weights(model, path, device)
    return model.to(device).eval(), meta


def export_checkpoint(source: str | Path, target: str | Path, dtype: torch.dtype = torch.float16, **info: Any) -> Path:
    """Copy a checkpoint with its floating-point tensors stored as ``dtype`` (half the size in fp16),
    keeping its metadata and adding ``info``; loading casts back to the model's float32."""
    meta = read_metadata(source)
    tensors = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in read_tensors(source).items()}
    meta = {**meta, **info, "stored_dtype": str(dtype).replace("torch.", "")}
    target = Path(target)
    atomic_write(target, lambda tmp: save_file(tensors, str(tmp), metadata={METADATA_KEY: json.dumps(meta)}))
    return target
