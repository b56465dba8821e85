"""The model zoo: variant records registered once by name, and the one builder that turns them into models.

Each variant is a TOML file in ``variants/`` (installed as the ``ninet.variants`` package data),
named by its file name (``variants/arl-ndp.toml`` is variant ``arl-ndp``; the record never
states its own name):

.. code-block:: toml

    paper_row = "NINet"
    table1_row = 9
    max_disp = 192
    [modules]
    normal_branch = true
    attention = true
    dynamic_filtering = true
    propagation = "nonlocal"

``table1_row`` is the record's position in the paper's Table 1 (the listing order); any further
top-level key (e.g. ``propagation_iterations = 2``) is a :class:`NINetConfig` option.
"""

from __future__ import annotations

import functools
import math
import os
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from ninet.config import NINetConfig
from ninet.errors import ConfigError, UnknownVariantError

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


def variant_name(source: str | os.PathLike) -> str:
    """A variant's name: its record's file name without ``.toml`` (``variants/arl-ndp.toml`` → ``arl-ndp``)."""
    return Path(source).name.removesuffix(".toml")


def parse_variant(text: str, source: str) -> NINetConfig:
    """Parse one variant record (TOML text) into a config.

    Args:
        text: the record.
        source: its file's path: it names the variant (:func:`variant_name`) and the errors.
    """
    return _record(text, source)[1]


def _record(text: str, source: str) -> tuple[int | None, NINetConfig]:
    """``(table1_row or None, config)`` of one record."""
    if text.count("[") + text.count("{") > MAX_NESTING and _nesting(text) > MAX_NESTING:
        raise ConfigError(f"{source}: not a variant record: arrays or tables nested more than {MAX_NESTING} deep")
    try:
        data = tomllib.loads(text)
    except ValueError as exc:  # TOMLDecodeError, or an integer of more than 4300 digits
        raise ConfigError(f"{source}: not valid TOML ({str(exc)[:160]})") from None
    except RecursionError:
        raise ConfigError(f"{source}: not valid TOML (arrays or tables nested too deeply)") from None
    name = variant_name(source)
    if "name" in data:
        raise ConfigError(f"{source}: a variant is named by its file name ('{name}'): remove the name field")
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
    if "max_disp" not in data:
        raise ConfigError(f"{source}: must state max_disp")
    row = data.pop("table1_row", None)
    if row is not None and (isinstance(row, bool) or not isinstance(row, int) or row < 1):
        raise ConfigError(f"{source}: table1_row must be a positive integer, got {row!r:.40}")
    try:
        return row, NINetConfig.from_dict({**data, **modules, "name": name})
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def decode_variant(data: bytes, source: str) -> NINetConfig:
    """Parse a variant record from a file's bytes: an empty file, a Git LFS pointer, an HTML page or
    bytes that are not UTF-8 are refused by name before the TOML parser sees them."""
    return parse_variant(_text(data, source), source)


def _text(data: bytes, source: str) -> str:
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
    return text.removeprefix("\ufeff")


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
    """Every bundled record by name, in Table 1's order (``table1_row``; records without one after, by name)."""
    found: list[tuple[int | float, str, NINetConfig]] = []
    for entry in resources.files("ninet.variants").iterdir():
        if entry.name.endswith(".toml"):
            source = f"variants/{entry.name}"
            row, config = _record(_text(entry.read_bytes(), source), source)
            found.append((math.inf if row is None else row, config.name, config))
    return {name: config for _, name, config in sorted(found, key=lambda item: item[:2])}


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


def create_model(variant: str | NINetConfig = DEFAULT_VARIANT, **overrides: Any):
    """Build a NINet from a variant name (default: NINet, arl-ndp, at the ``lite`` width) or a resolved config.

    Args:
        variant: a registered name (:func:`list_variants`) or a :class:`NINetConfig`, e.g. a
            training run's ``TrainConfig.model`` or a checkpoint's config.
        **overrides: config fields to change.

    Example:
        >>> model = create_model("baseline", width="lite", max_disp=96)
        >>> type(model).__name__
        'NINet'
        >>> create_model(model.config).config == model.config
        True
    """
    from ninet.models.ninet import NINet

    if isinstance(variant, NINetConfig):
        return NINet(variant.replace(**overrides) if overrides else variant)
    return NINet(get_config(variant, **overrides))
