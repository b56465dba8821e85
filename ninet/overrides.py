"""One reading of a dataclass field's value from text: ``--augment KEY=VALUE`` and a synth spec's ``@KEY=VALUE``.

A field's default decides what its text means: a number field takes a number (a whole number where the
default is an ``int``), a boolean ``true`` or ``false``, a range field (a ``(min, max)`` default) takes ``min:max`` — the colon because a
spec's parts are joined by commas; ``min,max`` is read too where no spec is around it (``--augment``).
"""

from __future__ import annotations

from typing import Any

#: what a range field's text looks like, for messages
RANGE_SYNTAX = "min:max"


def parse_range(value: Any, kind: type = float) -> tuple:
    """``"min:max"`` (or ``"min,max"``, or a pair) → ``(min, max)`` of ``kind``.

    Raises:
        ValueError: not two numbers, or min > max.
    """
    if isinstance(value, str):
        parts = value.replace(",", ":").split(":")
    elif isinstance(value, (list, tuple)):
        parts = list(value)
    else:
        raise ValueError(f"not a range: {value!r}")
    if len(parts) != 2:
        raise ValueError(f"not a range: {value!r}")
    pair = tuple(_number(v, kind) for v in parts)
    if not pair[0] <= pair[1]:
        raise ValueError(f"min > max: {value!r}")
    return pair


def parse_field(default: Any, value: Any, is_range: bool = False) -> Any:
    """``value`` (text or already a value) read as the field whose default is ``default``.

    Args:
        default: the field's default; a tuple makes it a range of the tuple's element type.
        value: the text (or number / pair) given.
        is_range: a range field whose default is not a tuple (e.g. ``None`` for "off").

    Raises:
        ValueError: with :func:`describe`'s kind the text was not.
    """
    if isinstance(default, bool):
        if isinstance(value, bool):
            return value
        if str(value).lower() in ("true", "false"):
            return str(value).lower() == "true"
        raise ValueError(f"not true or false: {value!r}")
    if isinstance(default, tuple) or is_range:
        return parse_range(value, _range_kind(default))
    return _number(value, int if isinstance(default, int) else float)


def describe(default: Any, is_range: bool = False) -> str:
    """What :func:`parse_field` expects for this default, for a one-line message."""
    if isinstance(default, bool):
        return "true or false"
    if isinstance(default, tuple) or is_range:
        return RANGE_SYNTAX + (" (whole numbers)" if _range_kind(default) is int else "")
    return "a whole number" if isinstance(default, int) else "a number"


def _range_kind(default: Any) -> type:
    """int for a range whose default holds whole numbers (e.g. ``(4, 14)``), else float."""
    return int if isinstance(default, tuple) and all(isinstance(v, int) and not isinstance(v, bool) for v in default) else float


def _number(value: Any, kind: type) -> int | float:
    if isinstance(value, bool):
        raise ValueError("a boolean is not a number")
    if kind is int:
        number = float(value)
        if not number.is_integer():
            raise ValueError(f"not a whole number: {value!r}")
        return int(number)
    return float(value)
