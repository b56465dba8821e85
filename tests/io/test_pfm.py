import struct
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from ninet.errors import ShapeError
from ninet.io import read_pfm, write_pfm
from tests.io.helpers import raises_data_error

FT3D = "flyingthings3d/disparity/TRAIN/A/0000/left/0006.pfm"


def pfm_bytes(header: bytes, array: np.ndarray, dtype: str) -> bytes:
    """A PFM built by hand: the header as given, the rows bottom-up in the given byte order."""
    return header + np.ascontiguousarray(array[::-1], dtype=dtype).tobytes()


def test_flyingthings3d_matches_a_reference_parse(fixtures):
    raw = (fixtures / FT3D).read_bytes()
    header = b"Pf \n960 540 \n-1.0\n"
    assert raw.startswith(header) and len(raw) == len(header) + 960 * 540 * 4
    stored = np.frombuffer(raw[len(header) :], dtype="<f4").reshape(540, 960)  # file order: bottom row first
    (first_stored,) = struct.unpack_from("<f", raw, len(header))  # bottom-left pixel
    (last_stored,) = struct.unpack_from("<f", raw, len(raw) - 4)  # top-right pixel

    disparity = read_pfm(fixtures / FT3D)
    assert disparity.shape == (540, 960) and disparity.dtype == np.float32 and disparity.flags.c_contiguous
    np.testing.assert_array_equal(disparity, stored[::-1])
    assert disparity[0].tobytes() == raw[len(raw) - 960 * 4 :]  # top row = the file's last row
    assert disparity[-1, 0] == first_stored and disparity[0, -1] == last_stored
    assert np.isfinite(disparity).all() and (disparity > 0).all() and disparity.max() < 400


