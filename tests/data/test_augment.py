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
