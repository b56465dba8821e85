import re

import cv2
import numpy as np
import pytest

from ninet.errors import DataError, ShapeError
from ninet.io import read_image, read_scaled_disparity, write_image
from tests.io.helpers import raises_data_error

MB = "middlebury2001_2003"


def netpbm(path) -> np.ndarray:
    """Reference P5/P6 parser (8-bit): header tokens with '#' comments, one whitespace byte, raw samples."""
    raw = path.read_bytes()
    tokens, pos = [], 2
    while len(tokens) < 3:
        match = re.compile(rb"(?:\s|#[^\n]*\n)*(\d+)").match(raw, pos)
        tokens.append(int(match.group(1)))
        pos = match.end()
    width, height, maxval = tokens
    assert raw[:2] in (b"P5", b"P6") and maxval == 255
    channels = 3 if raw[:2] == b"P6" else 1
    pixels = np.frombuffer(raw, np.uint8, width * height * channels, pos + 1)
    return pixels.reshape(height, width, channels).squeeze(-1) if channels == 1 else pixels.reshape(height, width, 3)


def test_ppm_is_rgb_in_file_order(fixtures):
    path = fixtures / MB / "tsukuba/scene1.row3.col3.ppm"
    image = read_image(path)
    assert image.shape == (288, 384, 3) and image.dtype == np.uint8 and image.flags.c_contiguous
    np.testing.assert_array_equal(image, netpbm(path))  # PPM stores R, G, B


def test_png_equals_the_ppm_of_the_same_view(fixtures):
    scene = fixtures / MB / "teddy"
    np.testing.assert_array_equal(read_image(scene / "im2.png"), read_image(scene / "im2.ppm"))


def test_greyscale_pgm_gives_three_equal_channels(fixtures):
    path = fixtures / MB / "map/im0.pgm"  # has a '# Created by …' comment in its header
    image = read_image(path)
    grey = netpbm(path)
    assert image.shape == grey.shape + (3,)
    for channel in range(3):
        np.testing.assert_array_equal(image[:, :, channel], grey)


def test_rgba_png_drops_alpha(fixtures):
    path = fixtures / "sceneflow_flat/RGB_cleanpass/left/A-0032-0006.png"
    bgra = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    assert bgra.shape == (540, 960, 4)
    image = read_image(path)
    assert image.shape == (540, 960, 3)
    np.testing.assert_array_equal(image, bgra[:, :, [2, 1, 0]])


def test_kitti_png_and_jpegs(fixtures):
    path = fixtures / "kitti2015/training/image_2/000000_10.png"
    np.testing.assert_array_equal(read_image(path), cv2.imread(str(path), cv2.IMREAD_COLOR)[:, :, ::-1])
    jpeg = fixtures / "textures/kodak_kodim01.jpg"
    flags = cv2.IMREAD_COLOR | cv2.IMREAD_IGNORE_ORIENTATION
    np.testing.assert_array_equal(read_image(jpeg), cv2.imread(str(jpeg), flags)[:, :, ::-1])
    grey_jpeg = read_image(fixtures / "textures/brodatz_usc_1.1.01.jpg")
    assert grey_jpeg.shape == (512, 512, 3) and (grey_jpeg == grey_jpeg[:, :, :1]).all()


@pytest.mark.parametrize("suffix", [".png", ".ppm"])
def test_16_bit_rgb_is_scaled_by_257(tmp_path, suffix):
    rng = np.random.default_rng(0)
    rgb16 = rng.integers(0, 65536, size=(7, 9, 3), dtype=np.uint16)
    rgb16[0, :4, 0] = [0, 128, 129, 65535]
    ok, encoded = cv2.imencode(suffix, rgb16[:, :, ::-1])  # OpenCV writes BGR
    (tmp_path / f"x{suffix}").write_bytes(encoded.tobytes())
    image = read_image(tmp_path / f"x{suffix}")
    assert image.dtype == np.uint8
    np.testing.assert_array_equal(image, np.round(rgb16 / 257.0).astype(np.uint8))
    assert list(image[0, :4, 0]) == [0, 0, 1, 255]


def test_write_png_round_trips_and_creates_folders(tmp_path):
    rng = np.random.default_rng(1)
    rgb = rng.integers(0, 256, size=(6, 8, 3), dtype=np.uint8)
    write_image(tmp_path / "a/b/x.png", rgb)
    np.testing.assert_array_equal(cv2.imread(str(tmp_path / "a/b/x.png"))[:, :, ::-1], rgb)
    np.testing.assert_array_equal(read_image(tmp_path / "a/b/x.png"), rgb)
    grey = rgb[:, :, 0]
    write_image(tmp_path / "g.PNG", grey)
    assert cv2.imread(str(tmp_path / "g.PNG"), cv2.IMREAD_UNCHANGED).shape == (6, 8)
    np.testing.assert_array_equal(read_image(tmp_path / "g.PNG"), np.repeat(grey[:, :, None], 3, 2))


@pytest.mark.parametrize("suffix", [".jpg", ".jpeg"])
def test_write_jpeg(tmp_path, suffix):
    rgb = np.zeros((32, 32, 3), np.uint8)
    rgb[..., 0], rgb[..., 1], rgb[..., 2] = 200, 100, 30
    write_image(tmp_path / f"x{suffix}", rgb)
    assert (tmp_path / f"x{suffix}").read_bytes()[:3] == b"\xff\xd8\xff"
    assert np.abs(read_image(tmp_path / f"x{suffix}").astype(int) - rgb).max() <= 3


