"""Image sizes as their headers declare them, read before anything is decoded.

A corrupt or hostile header can declare a 30000×30000 image in a few hundred bytes. OpenCV
allocates the whole image before it finds the data missing, and for JPEG it goes on to fill
the missing part with grey (5 GB and 20 s for a 1 KB file). :func:`declared_size` reads the
width, height and channels a PNG, JPEG or PNM (PBM/PGM/PPM) header states, with the fewest
bytes a file of that format can hold such an image in, so the reader can refuse a file that is
too small for what it declares before decoding it:

* PNG: deflate compresses at most 1032:1, so the filtered rows (1 filter byte + the packed
  samples per row) need at least 1/1032 of their size in the file;
* JPEG: every 8×8 block of every component costs at least one bit of Huffman-coded data;
* PNM: binary samples are stored raw; ASCII samples take at least one digit and one separator.

Other formats (BMP, TIFF, WebP, …) return None: OpenCV's own checks apply to them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: deflate's best case: 258 bytes per 2 bits, about 1032:1
DEFLATE_MAX_RATIO = 1032
#: digits accepted in a PNM size token (a longer one is garbage, or more than any image)
_PNM_MAX_DIGITS = 12
_PNM_WHITESPACE = b" \t\r\n\x0b\x0c"
#: JPEG start-of-frame markers (baseline, extended, progressive, lossless; Huffman and arithmetic)
_SOF_MARKERS = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
#: PNG colour type → samples per pixel in the file, channels OpenCV returns
_PNG_COLOUR_TYPES = {0: (1, 1), 2: (3, 3), 3: (1, 3), 4: (2, 2), 6: (4, 4)}


@dataclass(frozen=True)
class Declared:
    """What a header declares: ``format`` ("PNG", "JPEG", "PPM", …), ``width``, ``height``, the
    ``channels`` and ``bytes_per_sample`` OpenCV decodes it to, and ``min_bytes``: the fewest file
    bytes that can hold it, for the reason ``rule``."""

    format: str
    width: int
    height: int
    channels: int
    bytes_per_sample: int
    min_bytes: int
    rule: str

    @property
    def decoded_bytes(self) -> int:
        return self.width * self.height * self.channels * self.bytes_per_sample


def declared_size(data: bytes) -> Declared | None:
    """The size ``data``'s header declares, or None when it is not a PNG, JPEG or PNM header
    that can be parsed (the decoder then says what is wrong)."""
    if data.startswith(b"\x89PNG\r\n\x1a\n"):
        return _png(data)
    if data.startswith(b"\xff\xd8"):
        return _jpeg(data)
    if len(data) > 2 and data[:1] == b"P" and data[1:2] in b"123456" and data[2] in _PNM_WHITESPACE:
        return _pnm(data)
    return None


def _png(data: bytes) -> Declared | None:
    if len(data) < 29 or data[12:16] != b"IHDR":
        return None
    width, height = int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")
    depth, colour = data[24], data[25]
    if colour not in _PNG_COLOUR_TYPES or depth not in (1, 2, 4, 8, 16):
        return None
    samples, channels = _PNG_COLOUR_TYPES[colour]
    filtered = height * (1 + math.ceil(width * samples * depth / 8))
    return Declared(
        "PNG",
        width,
        height,
        channels,
        2 if depth == 16 else 1,
        filtered // DEFLATE_MAX_RATIO,
        f"deflate compresses its {filtered} bytes of rows at most {DEFLATE_MAX_RATIO}:1",
    )


def _jpeg(data: bytes) -> Declared | None:
    pos = 2
    while pos + 4 <= len(data):
        if data[pos] != 0xFF:
            return None
        marker = data[pos + 1]
        if marker == 0xFF:  # fill byte
            pos += 1
            continue
        if marker == 0x01 or 0xD0 <= marker <= 0xD8:  # markers without a length
            pos += 2
            continue
        if marker in (0xD9, 0xDA):  # end of image, or scan data before any frame header
            return None
        length = int.from_bytes(data[pos + 2 : pos + 4], "big")
        if marker in _SOF_MARKERS:
            return _jpeg_frame(data[pos + 4 : pos + 2 + length])
        pos += 2 + length
    return None


def _jpeg_frame(frame: bytes) -> Declared | None:
    if len(frame) < 6:
        return None
    precision, height, width, count = (
        frame[0],
        int.from_bytes(frame[1:3], "big"),
        int.from_bytes(frame[3:5], "big"),
        frame[5],
    )
    components = [frame[6 + 3 * i : 9 + 3 * i] for i in range(count)]
    if count == 0 or any(len(c) < 3 for c in components):
        return None
    factors = [(c[1] >> 4, c[1] & 15) for c in components]
    if any(h == 0 or v == 0 for h, v in factors):
        return None
    h_max, v_max = max(h for h, _ in factors), max(v for _, v in factors)
    blocks = sum(
        math.ceil(math.ceil(width * h / h_max) / 8) * math.ceil(math.ceil(height * v / v_max) / 8) for h, v in factors
    )
    return Declared(
        "JPEG",
        width,
        height,
        1 if count == 1 else 3,
        2 if precision > 8 else 1,
        math.ceil(blocks / 8),
        f"each of its {blocks} 8×8 blocks takes at least one bit",
    )


def _pnm(data: bytes) -> Declared | None:
    kind = data[1] - ord("0")
    needed = 2 if kind in (1, 4) else 3  # PBM has no maxval
    tokens: list[int] = []
    pos = 2
    while len(tokens) < needed:
        while pos < len(data) and (data[pos] in _PNM_WHITESPACE or data[pos] == ord("#")):
            if data[pos] == ord("#"):  # a comment runs to the end of the line
                end = data.find(b"\n", pos)
                pos = len(data) if end < 0 else end
            pos += 1
        start = pos
        while pos < len(data) and data[pos : pos + 1].isdigit():
            pos += 1
        if start == pos or pos - start > _PNM_MAX_DIGITS:
            return None
        tokens.append(int(data[start:pos]))
    header = pos + 1  # one whitespace byte ends the header
    width, height = tokens[0], tokens[1]
    maxval = tokens[2] if needed == 3 else 1
    channels = 3 if kind in (3, 6) else 1
    wide = maxval > 255
    name = {1: "PBM", 4: "PBM", 2: "PGM", 5: "PGM", 3: "PPM", 6: "PPM"}[kind]
    if kind == 4:
        payload, rule = math.ceil(width / 8) * height, "a binary PBM stores 8 pixels per byte"
    elif kind in (5, 6):
        payload, rule = width * height * channels * (2 if wide else 1), "a binary PNM stores its samples raw"
    else:
        payload, rule = max(0, 2 * width * height * channels - 1), "an ASCII PNM sample takes a digit and a separator"
        if kind == 1:
            payload, rule = width * height, "an ASCII PBM pixel takes at least one character"
    return Declared(name, width, height, channels, 2 if wide else 1, header + payload, rule)
