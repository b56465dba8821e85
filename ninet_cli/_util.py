"""Shared CLI pieces: the consoles and option types."""

from __future__ import annotations

import json
from typing import Any

from rich.console import Console

from ninet.errors import DataError

console = Console(soft_wrap=True)  # paths and specs stay on one line, copyable
err_console = Console(stderr=True, soft_wrap=True)


def print_json(obj: Any) -> None:
    """Plain JSON on stdout (no rich markup), for scripts."""
    print(json.dumps(obj, indent=2, default=str))


def parse_size(text: str) -> tuple[int, int]:
    """``"320x640"`` → (320, 640)."""
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise DataError(f"size '{text}' is not HxW (e.g. 320x640)") from None
    if height < 16 or width < 16:
        raise DataError(f"size '{text}' is too small (at least 16x16)")
    return height, width
