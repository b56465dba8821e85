"""The model zoo: variant records registered once by name, and the one builder that turns them into models.

Each variant is a TOML file in ``variants/`` (installed as the ``ninet.variants`` package data):

.. code-block:: toml

    name = "arl-ndp"
    paper_row = "NINet"
    max_disp = 192
    [modules]
    normal_branch = true
    attention = true
    dynamic_filtering = true
    propagation = "nonlocal"

Any further top-level key (e.g. ``propagation_iterations = 2``) is a :class:`NINetConfig` option.
"""

from __future__ import annotations

import functools
import tomllib
from importlib import resources
from typing import Any

from ninet.config import NINetConfig
from ninet.errors import ConfigError, UnknownVariantError

#: Table 1's order, used for listing.
TABLE1_ORDER = ("baseline", "r", "rd", "ra", "arl", "ldp", "ndp", "arl-ldp", "arl-ndp")
DEFAULT_VARIANT = "arl-ndp"
_MODULE_KEYS = ("normal_branch", "attention", "dynamic_filtering", "propagation")


def parse_variant(text: str, source: str) -> NINetConfig:
    """Parse one variant record (TOML text) into a config; ``source`` names it in errors."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{source}: not valid TOML ({exc})") from None
    modules = data.pop("modules", None)
    if not isinstance(modules, dict):
        raise ConfigError(f"{source}: missing [modules] table")
    missing = [key for key in _MODULE_KEYS if key not in modules]
    extra = sorted(set(modules) - set(_MODULE_KEYS))
    if missing or extra:
        raise ConfigError(
            f"{source}: [modules] must set exactly {', '.join(_MODULE_KEYS)}"
            + (f"; missing {', '.join(missing)}" if missing else "")
            + (f"; unknown {', '.join(extra)}" if extra else "")
        )
    if "name" not in data or "max_disp" not in data:
        raise ConfigError(f"{source}: must state name and max_disp")
    try:
        return NINetConfig.from_dict({**data, **modules})
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


@functools.cache
def _registry() -> dict[str, NINetConfig]:
    found: dict[str, NINetConfig] = {}
    for entry in resources.files("ninet.variants").iterdir():
        if not entry.name.endswith(".toml"):
            continue
        config = parse_variant(entry.read_text(encoding="utf-8"), f"variants/{entry.name}")
        if entry.name != f"{config.name}.toml":
            raise ConfigError(f"variants/{entry.name}: name '{config.name}' does not match the file name")
        found[config.name] = config
    order = {name: i for i, name in enumerate(TABLE1_ORDER)}
    return dict(sorted(found.items(), key=lambda item: (order.get(item[0], len(order)), item[0])))


def list_variants() -> list[str]:
    """Names of the registered variants, in Table 1's order."""
    return list(_registry())


def get_config(name: str, **overrides: Any) -> NINetConfig:
    """The resolved config of variant ``name`` with ``overrides`` applied.

    Raises:
        UnknownVariantError: listing the known names.
        ConfigError: an unknown or ill-typed override.
    """
    registry = _registry()
    if name not in registry:
        raise UnknownVariantError(name, list(registry))
    if "name" in overrides:
        raise ConfigError("'name' is not an override: pick another variant instead")
    return registry[name].replace(**overrides) if overrides else registry[name]


def create_model(name: str = DEFAULT_VARIANT, **overrides: Any):
    """Build variant ``name`` (default: NINet, arl-ndp) at the default ``lite`` width.

    Example:
        >>> model = create_model("baseline", width="lite", max_disp=96)
        >>> type(model).__name__
        'NINet'
    """
    from ninet.models.ninet import NINet

    return NINet(get_config(name, **overrides))
