"""Self-describing checkpoints: safetensors weights with JSON metadata in the header. Never unpickles.

A checkpoint ``model.safetensors`` holds the weights and, under the header key ``ninet``, a JSON
object: format version, variant, the full resolved config (overrides included), ninet and torch
versions, creation time and any metrics. Training state (optimizer, step, RNG) lives in its own
file (:mod:`ninet.training_state`), so a deployable checkpoint carries weights only.
"""

from __future__ import annotations

import json
import os
import platform
import tempfile
import time
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open
from safetensors.torch import save_file

from ninet.config import NINetConfig
from ninet.errors import CheckpointError, ConfigError

FORMAT_VERSION = 1
METADATA_KEY = "ninet"
_LFS_POINTER = b"version https://git-lfs"


def _versions() -> dict[str, str]:
    from ninet import __version__

    return {"ninet": __version__, "torch": torch.__version__, "python": platform.python_version()}


def atomic_write(path: Path, write) -> None:
    """Call ``write(tmp_path)``, fsync, then rename over ``path``: a reader never sees a torn file."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        write(Path(tmp))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; a checkpoint is an ordinary file
        with open(tmp, "rb+") as handle:
            os.fsync(handle.fileno())
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)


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
    with open(path, "rb") as handle:
        head = handle.read(64)
    if head.startswith(_LFS_POINTER):
        raise CheckpointError(f"{path}: a Git LFS pointer, not the weights (run 'git lfs pull')")
    if len(head) < 8:
        raise CheckpointError(f"{path}: too short to be a safetensors file ({len(head)} bytes)")
    if head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05") or head[:4] == b"PK\x03\x04":
        raise CheckpointError(
            f"{path}: a pickle / torch.save file, refused: unpickling can run arbitrary code;"
            " ninet reads safetensors checkpoints only (convert trusted weights with safetensors.torch.save_file)"
        )


def open_safetensors(
    path: str | Path, with_tensors: bool = True, device: str | torch.device = "cpu"
) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    """``(header metadata, tensors)`` of a safetensors file; any defect → CheckpointError naming the file."""
    path = Path(path)
    _check_file(path)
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
    except json.JSONDecodeError as exc:
        raise CheckpointError(f"{path}: corrupt ninet metadata ({exc})") from None
    if not isinstance(meta, dict) or not isinstance(meta.get("config"), dict):
        raise CheckpointError(f"{path}: ninet metadata has no config")
    if meta.get("format_version", 0) > FORMAT_VERSION:
        raise CheckpointError(f"{path}: format version {meta['format_version']} is newer than this ninet reads ({FORMAT_VERSION})")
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
    model.load_state_dict(tensors, strict=True)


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
