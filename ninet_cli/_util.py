"""Shared CLI pieces: the consoles and option types."""

from __future__ import annotations

import json
from typing import Any

from rich.console import Console

console = Console(soft_wrap=True)  # paths and specs stay on one line, copyable
err_console = Console(stderr=True, soft_wrap=True)


def print_json(obj: Any) -> None:
    """Plain JSON on stdout (no rich markup), for scripts."""
    print(json.dumps(obj, indent=2, default=str))
