import numpy as np
import torch

from ninet.models.fill import background_fill


def row_loop(d: np.ndarray, source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Each target pixel: the smaller of the nearest source values left and right on its row; else the median."""
    out = d.copy()
    median = np.median(d[source]) if source.any() else 0.0
    for y in range(d.shape[0]):
        for x in range(d.shape[1]):
            if not target[y, x] or source[y, x]:
                continue
            left = [d[y, i] for i in range(x - 1, -1, -1) if source[y, i]][:1]
            right = [d[y, i] for i in range(x + 1, d.shape[1]) if source[y, i]][:1]
            out[y, x] = min(left + right) if left + right else median
    return out


def test_the_fill_equals_a_loop_over_each_row():
    rng = np.random.default_rng(3)
    d = rng.uniform(1, 60, (2, 1, 7, 11)).astype(np.float32)
    source = rng.random(d.shape) > 0.6
    source[0, 0, 2] = False  # a row without a source pixel: the image's median
    target = rng.random(d.shape) > 0.3
    got = background_fill(torch.from_numpy(d), torch.from_numpy(source), torch.from_numpy(target)).numpy()
    for b in range(2):
        np.testing.assert_array_equal(got[b, 0], row_loop(d[b, 0], source[b, 0], target[b, 0]))


def test_without_a_target_every_pixel_outside_the_source_is_filled_and_an_empty_image_takes_zero():
    d = torch.tensor([[[[4.0, 9.0, 1.0, 7.0], [3.0, 3.0, 3.0, 3.0]]], [[[5.0, 6.0, 7.0, 8.0], [1.0, 2.0, 3.0, 4.0]]]])
    source = torch.zeros_like(d, dtype=torch.bool)
    source[0, 0, 0, 0] = source[0, 0, 0, 3] = True
    got = background_fill(d, source)
    assert got[0, 0].tolist() == [[4.0, 4.0, 4.0, 7.0], [5.5, 5.5, 5.5, 5.5]]  # (4 + 7) / 2: the median of two
    assert got[1].eq(0).all()
