import numpy as np
import pytest
import torch

import ninet
from ninet.config import NINetConfig
from ninet.errors import ConfigError
from ninet.models.band_sgm import (
    IMPOSSIBLE,
    UNIQUENESS_HALF,
    aggregate_path,
    band_sgm,
    classical_centre,
    semi_global_cost,
    subpixel_winner,
    uniqueness_confidence,
    zncc_band_cost,
)


def textured(h: int, w: int, seed: int) -> np.ndarray:
    """A smooth random grey texture (H, W) in [0, 1]: noise blurred over a few pixels, so it has no flat patch."""
    rng = np.random.default_rng(seed)
    noise = rng.random((h + 8, w + 8))
    kernel = np.ones(3) / 3
    for axis in (0, 1):
        noise = np.apply_along_axis(lambda v: np.convolve(v, kernel, mode="same"), axis, noise)
    return noise[4 : 4 + h, 4 : 4 + w]


def naive_zncc(left: np.ndarray, right: np.ndarray, centre: np.ndarray, y: int, x: int, k: int, window: int) -> float:
    """ZNCC of the window around (y, x) in ``left`` and, in ``right``, each window pixel (y', x') at
    x' − c(y', x') − k (the window warped by the band's centres), by hand (fully inside)."""
    h = window // 2
    a, b = [], []
    for yy in range(y - h, y + h + 1):
        for xx in range(x - h, x + h + 1):
            a.append(left[yy, xx])
            b.append(right[yy, xx - int(centre[yy, xx]) - k])
    a, b = np.array(a) - np.mean(a), np.array(b) - np.mean(b)
    return float((a * b).mean() / (a.std() * b.std() + 1e-4))


def test_the_band_cost_is_one_minus_a_hand_computed_zncc():
    left, right = textured(20, 40, 0), textured(20, 40, 1)
    centre = torch.full((1, 1, 20, 40), 6.0)
    centre[..., 20:] = 9.0  # the band follows each pixel's centre
    cost = zncc_band_cost(*(torch.from_numpy(v).float()[None, None] for v in (left, right)), centre, radius=2, window=5)
    assert cost.shape == (1, 5, 20, 40)
    for y, x in [(5, 14), (10, 19), (10, 21), (12, 30), (15, 37)]:  # (10, 19) and (10, 21): the window spans the jump
        for k in range(-2, 3):
            expected = 1 - naive_zncc(left, right, centre[0, 0].numpy(), y, x, k, 5)
            assert float(cost[0, k + 2, y, x]) == pytest.approx(expected, abs=2e-4)


def test_the_band_cost_marks_negative_disparities_impossible():
    image = torch.rand(1, 1, 8, 16)
    cost = zncc_band_cost(image, image, torch.full((1, 1, 8, 16), 1.0), radius=2, window=3)
    assert torch.all(cost[:, 0] == IMPOSSIBLE)  # disparity 1 − 2 < 0
    assert torch.all((cost[:, 1:] >= 0) & (cost[:, 1:] <= 2.0))
    assert torch.all(cost[:, 1, 1:-1, 1:-1] < 1e-2)  # disparity 0 of a view against itself: ZNCC 1 (less ε)


def naive_path(cost: np.ndarray, centre: np.ndarray, p1: float, p2: float) -> np.ndarray:
    """Eq. B2 on one line, pixel by pixel, over absolute disparities: the reference for :func:`aggregate_path`."""
    k, t = cost.shape
    r = k // 2
    out = np.zeros_like(cost)
    out[:, 0] = cost[:, 0]
    for step in range(1, t):
        previous = {centre[step - 1] + j - r: out[j, step - 1] for j in range(k)}  # disparity → L
        floor = min(previous.values())
        for j in range(k):
            d = centre[step] + j - r
            candidates = [floor + p2]
            if d in previous:
                candidates.append(previous[d])
            for near in (d - 1, d + 1):
                if near in previous:
                    candidates.append(previous[near] + p1)
            out[j, step] = cost[j, step] + min(candidates) - floor
    return out


def test_a_path_aggregates_as_the_pixel_loop_over_absolute_disparities():
    rng = np.random.default_rng(2)
    cost = rng.random((3, 5, 12)).astype(np.float32) * 2
    centre = rng.integers(3, 9, size=(3, 12))  # jumps of up to 5, past the band's width
    got = aggregate_path(torch.from_numpy(cost), torch.from_numpy(centre), 0.3, 1.2)
    for n in range(3):
        np.testing.assert_allclose(got[n].numpy(), naive_path(cost[n], centre[n], 0.3, 1.2), rtol=1e-5, atol=1e-5)


