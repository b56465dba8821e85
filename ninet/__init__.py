"""ninet: NINet stereo matching ("Digging Into Normal Incorporated Stereo Matching", ACM MM 2022).

>>> import ninet
>>> model = ninet.create_model("arl-ndp")          # lite width by default
>>> out = model(left, right)                      # (B, 3, H, W) in [0, 1], any H, W  # doctest: +SKIP
>>> out.disparity.shape                           # (B, 1, H, W), pixels              # doctest: +SKIP

The names below load on first use (PEP 562), so ``import ninet.errors`` or the CLI's ``--help``
does not pay for importing torch.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

from ninet._version import __version__
from ninet.errors import CheckpointError, ConfigError, DataError, NinetError, ShapeError, UnknownVariantError

#: public name → the module that defines it
_LAZY = {
    "load_checkpoint": "ninet.checkpoint",
    "read_metadata": "ninet.checkpoint",
    "save_checkpoint": "ninet.checkpoint",
    "WIDTHS": "ninet.config",
    "NINetConfig": "ninet.config",
    "DEFAULT_VARIANT": "ninet.registry",
    "create_model": "ninet.registry",
    "get_config": "ninet.registry",
    "list_variants": "ninet.registry",
}

if TYPE_CHECKING:  # for type checkers and IDEs: the same names, eagerly
    from ninet.checkpoint import load_checkpoint, read_metadata, save_checkpoint
    from ninet.config import WIDTHS, NINetConfig
    from ninet.registry import DEFAULT_VARIANT, create_model, get_config, list_variants


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'ninet' has no attribute '{name}'")
    value = getattr(import_module(module), name)
    globals()[name] = value  # later lookups are plain attribute reads
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "DEFAULT_VARIANT",
    "WIDTHS",
    "CheckpointError",
    "ConfigError",
    "DataError",
    "NINetConfig",
    "NinetError",
    "ShapeError",
    "UnknownVariantError",
    "__version__",
    "create_model",
    "get_config",
    "list_variants",
    "load_checkpoint",
    "read_metadata",
    "save_checkpoint",
]
