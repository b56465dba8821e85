"""Self-describing checkpoints: safetensors weights with JSON metadata in the header. Never unpickles.

A checkpoint ``model.safetensors`` holds the weights and, under the header key ``ninet``, a JSON
object: format version, variant, the full resolved config (overrides included), ninet and torch
versions, creation time and any metrics. Training state (optimizer, step, RNG) lives in its own
file (:mod:`ninet.train.state`), so a deployable checkpoint carries weights only. The file
format's own checks (layout, header, pickle refusal) are :mod:`ninet.io.safetensors`.
"""

from __future__ import annotations

import json
import platform
import time
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file

from ninet.config import NINetConfig
from ninet.errors import CheckpointError, ConfigError, DataError
from ninet.io.files import atomic_write
from ninet.io.safetensors import open_safetensors

FORMAT_VERSION = 1
METADATA_KEY = "ninet"


def _versions() -> dict[str, str]:
    from ninet._version import __version__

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
    return _write(Path(path), tensors, meta)


def _write(path: Path, tensors: dict[str, torch.Tensor], meta: dict[str, Any]) -> Path:
    """The one writer of the format: ``tensors`` with ``meta`` as JSON under :data:`METADATA_KEY`, atomically."""
    atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata={METADATA_KEY: json.dumps(meta)}))
    return path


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


def read_config(path: str | Path, **overrides: Any) -> NINetConfig:
    """The model config a checkpoint describes, with ``overrides`` (fields that keep the weights) applied.

    Raises:
        CheckpointError: the file is not a ninet checkpoint, or its config is not valid here.
    """
    return _config(path, read_metadata(path), overrides)


def describe_options(overrides: dict[str, Any]) -> str:
    """``{"a": 1, "b": "x"}`` → ``"a=1, b=x"``: config overrides as the reports and errors name them."""
    return ", ".join(f"{k}={v}" for k, v in overrides.items())


def _config(path: str | Path, meta: dict[str, Any], overrides: dict[str, Any]) -> NINetConfig:
    try:
        return NINetConfig.from_stored({**meta["config"], **overrides})
    except (ConfigError, TypeError) as exc:
        if overrides:
            raise CheckpointError(f"{path}: its config with {describe_options(overrides)} is not valid ({exc})") from None
        raise CheckpointError(f"{path}: config in the checkpoint is not valid here ({exc})") from None


def read_tensors(path: str | Path, device: str | torch.device = "cpu") -> dict[str, torch.Tensor]:
    """All tensors of a safetensors file (checked by :func:`ninet.io.safetensors.open_safetensors`)."""
    return open_safetensors(path, device=device)[1]


#: config fields whose increase only adds input channels to existing layers, or a module whose output
#: starts at zero (``grow`` in :func:`load_weights`)
GROWING_FIELDS = ("local_cost_radius", "window_match", "coarse_window_match")
#: the modules a growing field adds whole: a grown model keeps its own initial weights for them
GROWN_MODULES = ("window_match.",)


def grows(stored: NINetConfig, target: NINetConfig) -> bool:
    """Whether a model of config ``target`` is ``stored``'s with inputs added (a :data:`GROWING_FIELDS` field larger).

    Raises:
        ConfigError: a field growing from a non-zero value. The window's channels are laid out around
            its centre (k = −r … r), so r = 3's weights would land on k = −6 … 0 of r = 6: only a
            block appended whole (from 0) leaves the grown model computing what it did. Or another
            field changing the weights' shapes too (e.g. the width): growing would zero-pad those
            tensors silently, where a strict load names them.
    """
    larger = [key for key in GROWING_FIELDS if getattr(target, key) > getattr(stored, key)]
    for key in larger:
        if getattr(stored, key):
            raise ConfigError(f"{key}: a checkpoint grows only from 0, this one has {getattr(stored, key)} (asked for "
                              f"{getattr(target, key)}); keep {getattr(stored, key)} or train from a checkpoint without it")  # fmt: skip
    if larger:
        ungrown = target.replace(**{key: getattr(stored, key) for key in larger})
        changed = sorted(k for k, (a, b) in _shapes(ungrown, stored).items() if a != b)
        if changed:
            raise ConfigError(f"{', '.join(larger)} grows the checkpoint, but other options change the shapes of "
                              f"{len(changed)} of its weights too (e.g. {changed[0]}); change one at a time")  # fmt: skip
    return bool(larger)


