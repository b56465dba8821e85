"""Hypothesis strategies that turn one valid sample into a hostile one.

Every strategy yields a :class:`Mutant`: the bytes to write (or ``None``: a directory where the
file should be), the mutator's name, and whether every reader must refuse it (``must_fail``)
or must accept it (``must_pass``, e.g. a PFM whose scale sign was flipped is still a PFM).

Generic mutators work on any bytes (truncation, bit flips, empty file, HTML error page, Git LFS
pointer, directory); format-aware ones rewrite a header field with a huge size, flip a PFM's
scale sign or write NaN/inf into a float payload.
"""

from __future__ import annotations

import json
import re
import struct
import zlib
from collections.abc import Callable

import numpy as np
from hypothesis import strategies as st

HTML_PAGE = b"<!DOCTYPE html>\n<html><head><title>404 Not Found</title></head><body><h1>Not Found</h1></body></html>\n"
LFS_POINTER = (
    b"version https://git-lfs.github.com/spec/v1\n"
    b"oid sha256:4d7a214614ab2935c943f9e0ff69d22eadbb8f32b1258daaa5e2ca24d17e2393\nsize 1311752\n"
)
#: NaN (quiet, signalling, negative), +inf, -inf as float32 bit patterns
SPECIAL_FLOAT32_BITS = (0x7FC00000, 0x7F800001, 0xFFC12345, 0x7F800000, 0xFF800000)
SPECIAL_WORDS = ("nan", "NaN", "inf", "-inf", "+Infinity", "1e999")


class Mutant:
    """One hostile input: ``data`` (None: a directory in place of the file), how it was made.

    A plain class, not a dataclass, so that hypothesis reports a failing example by its short repr."""

    __slots__ = ("data", "must_fail", "must_pass", "mutator")

    def __init__(self, mutator: str, data: bytes | None, must_fail: bool = False, must_pass: bool = False):
        self.mutator, self.data, self.must_fail, self.must_pass = mutator, data, must_fail, must_pass

    def __repr__(self) -> str:  # hypothesis prints this for a failing example
        size = "directory" if self.data is None else f"{len(self.data)} bytes, starting {self.data[:48]!r}"
        return f"Mutant({self.mutator}: {size})"


#: a format-aware rewrite: (seed, draw) → the mutated bytes
Rewrite = Callable[[bytes, Callable], bytes]


def generic(seed: bytes, truncation_fails: bool = False) -> st.SearchStrategy[Mutant]:
    """Mutators every file type gets."""
    cut = lambda n: Mutant(f"truncate@{n}", seed[:n], must_fail=truncation_fails or n == 0)
    # anywhere, or within the first 64 bytes (where the headers, and the header parsers' bugs, are)
    truncated = st.one_of(st.integers(0, max(0, len(seed) - 1)), st.integers(0, min(64, len(seed) - 1))).map(cut)
    constants = st.sampled_from(
        [
            Mutant("empty", b"", must_fail=True),
            Mutant("html", HTML_PAGE, must_fail=True),
            Mutant("lfs-pointer", LFS_POINTER, must_fail=True),
            Mutant("directory", None, must_fail=True),
        ]
    )
    return st.one_of(truncated, bit_flips(seed), constants)


def bit_flips(seed: bytes, start: int = 0, end: int | None = None, label: str = "flip") -> st.SearchStrategy[Mutant]:
    """1–8 random bits flipped in ``seed[start:end]``."""
    end = len(seed) if end is None else min(end, len(seed))
    if end <= start:
        return st.just(Mutant(label, seed))
    positions = st.lists(st.tuples(st.integers(start, end - 1), st.integers(0, 7)), min_size=1, max_size=8)

    def flip(bits: list[tuple[int, int]]) -> Mutant:
        data = bytearray(seed)
        for index, bit in bits:
            data[index] ^= 1 << bit
        return Mutant(f"{label}×{len(bits)}", bytes(data))

    return positions.map(flip)


def rewritten(seed: bytes, name: str, rewrite: Rewrite, must_fail: bool = False, must_pass: bool = False):
    """A format-aware rewrite of ``seed`` as a strategy."""

    @st.composite
    def build(draw):
        return Mutant(name, rewrite(seed, draw), must_fail=must_fail, must_pass=must_pass)

    return build()


# --- huge declared sizes, per format -------------------------------------------------------------


def huge_side(draw, bits: int = 31) -> int:
    return draw(st.one_of(st.integers(2**15, 2**bits - 1), st.sampled_from([2**bits - 1, 65535, 100_001])))


