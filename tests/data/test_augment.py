import numpy as np

from ninet.data.augment import Augment, jitter, random_crop, rescale


def _arrays(h=20, w=30):
    ys, xs = np.mgrid[0:h, 0:w]
    code = (ys * 1000 + xs).astype(np.float32)  # every pixel knows where it came from
    image = np.stack([ys, xs, np.zeros_like(ys)], -1).astype(np.uint8)
    return {
        "left": image, "right": image.copy(), "disparity": code, "valid": np.ones((h, w), bool),
        "normals": np.dstack([code, code, code]), "normal_valid": np.ones((h, w), bool), "occlusion": (xs < 3),
    }  # fmt: skip


def test_crop_is_the_same_window_everywhere():
    out = random_crop(_arrays(), (8, 10), np.random.default_rng(3))
    y0, x0 = divmod(int(out["disparity"][0, 0]), 1000)
    assert np.array_equal(out["left"][..., 0], np.arange(y0, y0 + 8)[:, None].repeat(10, 1))
    assert np.array_equal(out["left"][..., 1], np.arange(x0, x0 + 10)[None, :].repeat(8, 0))
    assert np.array_equal(out["normals"][..., 2], out["disparity"])
    assert np.array_equal(out["occlusion"], (np.arange(x0, x0 + 10) < 3)[None].repeat(8, 0))


def test_crop_larger_than_frame_pads_invalid():
    out = random_crop(_arrays(6, 7), (8, 10), np.random.default_rng(0))
    assert out["left"].shape == (8, 10, 3) and out["valid"][:6, :7].all() and not out["valid"][6:].any() and not out["valid"][:, 7:].any()


def test_scaling_rescales_disparity_values_and_keeps_normals():
    arrays = _arrays()
    arrays["disparity"] = np.full((20, 30), 10.0, np.float32)
    arrays["normals"] = np.tile(np.array([0.6, 0.0, 0.8], np.float32), (20, 30, 1))
    out = rescale(arrays, 0.5)
    assert out["left"].shape == (10, 15, 3) and np.allclose(out["disparity"], 5.0)
    assert np.allclose(out["normals"], [0.6, 0.0, 0.8]) and out["valid"].dtype == bool


def test_asymmetric_jitter_and_determinism():
    aug = Augment(crop=(8, 10), asymmetric=1.0)
    a = aug(_arrays(), np.random.default_rng(7))
    b = aug(_arrays(), np.random.default_rng(7))
    assert all(np.array_equal(a[k], b[k]) for k in a)
    assert not np.array_equal(a["left"], a["right"])  # independent photometry per view
    same = Augment(crop=(8, 10), asymmetric=0.0)(_arrays(), np.random.default_rng(7))
    assert np.array_equal(same["left"], same["right"])


def test_identity_jitter():
    image = np.random.default_rng(0).integers(0, 255, (4, 5, 3), dtype=np.uint8)
    assert np.abs(jitter(image, (1.0, 1.0, 1.0, 1.0)).astype(int) - image).max() <= 1


# -- camera effects (off by default; issue 16's augmentation trials) --------------------------------------------

import cv2  # noqa: E402
import pytest  # noqa: E402

from ninet.data.augment import add_noise, gaussian_blur, greyscale, jpeg_round_trip, shift_vertically  # noqa: E402
from ninet.errors import ConfigError  # noqa: E402


def _photo(h=48, w=64, seed=0):
    rng = np.random.default_rng(seed)
    return cv2.GaussianBlur(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), (0, 0), 1.5)


def test_vertical_shift_is_bilinear_between_rows():
    image = _photo()
    out = shift_vertically(image, 0.25).astype(np.float64)
    src = image.astype(np.float64)
    # row y shows the input at y − 0.25: 0.75 · row y + 0.25 · row y − 1 (interior rows, a naive reference)
    expected = 0.75 * src[1:] + 0.25 * src[:-1]
    assert np.abs(out[1:] - expected).max() <= 1.0  # OpenCV's fixed-point interpolation rounds
    assert np.array_equal(shift_vertically(image, 2.0)[2:], image[:-2])  # whole pixels move whole rows
    assert shift_vertically(image, 0.0) is image