def _shapes(*configs: NINetConfig) -> dict[str, tuple]:
    """``{key: (shape in configs[0]'s model, shape in configs[1]'s, …)}`` over every key, built on the meta
    device (no memory); a key a model lacks has shape None there."""
    from ninet.models.ninet import NINet

    with torch.device("meta"):
        states = [NINet(config).state_dict() for config in configs]
    keys = set().union(*states)
    return {key: tuple(tuple(s[key].shape) if key in s else None for s in states) for key in keys}


def grow_tensor(stored: torch.Tensor, shape: torch.Size) -> torch.Tensor | None:
    """``stored`` in the leading slice of a zero tensor of ``shape``: a layer whose inputs (dim 1) or
    outputs (dim 0) were appended starts with the new ones at zero, so it computes what it did.
    None where ``shape`` is not ``stored``'s with only dims 0 and 1 enlarged."""
    if stored.dim() != len(shape) or stored.shape[2:] != shape[2:] or any(a > b for a, b in zip(stored.shape[:2], shape[:2])):
        return None
    grown = stored.new_zeros(shape)
    grown[tuple(slice(0, n) for n in stored.shape)] = stored
    return grown


def load_weights(model: torch.nn.Module, path: str | Path, device: str | torch.device = "cpu", grow: bool = False) -> None:
    """Load ``path``'s weights into ``model`` strictly.

    Args:
        grow: a tensor the model has widened (:func:`grow_tensor`: more input or output channels) loads
            into its leading channels, the rest zero, and a module of :data:`GROWN_MODULES` the
            checkpoint lacks keeps the model's initial weights (its output starts at zero); for a model built with a
            :data:`GROWING_FIELDS` field larger than the checkpoint's (:func:`grows`).

    Raises:
        CheckpointError: naming missing, unexpected and shape-mismatched keys.
    """
    tensors = read_tensors(path, device)
    expected = model.state_dict()
    if grow:
        for key in set(expected) & set(tensors):
            if expected[key].shape != tensors[key].shape:
                grown = grow_tensor(tensors[key], expected[key].shape)
                if grown is not None:  # any other mismatch is named below
                    tensors[key] = grown
        for key in set(expected) - set(tensors):
            if key.startswith(GROWN_MODULES):
                tensors[key] = expected[key]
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
    model = NINet(_config(path, meta, overrides))
    try:
        load_weights(model, path, device)
    except CheckpointError as exc:
        if not overrides:
            raise
        raise CheckpointError(f"{exc}: {describe_options(overrides)} changes the weights, only options that keep them apply here") from None
    return model.to(device).eval(), meta


def export_checkpoint(source: str | Path, target: str | Path, dtype: torch.dtype = torch.float16, **info: Any) -> Path:
    """Copy a checkpoint with its floating-point tensors stored as ``dtype`` (half the size in fp16),
    keeping its metadata and adding ``info``; loading casts back to the model's float32."""
    meta = read_metadata(source)
    tensors = {k: (v.to(dtype) if v.is_floating_point() else v) for k, v in read_tensors(source).items()}
    meta = {**meta, **info, "stored_dtype": str(dtype).replace("torch.", "")}
    return _write(Path(target), tensors, meta)