def test_the_four_paths_are_the_sum_of_each_direction():
    rng = np.random.default_rng(3)
    cost = rng.random((1, 3, 4, 5)).astype(np.float32)
    centre = rng.integers(2, 5, size=(1, 1, 4, 5))
    got = semi_global_cost(torch.from_numpy(cost), torch.from_numpy(centre).float(), 0.2, 0.9)
    expected = np.zeros_like(cost[0])
    for y in range(4):
        expected[:, y] += naive_path(cost[0, :, y], centre[0, 0, y], 0.2, 0.9)
        expected[:, y] += naive_path(cost[0, :, y, ::-1], centre[0, 0, y, ::-1], 0.2, 0.9)[:, ::-1]
    for x in range(5):
        expected[:, :, x] += naive_path(cost[0, :, :, x], centre[0, 0, :, x], 0.2, 0.9)
        expected[:, :, x] += naive_path(cost[0, :, ::-1, x], centre[0, 0, ::-1, x], 0.2, 0.9)[:, ::-1]
    np.testing.assert_allclose(got[0].numpy(), expected, rtol=1e-5, atol=1e-5)


def test_the_winner_is_refined_by_the_parabola_through_its_neighbours():
    ks = torch.arange(-3, 4, dtype=torch.float32).view(1, 7, 1, 1)
    summed = (ks - 1.3) ** 2  # a parabola with its minimum at k = 1.3
    got = subpixel_winner(summed, torch.full((1, 1, 1, 1), 10.0), radius=3)
    assert float(got) == pytest.approx(11.3, abs=1e-5)
    edge = subpixel_winner((ks + 5.0) ** 2, torch.full((1, 1, 1, 1), 10.0), radius=3)
    assert float(edge) == pytest.approx(7.0)  # the band's end: no parabola


def test_the_confidence_is_the_relative_margin_of_the_best_rival_away_from_the_winner():
    summed = torch.tensor([4.0, 2.0, 1.0, 1.5, 3.0, 1.8, 5.0]).view(1, 7, 1, 1)
    u = (1.8 - 1.0) / 1.0  # the winner at index 2; index 3 (1.5) is its neighbour, the best rival is index 5
    assert float(uniqueness_confidence(summed)) == pytest.approx(u / (u + UNIQUENESS_HALF))
    flat = torch.ones(1, 7, 1, 1)
    assert float(uniqueness_confidence(flat)) == 0.0  # no margin: no confidence
    assert float(uniqueness_confidence(torch.tensor([1.0, 2.0]).view(1, 2, 1, 1))) == 0.0  # no rival at all


@pytest.mark.parametrize("shift", [7.0, 7.25, 7.5])
def test_a_shifted_texture_is_found_from_a_prior_five_pixels_off(shift):
    h, w = 48, 96
    base = textured(h, w + 16, 5)
    xs = np.arange(w) + 8
    left = base[:, xs]
    right = np.stack([np.interp(xs + shift, np.arange(w + 16), row) for row in base])  # I_r(x) = I_l(x + s)
    to_rgb = lambda v: torch.from_numpy(v).float()[None, None].expand(1, 3, h, w)  # noqa: E731
    prior = torch.full((1, 1, h, w), shift + 5.0)
    got, confidence = band_sgm(to_rgb(left), to_rgb(right), prior, radius=8, window=7, p1=0.5, p2=4.0)
    assert float(confidence[0, 0, 8:-8, 16:-8].min()) > 0.5  # one clear match everywhere
    error = (got[0, 0, 8:-8, 16:-8] - shift).abs()
    # sub-pixel, with the parabola's pull towards whole pixels (0.19 px median at a quarter pixel, measured)
    assert float(error.max()) < 0.3 and float(error.median()) < 0.2
    if shift == int(shift):
        assert float(error.median()) < 0.02


def test_a_non_finite_estimate_is_kept_and_the_rest_still_matched():
    image = torch.rand(1, 3, 16, 32)
    prior = torch.full((1, 1, 16, 32), 2.0)
    prior[0, 0, 3, 5] = float("nan")
    got, confidence = band_sgm(image, image, prior, radius=3, window=5, p1=0.5, p2=4.0)
    assert torch.isnan(got[0, 0, 3, 5]) and float(confidence[0, 0, 3, 5]) == 0.0
    assert torch.isfinite(got).sum() == 16 * 32 - 1