def test_flyingthings3d_is_not_upside_down(fixtures):
    """Warping the right view by the disparity must explain the left view far better than the flipped map."""
    frames = fixtures / "flyingthings3d/frames_cleanpass/TRAIN/A/0000"
    left = cv2.imread(str(frames / "left/0006.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    right = cv2.imread(str(frames / "right/0006.png"), cv2.IMREAD_GRAYSCALE).astype(np.float32)
    disparity = read_pfm(fixtures / FT3D)

    def photometric_error(d):
        rows, cols = np.indices(d.shape)
        source = np.rint(cols - d).astype(int)
        inside = (source >= 0) & (source < d.shape[1])
        return np.abs(left[inside] - right[rows[inside], source[inside]]).mean()

    assert photometric_error(disparity) < 0.5 * photometric_error(disparity[::-1])


@pytest.mark.parametrize("little_endian", [True, False])
@pytest.mark.parametrize("channels", [1, 3])
def test_hand_built_files_in_both_byte_orders(tmp_path, little_endian, channels):
    rng = np.random.default_rng(channels)
    array = rng.normal(size=(4, 5) if channels == 1 else (4, 5, 3)).astype(np.float32)
    magic = b"Pf" if channels == 1 else b"PF"
    scale = b"-1.0" if little_endian else b"1.0"
    path = tmp_path / "x.pfm"
    path.write_bytes(pfm_bytes(magic + b"\n5 4\n" + scale + b"\n", array, "<f4" if little_endian else ">f4"))
    out = read_pfm(path)
    assert out.dtype == np.float32 and out.dtype.isnative and out.flags.c_contiguous
    np.testing.assert_array_equal(out, array)


@pytest.mark.parametrize(
    "header",
    [
        b"Pf\n3 2\n-1.0\n",
        b"Pf \n3 2 \n-1.0 \n",
        b"Pf\n3\n2\n-1\n",
        b"Pf\r\n3 2\r\n-1.0\r\n",
        b"Pf\n  3   2\n-0.0039\n",  # |scale| is not applied
        b"Pf 3 2 -1.0\n",
    ],
)
def test_header_layouts(tmp_path, header):
    array = np.arange(6, dtype=np.float32).reshape(2, 3) + 0.25
    (tmp_path / "x.pfm").write_bytes(pfm_bytes(header, array, "<f4"))
    np.testing.assert_array_equal(read_pfm(tmp_path / "x.pfm"), array)


def test_write_produces_the_standard_layout(tmp_path):
    array = np.arange(6, dtype=np.float32).reshape(2, 3)
    write_pfm(tmp_path / "le.pfm", array)
    assert (tmp_path / "le.pfm").read_bytes() == pfm_bytes(b"Pf\n3 2\n-1.0\n", array, "<f4")
    colour = np.arange(18, dtype=np.float32).reshape(2, 3, 3)
    write_pfm(tmp_path / "sub/be.pfm", colour, little_endian=False)
    assert (tmp_path / "sub/be.pfm").read_bytes() == pfm_bytes(b"PF\n3 2\n1.0\n", colour, ">f4")


def test_write_accepts_single_channel_3d_and_float64(tmp_path):
    write_pfm(tmp_path / "a.pfm", np.ones((2, 3, 1)))
    out = read_pfm(tmp_path / "a.pfm")
    assert out.shape == (2, 3) and (out == 1).all()


@pytest.mark.parametrize("bad", [np.zeros((2, 3, 2)), np.zeros((0, 3)), np.zeros(5), np.zeros((2, 2), complex)])
def test_write_rejects_bad_arrays(tmp_path, bad):
    with pytest.raises(ShapeError):
        write_pfm(tmp_path / "x.pfm", bad)


float32s = st.floats(width=32, allow_nan=True, allow_infinity=True)
shapes = st.tuples(st.integers(1, 40), st.integers(1, 40), st.sampled_from([None, 3]))


@settings(max_examples=50, deadline=None)
@given(data=st.data(), shape=shapes, little_endian=st.booleans())
def test_write_read_is_the_identity_bit_for_bit(data, shape, little_endian):
    h, w, c = shape
    array = data.draw(hnp.arrays(np.float32, (h, w) if c is None else (h, w, c), elements=float32s))
    array[0, 0] = np.nan  # always include the specials
    array.flat[-1] = -np.inf
    with tempfile.TemporaryDirectory() as tmp:
        write_pfm(Path(tmp) / "x.pfm", array, little_endian=little_endian)
        out = read_pfm(Path(tmp) / "x.pfm")
    assert out.shape == array.shape and out.dtype == np.float32
    assert out.view(np.uint32).tobytes() == array.view(np.uint32).tobytes()


def test_nan_payloads_survive_a_big_endian_round_trip(tmp_path):
    bits = np.array([[0x7FC00000, 0x7F800001, 0xFFC12345, 0x7F800000]], dtype=np.uint32)
    write_pfm(tmp_path / "x.pfm", bits.view(np.float32), little_endian=False)
    assert (read_pfm(tmp_path / "x.pfm").view(np.uint32) == bits).all()


# --- bad input: one DataError line starting with the path, raised before allocating ------------


def test_truncated_fixture_message(fixtures, tmp_path):
    raw = (fixtures / FT3D).read_bytes()
    path = tmp_path / "cut.pfm"
    path.write_bytes(raw[: 18 + 1000])
    message = raises_data_error(read_pfm, path)
    assert message == (
        f"{path}: truncated PFM: header declares 960×540×1 float32 (2073600 bytes) but only 1000 bytes follow"
    )


@pytest.mark.parametrize(
    "content, words",
    [
        (b"<!DOCTYPE html>\n<html><body>404 Not Found</body></html>\n", "HTML page"),
        (b"  <html><head><title>Sign in</title>", "HTML page"),
        (b"version https://git-lfs.github.com/spec/v1\noid sha256:abc\nsize 2073618\n", "Git LFS pointer"),
        (b"\x89PNG\r\n\x1a\n" + b"\0" * 20, "PNG"),
        (b"P5\n3 2\n255\n" + b"\0" * 6, "PGM"),
        (b"PFM\n3 2\n-1\n", "'PFM"),
        (b"\x00\x01\x02\x03", "00 01 02 03"),
        (b"hello world", "'hello world'"),
    ],
)
def test_wrong_magic_says_what_the_file_looks_like(tmp_path, content, words):
    path = tmp_path / "x.pfm"
    path.write_bytes(content)
    message = raises_data_error(read_pfm, path)
    assert "not a PFM" in message and words in message


@pytest.mark.parametrize(
    "header, words",
    [
        (b"Pf\nabc 2\n-1.0\n", "non-numeric width 'abc'"),
        (b"Pf\n3 2.5\n-1.0\n", "non-numeric height '2.5'"),
        (b"Pf\n0 2\n-1.0\n", "width must be positive"),
        (b"Pf\n3 -2\n-1.0\n", "height must be positive"),
        (b"Pf\n3 2\n0.0\n", "scale must be a nonzero finite number"),
        (b"Pf\n3 2\nnan\n", "scale must be a nonzero finite number"),
        (b"Pf\n3 2\nfast\n", "non-numeric scale 'fast'"),
        (b"Pf\n3 2\n-1.0\n\0\0\0", "truncated PFM: header declares 3×2×1 float32 (24 bytes) but only 3 bytes"),
        (b"Pf\n3 2\n-1.0", "but only 0 bytes follow"),
        (b"Pf\n3 2\n", "ends before the scale"),
        (b"Pf\n3", "ends before the height and scale"),
        (b"Pf\n", "ends before the width, height and scale"),
        (b"Pf\n\0\0\0\0 2\n-1.0\n", r"non-numeric width '\x00\x00\x00\x00'"),
        (b"Pf\n" + b"9" * 300, "garbled PFM header"),
        (b"Pf\n" + b" " * 300, "garbled PFM header"),
    ],
)
def test_bad_headers(tmp_path, header, words):
    path = tmp_path / "x.pfm"
    path.write_bytes(header)
    assert words in raises_data_error(read_pfm, path)


@pytest.mark.parametrize(
    "header, words",
    [
        (b"Pf\n100000 100000\n-1.0\n", "header declares 100000×100000×1 float32 (40000000000 bytes) but only 4 bytes"),
        (b"PF\n100000 100000\n-1.0\n", "100000×100000×3 float32 (120000000000 bytes)"),
        (b"Pf\n100001 2\n-1.0\n", "width 100001 exceeds the 100000-pixel limit"),
        (b"Pf\n2 999999999999999999999\n-1.0\n", "exceeds the 100000-pixel limit"),
    ],
)
def test_huge_declared_sizes_are_rejected_without_allocating(tmp_path, header, words):
    path = tmp_path / "x.pfm"
    path.write_bytes(header + b"\0" * 4)
    assert words in raises_data_error(read_pfm, path)


def test_extra_bytes_after_the_payload(tmp_path):
    path = tmp_path / "x.pfm"
    path.write_bytes(pfm_bytes(b"Pf\n3 2\n-1.0\n", np.zeros((2, 3)), "<f4") + b"\n\n")
    assert "(2 extra)" in raises_data_error(read_pfm, path)