def png_huge(seed: bytes, draw) -> bytes:
    """IHDR width and/or height set huge, with the CRC recomputed (so only the size check can refuse it)."""
    width, height = struct.unpack(">II", seed[16:24])
    which = draw(st.sampled_from(["width", "height", "both"]))
    width = huge_side(draw) if which in ("width", "both") else width
    height = huge_side(draw) if which in ("height", "both") else height
    chunk = b"IHDR" + struct.pack(">II", width, height) + seed[24:29]
    return seed[:12] + chunk + struct.pack(">I", zlib.crc32(chunk)) + seed[33:]


def npy_huge(seed: bytes, draw) -> bytes:
    """A version 1.0 ``.npy`` header's height and/or width set huge, the data left as it was (so only the
    size check can refuse it); the header is re-padded to numpy's 64-byte alignment."""
    length = int.from_bytes(seed[8:10], "little")
    header = seed[10 : 10 + length].decode("latin1")
    height, width = map(int, re.search(r"'shape': \((\d+), (\d+)", header).groups())
    which = draw(st.sampled_from(["height", "width", "both"]))
    height = huge_side(draw) if which in ("height", "both") else height
    width = huge_side(draw) if which in ("width", "both") else width
    header = re.sub(r"'shape': \(\d+, \d+", f"'shape': ({height}, {width}", header).rstrip()
    padded = -(-(10 + len(header) + 1) // 64) * 64 - 10
    header = header.ljust(padded - 1) + "\n"
    return seed[:8] + len(header).to_bytes(2, "little") + header.encode("latin1") + seed[10 + length :]


def jpeg_huge(seed: bytes, draw) -> bytes:
    """The start-of-frame's 16-bit height and/or width set to 8192…65535."""
    at = 2
    while seed[at + 1] not in (0xC0, 0xC1, 0xC2):  # walk the marker segments to the frame header
        at += 2 + int.from_bytes(seed[at + 2 : at + 4], "big")
    height, width = struct.unpack(">HH", seed[at + 5 : at + 9])
    which = draw(st.sampled_from(["width", "height", "both"]))
    big = st.integers(8192, 65535)
    width = draw(big) if which in ("width", "both") else width
    height = draw(big) if which in ("height", "both") else height
    return seed[: at + 5] + struct.pack(">HH", height, width) + seed[at + 9 :]


def pnm_huge(seed: bytes, draw) -> bytes:
    """A PPM/PGM header with a huge width and/or height (the payload left as it was)."""
    match = re.match(rb"(P[1-6](?:\s+|#[^\n]*\n)+)(\d+)((?:\s+|#[^\n]*\n)+)(\d+)", seed)
    width = str(huge_side(draw) if draw(st.booleans()) else int(match.group(2))).encode()
    height = str(huge_side(draw)).encode()
    return match.group(1) + width + match.group(3) + height + seed[match.end() :]


def pfm_huge(seed: bytes, draw) -> bytes:
    """A PFM header whose width or height is huge, or just larger than the payload."""
    match = re.match(rb"(P[Ff]\s+)(\d+)(\s+)(\d+)", seed)
    width, height = int(match.group(2)), int(match.group(4))
    grow = draw(st.one_of(st.integers(100_001, 10**15), st.integers(1, 99_999)))
    if draw(st.booleans()):
        width = width + grow if grow < 100_000 else grow
    else:
        height = height + grow if grow < 100_000 else grow
    return match.group(1) + str(width).encode() + match.group(3) + str(height).encode() + seed[match.end() :]


def pfm_scale_sign(seed: bytes, draw) -> bytes:
    """The scale's sign flipped: the same payload read in the other byte order."""
    match = re.match(rb"(P[Ff]\s+\d+\s+\d+\s+)([-+]?)([0-9.eE+-]+)", seed)
    sign = b"" if match.group(2) == b"-" else b"-"
    return match.group(1) + sign + match.group(3) + seed[match.end() :]


def pfm_specials(seed: bytes, draw) -> bytes:
    """Some payload floats replaced by NaN / inf bit patterns in the file's byte order."""
    match = re.match(rb"P[Ff]\s+\d+\s+\d+\s+([-+]?[0-9.eE+-]+)\s", seed)
    order = "<" if match.group(1).startswith(b"-") else ">"
    payload_start = match.end()
    count = (len(seed) - payload_start) // 4
    data = bytearray(seed)
    for index in draw(st.lists(st.integers(0, count - 1), min_size=1, max_size=min(count, 32))):
        bits = draw(st.sampled_from(SPECIAL_FLOAT32_BITS))
        struct.pack_into(f"{order}I", data, payload_start + 4 * index, bits)
    return bytes(data)


def text_numbers_replaced(words: tuple[str, ...]) -> Rewrite:
    """One to three numbers of a text file (calibration, TOML) replaced by ``words``."""

    def rewrite(seed: bytes, draw) -> bytes:
        text = seed.decode("utf-8")
        numbers = list(re.finditer(r"(?<![\w.])-?\d+(?:\.\d+)?(?:e[-+]?\d+)?(?![\w.])", text))
        for match in sorted(
            draw(st.lists(st.sampled_from(numbers), min_size=1, max_size=3, unique_by=lambda m: m.start())),
            key=lambda m: -m.start(),
        ):
            text = text[: match.start()] + draw(st.sampled_from(words)) + text[match.end() :]
        return text.encode("utf-8")

    return rewrite


HUGE_NUMBER_WORDS = ("99999999999999999999999", "1e30", "1e308", "4294967296", "-7", "0", "9" * 5000)


def safetensors_huge(seed: bytes, draw) -> bytes:
    """A header length larger than the file, or the first tensor's shape multiplied up (same byte range)."""
    length = int.from_bytes(seed[:8], "little")
    if draw(st.booleans()):
        fake = draw(st.one_of(st.integers(len(seed) - 7, 2**64 - 1), st.just(2**64 - 1)))
        return fake.to_bytes(8, "little") + seed[8:]
    header = json.loads(seed[8 : 8 + length])
    name = next(k for k in header if k != "__metadata__")
    header[name]["shape"] = [huge_side(draw, 40) for _ in range(draw(st.integers(1, 4)))]
    text = json.dumps(header).encode()
    return len(text).to_bytes(8, "little") + text + seed[8 + length :]


def safetensors_header_flips(seed: bytes) -> st.SearchStrategy[Mutant]:
    """Bit flips confined to the length prefix and the JSON header (a flip in the weights is just other weights)."""
    return bit_flips(seed, 0, 8 + int.from_bytes(seed[:8], "little"), label="header-flip")


#: NaN / inf bit patterns per safetensors float dtype (little-endian words)
_SPECIAL_BITS = {
    "F32": ("<u4", SPECIAL_FLOAT32_BITS),
    "F16": ("<u2", (0x7E00, 0x7C01, 0x7C00, 0xFC00)),
    "BF16": ("<u2", (0x7FC0, 0x7F81, 0x7F80, 0xFF80)),
}


def safetensors_specials(seed: bytes, draw) -> bytes:
    """Float tensors' bytes (F32, F16, BF16) overwritten with NaN / inf patterns."""
    length = int.from_bytes(seed[:8], "little")
    header = json.loads(seed[8 : 8 + length])
    floats = [v for k, v in header.items() if k != "__metadata__" and v["dtype"] in _SPECIAL_BITS and v["shape"]]
    data = bytearray(seed)
    for entry in draw(st.lists(st.sampled_from(floats), min_size=1, max_size=8)):
        word, patterns = _SPECIAL_BITS[entry["dtype"]]
        begin, end = (8 + length + offset for offset in entry["data_offsets"])
        values = np.frombuffer(bytes(data[begin:end]), word).copy()
        values[:: draw(st.integers(1, 4))] = draw(st.sampled_from(patterns))
        data[begin:end] = values.tobytes()
    return bytes(data)


def toml_huge(seed: bytes, draw) -> bytes:
    """A size-like option set to a huge value (max_disp, dynamic_kernel, propagation_iterations, width)."""
    key = draw(st.sampled_from(["max_disp", "dynamic_kernel", "propagation_iterations", "width"]))
    value = draw(st.sampled_from(["4096", "1048576", "9223372036854775807", "99999999999999999999999", "1e300", "inf"]))
    text = re.sub(rb"(?m)^max_disp\s*=.*$", b"", seed) if key == "max_disp" else seed
    head, sep, modules = text.partition(b"[modules]")
    return head.rstrip() + f"\n{key} = {value}\n\n".encode() + sep + modules


def toml_deep(seed: bytes, draw) -> bytes:
    """A value nested hundreds of arrays or inline tables deep."""
    depth = draw(st.integers(200, 3000))
    value = "[" * depth + "]" * depth if draw(st.booleans()) else "{a=" * depth + "1" + "}" * depth
    head, sep, modules = seed.partition(b"[modules]")
    return head + f"description = {value}\n".encode() + sep + modules