def test_pixels_below_the_fill_threshold_take_the_background_fill_of_the_unique_ones():
    """Eq. B5: the pixels of low uniqueness (τ: the 30th percentile of the confidences) are filled from their rows'
    unique pixels; everything else and every confidence is Eq. B1–B4's."""
    from ninet.models.fill import background_fill

    texture = torch.from_numpy(textured(24, 48, 1)).float()
    texture[8:16, 20:30] = 0.5  # no texture: no unique match
    left = texture.expand(1, 3, 24, 48).contiguous()
    right = torch.roll(left, -3, dims=-1)
    prior = torch.full((1, 1, 24, 48), 4.0)
    prior[0, 0, 0, 0] = float("nan")
    plain, confidence = band_sgm(left, right, prior, radius=3, window=5, p1=0.5, p2=4.0)
    finite = torch.isfinite(plain)
    tau = float(confidence[finite].quantile(0.3))
    filled, filled_confidence = band_sgm(left, right, prior, radius=3, window=5, p1=0.5, p2=4.0, fill=tau)
    torch.testing.assert_close(filled_confidence, confidence)
    low = finite & (confidence < tau)
    assert 0 < int(low.sum()) < 0.5 * int(finite.sum())
    expected = background_fill(plain, finite & ~low, low)
    torch.testing.assert_close(filled[finite], expected[finite])
    assert torch.isnan(filled[0, 0, 0, 0])  # a non-finite estimate is neither filled nor a source
    assert torch.equal(filled[finite & ~low], plain[finite & ~low]) and not torch.equal(filled[low], plain[low])


def test_the_left_right_check_fills_the_pixels_whose_right_match_does_not_point_back():
    """Eq. B6 against its parts: the plain match, the right view's match on the mirrored pair around the left
    match forward-warped to it, the check, then the fill; the pixels that fail get confidence 0."""
    from ninet.models.fill import background_fill
    from ninet.models.left_right import forward_warp, left_right_consistent

    h, w = 24, 64
    far, near = torch.from_numpy(textured(h, w + 16, 2)).float(), torch.from_numpy(textured(h, w + 16, 3)).float()
    left, right = far[:, :w].clone(), far[:, 2 : w + 2].clone()  # right(x) = far(x + 2): the far plane at 2 px
    left[:, 30:42], right[:, 22:34] = near[:, 30:42], near[:, 30:42]  # a near block at 8 px hides far pixels
    left, right = (v.expand(1, 3, h, w).contiguous() for v in (left, right))
    prior = torch.full((1, 1, h, w), 3.0)
    plain, confidence = band_sgm(left, right, prior, radius=8, window=5, p1=0.5, p2=4.0)
    checked, checked_confidence = band_sgm(left, right, prior, radius=8, window=5, p1=0.5, p2=4.0, lr_check=0.5)
    finite = torch.isfinite(plain)
    moved = forward_warp(plain, finite)
    mirrored, _ = band_sgm(right.flip(-1), left.flip(-1), moved.flip(-1), radius=8, window=5, p1=0.5, p2=4.0)
    consistent = left_right_consistent(plain, mirrored.flip(-1), 0.5)
    assert 0 < int((~consistent).sum()) < 0.6 * h * w
    assert float((~consistent)[..., 23:27].float().mean()) > 0.9  # far pixels 24…29 the block hides from the right view
    assert float((~consistent)[..., 45:].float().mean()) < 0.05  # the far plane both views see
    torch.testing.assert_close(checked, background_fill(plain, consistent, ~consistent))
    torch.testing.assert_close(checked_confidence, torch.where(consistent, confidence, torch.zeros_like(confidence)))


def test_the_classical_centre_replaces_the_estimate_only_where_it_exists_and_disagrees_by_more_than_the_gap():
    estimate = torch.tensor([[[[10.0, 10.0, 10.0, 10.0, 10.0]]]])
    classical = torch.tensor([[[[float("nan"), 10.5, 11.5, 40.0, 8.0]]]])
    got = classical_centre(estimate, classical, 1.0)  # Eq. B0: |1.5|, |30| and |-2| exceed 1 px; 0.5 does not
    assert got[0, 0, 0].tolist() == [10.0, 10.0, 11.5, 40.0, 8.0]
    assert classical_centre(estimate, classical, 100.0)[0, 0, 0].tolist() == [10.0] * 5


