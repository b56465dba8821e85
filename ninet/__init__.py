"""ninet: NINet stereo matching ("Digging Into Normal Incorporated Stereo Matching", ACM MM 2022).

>>> import ninet
>>> model = ninet.create_model("arl-ndp")          # lite width by default
>>> out = model(left, right)                      # (B, 3, H, W) in [0, 1], any H, W  # doctest: +SKIP
>>> out.disparity.shape                           # (B, 1, H, W), pixels              # doctest: +SKIP
"""

from ninet.checkpoint import load_checkpoint, read_metadata, save_checkpoint
from ninet.config import WIDTHS, NINetConfig
from ninet.errors import CheckpointError, ConfigError, DataError, NinetError, ShapeError, UnknownVariantError
from ninet.registry import DEFAULT_VARIANT, create_model, get_config, list_variants

__version__ = "0.1.0"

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
    "create_model",
    "get_config",
    "list_variants",
    "load_checkpoint",
    "read_metadata",
    "save_checkpoint",
]