def average_checkpoints(sources: list[str | Path], target: str | Path, **info: Any) -> Path:
    """Write the uniform average of several checkpoints of one model (weight averaging, Izmailov et al. 2018).

    Every floating-point tensor is the mean of the sources' (accumulated in float64, stored in the widest
    of their dtypes: an fp16 export averaged with training checkpoints comes out float32), BatchNorm
    running statistics included; integer tensors (BatchNorm's batch counters)
    are the last source's. The metadata is the last source's, with its metrics dropped (they described
    that source) and ``averaged_from`` listing each source's path and step.

    Raises:
        CheckpointError: fewer than two sources, or sources whose configs or tensor names, shapes or
            kinds (floating or integer) differ (naming the first that differs from the first source).
        DataError: ``target`` cannot be written, or is one of the sources (checked before anything is read).
    """
    from ninet.io.files import check_output_file

    if len(sources) < 2:
        raise CheckpointError(f"averaging needs at least two checkpoints, got {len(sources)}")
    target = check_output_file(target, (".safetensors",), "checkpoint")
    if target.resolve() in {Path(path).resolve() for path in sources}:
        raise DataError(f"{target}: is one of the checkpoints to average; write the average elsewhere")
    metas = [read_metadata(path) for path in sources]
    first, tensors = Path(sources[0]), read_tensors(sources[0])
    sums = {k: v.double() if v.is_floating_point() else v for k, v in tensors.items()}
    dtypes = {k: v.dtype for k, v in tensors.items()}
    for path, meta in zip(sources[1:], metas[1:]):
        if meta["config"] != metas[0]["config"]:
            differ = sorted(k for k in {**meta["config"], **metas[0]["config"]} if meta["config"].get(k) != metas[0]["config"].get(k))
            raise CheckpointError(f"{path}: config differs from {first}'s ({', '.join(differ[:4])}); only one model's checkpoints average")
        other = read_tensors(path)
        if {k: (v.shape, v.is_floating_point() or v.dtype) for k, v in other.items()} != {
            k: (v.shape, v.is_floating_point() or v.dtype) for k, v in tensors.items()
        }:
            raise CheckpointError(f"{path}: tensor names, shapes or kinds differ from {first}'s")
        for key, value in other.items():
            if value.is_floating_point():
                dtypes[key] = torch.promote_types(dtypes[key], value.dtype)
                sums[key] = sums[key] + value.double()
            else:
                sums[key] = value
    averaged = {k: (v / len(sources)).to(dtypes[k]) if v.is_floating_point() else v for k, v in sums.items()}
    meta = {
        **metas[-1],
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        "metrics": {},
        "averaged_from": [{"path": str(path), "step": meta.get("step")} for path, meta in zip(sources, metas)],
        **info,
    }
    meta.pop("stored_dtype", None)
    stored = {dtype for dtype in dtypes.values() if dtype.is_floating_point and dtype != torch.float32}
    if stored:  # every source exported at a lower precision (export_checkpoint): say so, as it does
        meta["stored_dtype"] = str(max(stored, key=lambda d: torch.finfo(d).bits)).replace("torch.", "")
    return _write(target, averaged, meta)


def set_options(source: str | Path, target: str | Path, **overrides: Any) -> Path:
    """Copy a checkpoint with config options that keep its weights changed (e.g. ``window_match_steps``):
    the same tensors, the config it now describes, and ``options_set`` recording what changed from what.

    Raises:
        CheckpointError: an option that is unknown, invalid with the rest of the config, or changes the
            weights (the copy is loaded as :func:`load_checkpoint` would, before anything is written).
        DataError: ``target`` cannot be written, or is ``source``.
    """
    from ninet.io.files import check_output_file

    target = check_output_file(target, (".safetensors",), "checkpoint")
    if target.resolve() == Path(source).resolve():
        raise DataError(f"{target}: is the checkpoint to copy; write the copy elsewhere")
    model, meta = load_checkpoint(source, **overrides)
    before = _config(source, meta, {}).to_dict()  # a field the stored config predates: the behaviour it had
    changed = {k: {"from": before[k], "to": v} for k, v in overrides.items()}
    meta = {**meta, "config": model.config.to_dict(), "options_set": [*meta.get("options_set", []), changed]}
    return _write(target, read_tensors(source), meta)