def test_write_rejects_bad_input(tmp_path):
    with pytest.raises(DataError, match=r"unsupported image extension '\.bmp'; supported: \.png, \.jpg, \.jpeg"):
        write_image(tmp_path / "x.bmp", np.zeros((2, 2, 3), np.uint8))
    for bad in (np.zeros((2, 2, 3), np.float32), np.zeros((2, 2, 4), np.uint8), np.zeros((2, 2, 3), np.uint16)):
        with pytest.raises(ShapeError):
            write_image(tmp_path / "x.png", bad)


@pytest.mark.parametrize(
    "content, words",
    [
        (b"<!DOCTYPE html><html><body>Not Found</body></html>", "HTML page"),
        (b"version https://git-lfs.github.com/spec/v1\noid sha256:0\nsize 9\n", "Git LFS pointer"),
        (b"\x89PNG\r\n\x1a\n" + b"\0" * 30, "a PNG image that is truncated or corrupt"),
        (b"P6\n384 288\n255\n\x01\x02", "a PPM image that is truncated or corrupt"),
        (b"\x00garbage" * 4, "cannot decode as a"),
    ],
)
def test_undecodable_images(tmp_path, content, words):
    path = tmp_path / "x.png"
    path.write_bytes(content)
    assert words in raises_data_error(read_image, path)
    assert words.split(" that")[0] in raises_data_error(read_scaled_disparity, path, 4)


def test_truncated_jpeg(fixtures, tmp_path):
    data = (fixtures / "textures/kodak_kodim01.jpg").read_bytes()
    (tmp_path / "x.jpg").write_bytes(data[: len(data) // 3])
    assert "truncated or corrupt" in raises_data_error(read_image, tmp_path / "x.jpg")


# --- Middlebury 2001/2003 ground truth ---------------------------------------------------------


@pytest.mark.parametrize(
    "name, scale, shape",
    [
        ("tsukuba/truedisp.row3.col3.pgm", 16, (288, 384)),
        ("teddy/disp2.pgm", 4, (375, 450)),
        ("teddy/disp6.png", 4, (375, 450)),
        ("venus/disp2.pgm", 8, None),
        ("map/disp0.pgm", 8, (216, 284)),
        ("conesH/disp2.pgm", 2, (750, 900)),
    ],
)
def test_scaled_ground_truth_against_a_reference_parse(fixtures, name, scale, shape):
    path = fixtures / MB / name
    raw = netpbm(path) if path.suffix == ".pgm" else cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    disparity, valid = read_scaled_disparity(path, scale)
    assert disparity.dtype == np.float32 and valid.dtype == bool and disparity.shape == raw.shape
    assert shape is None or raw.shape == shape
    np.testing.assert_array_equal(disparity, (raw / scale).astype(np.float32))
    np.testing.assert_array_equal(valid, raw > 0)
    assert (disparity[~valid] == 0).all() and 0.5 < valid.mean() <= 1.0


def test_three_channel_ground_truth_png(fixtures):
    """tsukuba's eval_v2/groundtruth.png stores the PGM's values in three equal channels."""
    png = fixtures / MB / "tsukuba/eval_v2/groundtruth.png"
    assert cv2.imread(str(png), cv2.IMREAD_UNCHANGED).shape == (288, 384, 3)
    disparity, valid = read_scaled_disparity(png, 16)
    reference, reference_valid = read_scaled_disparity(fixtures / MB / "tsukuba/truedisp.row3.col3.pgm", 16)
    np.testing.assert_array_equal(disparity, reference)
    np.testing.assert_array_equal(valid, reference_valid)


def test_tsukuba_scale_is_photometrically_right(fixtures):
    """left(x, y) ≈ right(x − d, y) with d = value / 16 (col3 → col4), far better than with /8 or 0."""
    scene = fixtures / MB / "tsukuba"
    left = read_image(scene / "scene1.row3.col3.ppm").astype(np.float32)
    right = read_image(scene / "scene1.row3.col4.ppm").astype(np.float32)
    disparity, valid = read_scaled_disparity(scene / "truedisp.row3.col3.pgm", 16)

    def error(d):
        rows, cols = np.indices(d.shape)
        source = np.rint(cols - d).astype(int)
        keep = valid & (source >= 0)
        return np.abs(left[keep] - right[rows[keep], source[keep]]).mean()

    assert error(disparity) < 0.5 * min(error(disparity * 2), error(disparity * 0))


def test_unequal_channels_and_bad_scale(tmp_path):
    colour = np.zeros((3, 4, 3), np.uint8)
    colour[0, 0] = [10, 20, 30]
    ok, encoded = cv2.imencode(".png", colour)
    (tmp_path / "c.png").write_bytes(encoded.tobytes())
    message = raises_data_error(read_scaled_disparity, tmp_path / "c.png", 4)
    assert "got 8-bit 3-channel with unequal channels" in message
    ok, encoded = cv2.imencode(".png", np.full((3, 4), 8, np.uint8))
    (tmp_path / "g.png").write_bytes(encoded.tobytes())
    for bad in (0, -4, float("nan"), float("inf"), "4"):
        with pytest.raises(ValueError, match="scale"):
            read_scaled_disparity(tmp_path / "g.png", bad)
    assert read_scaled_disparity(tmp_path / "g.png", 8)[0].max() == 1.0