def test_greyscale_is_the_luma_on_every_channel():
    image = _photo()
    out = greyscale(image)
    luma = image.astype(np.float64) @ np.array([0.299, 0.587, 0.114])
    assert out.shape == image.shape and (out[..., 0] == out[..., 1]).all() and (out[..., 1] == out[..., 2]).all()
    assert np.abs(out[..., 0] - luma).max() <= 1.0


def test_blur_noise_and_jpeg_by_their_measurable_effect():
    delta = np.zeros((31, 31, 3), np.uint8)
    delta[15, 15] = 255
    blurred = gaussian_blur(delta, 1.0).astype(np.float64)
    # a unit impulse becomes the sampled Gaussian: centre 255 / (2π σ²) up to the kernel's normalisation
    assert blurred[15, 15, 0] == pytest.approx(255 / (2 * np.pi), rel=0.05) and abs(blurred[..., 0].sum() - 255) < 8
    flat = np.full((200, 200, 3), 128, np.uint8)
    noisy = add_noise(flat, 4.0, np.random.default_rng(0)).astype(np.float64)
    assert noisy.std() == pytest.approx(4.0, rel=0.03) and abs(noisy.mean() - 128) < 0.1
    image = _photo(64, 64)
    fine, coarse = jpeg_round_trip(image, 100), jpeg_round_trip(image, 10)
    err = lambda x: np.abs(x.astype(np.float64) - image).mean()  # noqa: E731
    assert fine.shape == image.shape and fine.dtype == np.uint8 and err(fine) < 3.0 < 2 * 3.0 < err(coarse)  # q100 keeps 4:2:0 chroma


def test_effects_change_the_views_and_nothing_else():
    arrays = _arrays(40, 50)
    arrays["left"] = arrays["right"] = _photo(40, 50)
    base = Augment(crop=None, brightness=0, contrast=0, saturation=0, gamma=(1, 1), asymmetric=0)
    shifted = Augment(crop=None, brightness=0, contrast=0, saturation=0, gamma=(1, 1), asymmetric=0, vertical_shift=1.5)
    a, b = base(arrays, np.random.default_rng(1)), shifted(arrays, np.random.default_rng(1))
    assert np.array_equal(a["left"], b["left"]) and not np.array_equal(a["right"], b["right"])
    for key in ("disparity", "valid", "normals", "occlusion"):
        assert np.array_equal(a[key], b[key])
    grey = Augment(crop=None, greyscale=1.0)(arrays, np.random.default_rng(1))
    assert all((grey[v][..., 0] == grey[v][..., 2]).all() for v in ("left", "right"))


def test_overrides_parse_ranges_and_refuse_bad_values():
    aug = Augment.with_overrides((64, 64), {"jpeg": 0.3, "jpeg_quality": "30:90", "scale": [0.8, 1.2], "noise": 3})
    assert aug.crop == (64, 64) and aug.jpeg == 0.3 and aug.jpeg_quality == (30, 90) and aug.scale == (0.8, 1.2) and aug.noise == 3.0
    assert Augment.with_overrides((64, 64), {}) == Augment(crop=(64, 64))
    assert Augment.with_overrides(None, {"blur_sigma": "0.5,2"}).blur_sigma == (0.5, 2.0)  # the comma form reads too
    for bad, words in (({"blurr": 0.1}, "unknown augmentation"), ({"jpeg": 2}, "probability"), ({"gamma": "1.2"}, "min:max"),
                       ({"noise": "lots"}, "a number"), ({"jpeg_quality": "90:30"}, "min:max"), ({"jpeg_quality": "30:90.5"}, "min:max")):  # fmt: skip
        with pytest.raises(ConfigError, match=words):
            Augment.with_overrides((64, 64), bad)
