"""Training state (optimizer, scheduler, step, RNG …) in its own safetensors file, next to the weights.

Nested Python state (dicts with str or int keys, lists, tuples, numbers, strings, tensors) is split
into a flat tensor table and a JSON skeleton stored in the header; nothing is pickled.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import save_file

from ninet.errors import CheckpointError
from ninet.io.files import atomic_write
from ninet.io.safetensors import open_safetensors

STATE_KEY = "ninet_training_state"


def _encode(obj: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if isinstance(obj, torch.Tensor):
        key = f"t{len(tensors)}"
        tensors[key] = obj.detach().to("cpu").contiguous()
        return {"__tensor__": key}
    if isinstance(obj, dict):
        if all(isinstance(k, str) for k in obj):
            return {"__dict__": {k: _encode(v, tensors) for k, v in obj.items()}}
        if all(isinstance(k, int) and not isinstance(k, bool) for k in obj):
            return {"__intdict__": [[k, _encode(v, tensors)] for k, v in obj.items()]}
        raise CheckpointError("training state: dict keys must be all str or all int")
    if isinstance(obj, (list, tuple)):
        return {"__list__" if isinstance(obj, list) else "__tuple__": [_encode(v, tensors) for v in obj]}
    if obj is None or isinstance(obj, (bool, int, float, str)):
        return obj
    raise CheckpointError(f"training state: cannot store a {type(obj).__name__}")


def _decode(obj: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if not isinstance(obj, dict):
        return obj
    if "__tensor__" in obj:
        return tensors[obj["__tensor__"]]
    if "__dict__" in obj:
        return {k: _decode(v, tensors) for k, v in obj["__dict__"].items()}
    if "__intdict__" in obj:
        return {int(k): _decode(v, tensors) for k, v in obj["__intdict__"]}
    if "__list__" in obj:
        return [_decode(v, tensors) for v in obj["__list__"]]
    if "__tuple__" in obj:
        return tuple(_decode(v, tensors) for v in obj["__tuple__"])
    raise CheckpointError("training state: unknown node in the skeleton")


def save_training_state(path: str | Path, state: dict[str, Any]) -> Path:
    """Write ``state`` (e.g. ``{"optimizer": opt.state_dict(), "step": 10}``) to ``path`` atomically."""
    tensors: dict[str, torch.Tensor] = {}
    skeleton = _encode(state, tensors)
    path = Path(path)
    atomic_write(path, lambda tmp: save_file(tensors, str(tmp), metadata={STATE_KEY: json.dumps(skeleton)}))
    return path


def load_training_state(path: str | Path) -> dict[str, Any]:
    """Read back what :func:`save_training_state` wrote, tensors on the CPU."""
    path = Path(path)
    header, tensors = open_safetensors(path)
    if STATE_KEY not in header:
        raise CheckpointError(f"{path}: not a ninet training-state file")
    try:
        return _decode(json.loads(header[STATE_KEY]), tensors)
    except (json.JSONDecodeError, KeyError, TypeError, ValueError, RecursionError) as exc:
        raise CheckpointError(f"{path}: corrupt training-state skeleton ({exc})") from None
