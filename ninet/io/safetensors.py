"""The safetensors file format, checked before a byte of it is trusted: layout, header, tensor table.

A safetensors file is 8 bytes of little-endian header length, a JSON header (tensor name →
dtype, shape, ``[begin, end]`` data offsets; ``__metadata__``: string → string), then the
tensors' bytes. :func:`open_safetensors` refuses a file of another shape by name (missing,
a Git LFS pointer, a pickle / ``torch.save`` file, truncated) and validates the header with
:func:`check_header` before the safetensors library reads any tensor. Nothing is unpickled.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError, safe_open

from ninet.errors import CheckpointError
from ninet.io.files import LFS_POINTER, describe_start

#: safetensors dtypes ninet reads → bytes per element
DTYPE_BYTES = {"BOOL": 1, "U8": 1, "I8": 1, "U16": 2, "I16": 2, "F16": 2, "BF16": 2, "U32": 4, "I32": 4, "F32": 4,
               "U64": 8, "I64": 8, "F64": 8}  # fmt: skip
#: the safetensors format's own limit on the JSON header
MAX_HEADER_BYTES = 100_000_000


def check_file(path: Path) -> None:
    """Refuse what is not a safetensors file at all: missing, not a file, unreadable, a Git LFS
    pointer, too short, or a pickle / ``torch.save`` archive (refused: unpickling runs code).

    Raises:
        CheckpointError: one line starting with the path.
    """
    if not path.exists():
        raise CheckpointError(f"{path}: no such file")
    if not path.is_file():
        raise CheckpointError(f"{path}: not a file")
    try:
        with open(path, "rb") as handle:
            head = handle.read(64)
            size = handle.seek(0, os.SEEK_END)
            if head:
                handle.seek(-1, os.SEEK_END)
            last = handle.read(1)
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if head.startswith(LFS_POINTER):
        raise CheckpointError(f"{path}: a Git LFS pointer, not the weights (run 'git lfs pull')")
    if len(head) < 8:
        raise CheckpointError(f"{path}: too short to be a safetensors file ({len(head)} bytes)")
    # A safetensors file is 8 bytes of header length, then the JSON header: '{'. Its length bytes can
    # look like a pickle's (640 = b"\x80\x02…", 40 = b"(…"), so only a file of another shape is named one.
    safetensors_shaped = head[8:9] == b"{" and 8 + int.from_bytes(head[:8], "little") <= size
    binary_pickle = head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05")
    text_pickle = head[:1] in (b"(", b"c", b"]", b"}") and last == b"."  # protocols 0 and 1 end with STOP
    if not safetensors_shaped and (binary_pickle or text_pickle or head[:4] == b"PK\x03\x04"):
        raise CheckpointError(
            f"{path}: a pickle / torch.save file, refused: unpickling can run arbitrary code;"
            " ninet reads safetensors checkpoints only (convert trusted weights with safetensors.torch.save_file)"
        )


def _invalid(path: Path, problem: str) -> CheckpointError:
    return CheckpointError(f"{path}: not a valid safetensors file: {problem}")


def _no_duplicates(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    keys = [key for key, _ in pairs]
    if len(set(keys)) != len(keys):
        raise ValueError(f"duplicate key {next(k for k in keys if keys.count(k) > 1)!r}")
    return dict(pairs)


def check_header(path: str | Path) -> dict[str, Any]:
    """Validate a safetensors file's layout before any tensor is read; return its parsed header.

    Checks: the declared header length fits in the file (and the format's 100 MB limit), the header
    is one JSON object without duplicate keys, ``__metadata__`` maps strings to strings, every tensor
    has a known dtype, a shape of non-negative integers and ``[begin, end]`` offsets whose span is
    exactly shape × dtype size, the tensors' byte ranges neither overlap nor leave gaps, and the
    data section ends exactly where the last tensor does (no trailing bytes).

    Raises:
        CheckpointError: "PATH: not a valid safetensors file: <the problem>".
    """
    path = Path(path)
    size = path.stat().st_size
    with open(path, "rb") as handle:
        head = handle.read(8)
        declared = int.from_bytes(head, "little")
        if declared > size - 8:
            with open(path, "rb") as again:
                start = again.read(64)
            raise _invalid(
                path,
                f"the header length in its first 8 bytes ({declared} bytes) is larger than the file ({size} bytes): "
                f"truncated, or not safetensors ({describe_start(start)})",
            )
        if declared > MAX_HEADER_BYTES:
            raise _invalid(path, f"a {declared}-byte header exceeds the format's {MAX_HEADER_BYTES}-byte limit")
        raw = handle.read(declared)
    try:
        header = json.loads(raw.decode("utf-8"), object_pairs_hook=_no_duplicates)
    except (UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise _invalid(path, f"the header is not valid JSON ({str(exc)[:120]})") from None
    if not isinstance(header, dict):
        raise _invalid(path, f"the header is a JSON {type(header).__name__}, not an object")
    metadata = header.get("__metadata__", {})
    if not isinstance(metadata, dict) or not all(isinstance(v, str) for v in metadata.values()):
        raise _invalid(path, "__metadata__ must map strings to strings")
    spans = []
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        spans.append((*_tensor_span(path, name, entry), name))
    data_size = size - 8 - declared
    position, previous = 0, None
    for begin, end, name in sorted(spans):
        if begin < position:
            raise _invalid(path, f"the byte ranges of tensors {previous!r} and {name!r} overlap "
                                 f"({name!r} starts at {begin}, before {previous!r} ends at {position})")  # fmt: skip
        if begin > position:
            raise _invalid(path, f"{begin - position} unused bytes before tensor {name!r} (offsets must be contiguous)")
        position, previous = end, name
    if position > data_size:
        raise _invalid(path, f"truncated: the tensors need {position} bytes of data but only {data_size} follow")
    if position < data_size:
        raise _invalid(path, f"{data_size - position} trailing bytes after the last tensor's data")
    return header


def _integers(values: Any) -> bool:
    return isinstance(values, list) and all(type(x) is int and x >= 0 for x in values)  # bool is not an int here


def _tensor_span(path: Path, name: str, entry: Any) -> tuple[int, int]:
    """``(begin, end)`` of one tensor's bytes, after checking its entry is self-consistent."""
    if not isinstance(entry, dict) or set(entry) != {"dtype", "shape", "data_offsets"}:
        raise _invalid(path, f"tensor {name!r}: expected exactly dtype, shape and data_offsets, got {entry!r:.80}")
    dtype, shape, offsets = entry["dtype"], entry["shape"], entry["data_offsets"]
    if dtype not in DTYPE_BYTES:
        raise _invalid(path, f"tensor {name!r}: dtype {dtype!r:.20} is not one ninet reads ({', '.join(DTYPE_BYTES)})")
    if not _integers(shape) or len(shape) > 16:
        raise _invalid(path, f"tensor {name!r}: shape {shape!r:.80} is not a list of at most 16 non-negative integers")
    if not _integers(offsets) or len(offsets) != 2 or offsets[0] > offsets[1]:
        raise _invalid(path, f"tensor {name!r}: data_offsets {offsets!r:.80} are not [begin, end] with begin ≤ end")
    needed = math.prod(shape) * DTYPE_BYTES[dtype]
    if needed != offsets[1] - offsets[0]:
        raise _invalid(path, f"tensor {name!r}: dtype {dtype} and shape {shape} need {needed} bytes, but its "
                             f"data_offsets {offsets} span {offsets[1] - offsets[0]}")  # fmt: skip
    return offsets[0], offsets[1]


def open_safetensors(
    path: str | Path, with_tensors: bool = True, device: str | torch.device = "cpu"
) -> tuple[dict[str, str], dict[str, torch.Tensor]]:
    """``(header metadata, tensors)`` of a safetensors file, after :func:`check_file` and :func:`check_header`.

    Args:
        path: a ``.safetensors`` file.
        with_tensors: False reads the metadata only (the tensors dict is then empty).
        device: where the tensors are loaded.

    Raises:
        CheckpointError: any defect, in one line naming the file.
    """
    path = Path(path)
    check_file(path)
    check_header(path)
    try:
        with safe_open(str(path), framework="pt", device=str(device)) as handle:
            header = handle.metadata() or {}
            tensors = {key: handle.get_tensor(key) for key in handle.keys()} if with_tensors else {}
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"{path}: not a valid safetensors file ({exc})") from None
    return header, tensors
