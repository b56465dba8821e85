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
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from ninet.config import NINetConfig
from ninet.errors import ConfigError, UnknownVariantError

#: Table 1's order, used for listing.
TABLE1_ORDER = ("baseline", "r", "rd", "ra", "arl", "ldp", "ndp", "arl-ldp", "arl-ndp")
DEFAULT_VARIANT = "arl-ndp"
_MODULE_KEYS = ("normal_branch", "attention", "dynamic_filtering", "propagation")
_LFS_POINTER = b"version https://git-lfs"


#: deepest nesting of arrays and inline tables a variant record may use (it needs 2)
MAX_NESTING = 32


def _nesting(text: str) -> int:
    """The deepest ``[``/``{`` nesting of TOML text, outside strings and comments (tomllib recurses per level)."""
    depth = deepest = 0
    quote = None
    i = 0
    while i < len(text):
        c = text[i]
        if quote:
            if c == "\\" and quote in ('"', '"""'):
                i += 2
                continue
            if text.startswith(quote, i):
                i += len(quote)
                quote = None
                continue
        elif c == "#":
            end = text.find("\n", i)
            i = len(text) if end < 0 else end
            continue
        elif c in "\"'":
            quote = c * 3 if text.startswith(c * 3, i) else c
            i += len(quote)
            continue
        elif c in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif c in "]}":
            depth -= 1
        i += 1
    return deepest


def parse_variant(text: str, source: str) -> NINetConfig:
    """Parse one variant record (TOML text) into a config; ``source`` names it in errors."""
    if text.count("[") + text.count("{") > MAX_NESTING and _nesting(text) > MAX_NESTING:
        raise ConfigError(f"{source}: not a variant record: arrays or tables nested more than {MAX_NESTING} deep")
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise ConfigError(f"{source}: not valid TOML ({str(exc)[:160]})") from None
    except RecursionError:
        raise ConfigError(f"{source}: not valid TOML (arrays or tables nested too deeply)") from None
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


def decode_variant(data: bytes, source: str) -> NINetConfig:
    """Parse a variant record from a file's bytes: an empty file, a Git LFS pointer, an HTML page or
    bytes that are not UTF-8 are refused by name before the TOML parser sees them."""
    if not data.strip():
        raise ConfigError(f"{source}: empty variant file")
    if data.startswith(_LFS_POINTER):
        raise ConfigError(f"{source}: a Git LFS pointer, not the variant record (run 'git lfs pull')")
    if data.lstrip(b"\xef\xbb\xbf \t\r\n")[:1] == b"<":
        raise ConfigError(f"{source}: an HTML/XML page (a failed download?), not a TOML variant record")
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{source}: not UTF-8 text (byte {exc.start}), not a TOML variant record") from None
    return parse_variant(text.removeprefix("\ufeff"), source)


def read_variant(path: str | os.PathLike) -> NINetConfig:
    """Read one variant file (a TOML record like ``variants/arl-ndp.toml``) into a config.

    Raises:
        ConfigError: one line starting with the path: missing file, a directory, unreadable,
        empty, a Git LFS pointer, an HTML page, not UTF-8, not TOML, or not a valid record.
    """
    path = Path(path)
    if path.is_dir():
        raise ConfigError(f"{path}: is a directory, expected a variant .toml file")
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file (expected a variant .toml file)") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    return decode_variant(data, str(path))


@functools.cache
def _registry() -> dict[str, NINetConfig]:
    found: dict[str, NINetConfig] = {}
    for entry in resources.files("ninet.variants").iterdir():
        if not entry.name.endswith(".toml"):
            continue
        config = decode_variant(entry.read_bytes(), f"variants/{entry.name}")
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