def test_the_band_starts_from_sgbm_where_the_estimate_is_further_off_than_the_band_reaches():
    """Eq. B0: an estimate 14 px off, outside a 4 px band, is found again once the band is centred on SGBM's
    checked disparity; the result is the band match around that centre (its composition)."""
    from ninet.models.sgbm import sgbm_prior

    h, w, shift = 48, 128, 16
    base = ((torch.from_numpy(textured(h, w + shift, 7)).float() - 0.5) * 2 + 0.5).clamp(0, 1)  # SGBM's contrast
    left, right = base[:, :w], base[:, shift:]  # right(x) = base(x + 16): left(x) = right(x − 16)
    left, right = (v.expand(1, 3, h, w).contiguous() for v in (left, right))
    estimate = torch.full((1, 1, h, w), float(shift - 14))
    options = dict(radius=4, window=5, p1=0.5, p2=4.0)
    plain, _ = band_sgm(left, right, estimate, **options)
    centred, _ = band_sgm(left, right, estimate, **options, sgbm_gap=1.0, max_disp=32)
    interior = (slice(None), slice(None), slice(6, -6), slice(shift + 8, -6))
    assert float((plain[interior] - shift).abs().min()) > 8  # the band around the estimate cannot reach 16 px
    prior = sgbm_prior(left, right, 32)
    found, checked = (centred[interior] - shift).abs() < 0.5, torch.isfinite(prior[interior])
    assert float(checked.float().mean()) > 0.5 and float(found[checked].float().mean()) > 0.95
    assert float(found.float().mean()) > 0.75  # SGBM's holes keep the estimate's band, SGM's paths carry some
    expected, _ = band_sgm(left, right, classical_centre(estimate, prior, 1.0), **options)
    torch.testing.assert_close(centred, expected)


def test_the_model_matches_its_output_in_the_band_at_inference_only():
    torch.manual_seed(0)
    plain = ninet.create_model("arl-ndp", max_disp=64).eval()
    banded = ninet.create_model("arl-ndp", max_disp=64, band_sgm_radius=4, band_sgm_window=5)
    banded.load_state_dict(plain.state_dict())  # same weights: the option adds none
    left, right = torch.rand(1, 3, 64, 96), torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        base = plain(left, right)
        out = banded.eval()(left, right)
        expected, confidence = band_sgm(left, right, base.disparity, 4, 5, 0.5, 4.0)
        torch.testing.assert_close(out.disparity, expected)
        torch.testing.assert_close(out.disparities[0], expected)
        torch.testing.assert_close(out.confidence, confidence)  # the match's, not c_0
        torch.testing.assert_close(out.disparities[1], base.disparities[1])  # the coarser scales are the network's
        torch.testing.assert_close(out.confidence_pyramid[0], base.confidence)
        trained = banded.train()(left, right)  # training sees the network's own d_0
    plain.train()
    with torch.no_grad():
        torch.testing.assert_close(trained.disparity, plain(left, right).disparity)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"band_sgm_radius": -1}, "band_sgm_radius must be in 0…64"),
        ({"band_sgm_window": 8}, "band_sgm_window must be an odd integer"),
        ({"band_sgm_window": 1}, "band_sgm_window must be an odd integer"),
        ({"band_sgm_p1": 2.0, "band_sgm_p2": 1.0}, "0 ≤ p1 ≤ p2"),
        ({"band_sgm_p2": float("inf")}, "0 ≤ p1 ≤ p2"),
        ({"band_sgm_fill": 1.0}, r"band_sgm_fill must be in \[0, 1\)"),
        ({"band_sgm_lr_check": -1.0}, "band_sgm_lr_check must be in 0…8.0 px"),
        ({"band_sgm_lr_check": float("nan")}, "band_sgm_lr_check must be in 0…8.0 px"),
        ({"band_sgm_fill": -0.1}, r"band_sgm_fill must be in \[0, 1\)"),
        ({"band_sgm_sgbm_gap": -1.0}, "band_sgm_sgbm_gap must be finite and ≥ 0 px"),
        ({"band_sgm_sgbm_gap": float("inf")}, "band_sgm_sgbm_gap must be finite and ≥ 0 px"),
    ],
)
def test_invalid_band_options_are_refused(options, message):
    with pytest.raises(ConfigError, match=message):
        NINetConfig(**options)
