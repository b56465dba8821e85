"""Shared CLI pieces: the consoles and option types."""

from __future__ import annotations

import json
from typing import Annotated, Any, Optional

import typer
from rich.console import Console

from ninet.errors import ConfigError, DataError

console = Console(soft_wrap=True)  # paths and specs stay on one line, copyable
err_console = Console(stderr=True, soft_wrap=True)


def print_json(obj: Any) -> None:
    """Plain JSON on stdout (no rich markup), for scripts."""
    print(json.dumps(obj, indent=2, default=str))


def plural(count: int, noun: str, many: str | None = None) -> str:
    """``plural(1, "image")`` → "1 image", ``plural(3, "image")`` → "3 images"."""
    return f"{count} {noun if count == 1 else (many or noun + 's')}"


def parse_size(text: str) -> tuple[int, int]:
    """``"320x640"`` → (320, 640)."""
    try:
        height, width = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise DataError(f"size '{text}' is not HxW (e.g. 320x640)") from None
    if height < 16 or width < 16:
        raise DataError(f"size '{text}' is too small (at least 16x16)")
    return height, width


# -- options shared by several commands: declared once, used as ``precision: Precision = "auto"`` --

PRECISIONS = ("auto", "fp32", "bf16", "fp16")


def _check_precision(value: str) -> str:
    if value not in PRECISIONS:
        raise typer.BadParameter(f"'{value}' is not one of {', '.join(PRECISIONS)}")
    return value


def _check_device(value: str) -> str:
    name = value.strip().lower()
    kind, _, index = name.partition(":")
    if kind not in ("auto", "cpu", "cuda") or (index and (kind != "cuda" or not index.isdigit())):
        raise typer.BadParameter(f"'{value}' is not auto, cpu, cuda or cuda:N")
    return name


Precision = Annotated[
    str,
    typer.Option(
        help="auto (bf16 on CPUs with native bf16, else fp32; fp16 autocast on CUDA) | fp32 | bf16 | fp16 (CUDA).",
        callback=_check_precision,
    ),
]
Device = Annotated[str, typer.Option(help="auto | cpu | cuda | cuda:N.", callback=_check_device)]


def parse_assignments(items: list[str], option: str = "--set") -> dict[str, object]:
    """``["a=1", "b=true", "c=nlspn"]`` → ``{"a": 1, "b": True, "c": "nlspn"}``: JSON scalars, else text."""
    import json

    values: dict[str, object] = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise ConfigError(f"{option} '{item}': expected KEY=VALUE")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            value = text
        if isinstance(value, (list, dict)) or value is None:
            raise ConfigError(f"{option} '{item}': VALUE must be a number, true/false or text")
        values[key.strip()] = value
    return values


#: ``--set`` of infer and eval: config options that keep the checkpoint's weights
KeepWeightsSetOption = Annotated[Optional[list[str]], typer.Option("--set", help=(
    "KEY=VALUE, repeatable: a config option that keeps the checkpoint's weights, e.g. window_match_steps=1,1,1,1"
    " (the bundled model at about half the CPU time, less precise) or propagation_iterations=2."
))]  # fmt: skip
