import numpy as np
import pytest

from ninet.errors import ConfigError, DataError
from ninet.io.prediction import Prediction
from ninet.predict import memory
from ninet.predict.tiling import ALIGN, parse_tile, plan_tiles, run_tiled, tile_grid


def test_parse_tile():
    assert parse_tile("auto") == "auto" and parse_tile("off") == "off" and parse_tile("256x512") == (256, 512)
    for bad in ("32x512", "big", "1x2x3"):
        with pytest.raises(ConfigError, match="--tile"):
            parse_tile(bad)


@pytest.mark.parametrize("size, core", [((375, 1242), (128, 256)), ((100, 700), (64, 64)), ((64, 64), (512, 512))])
def test_the_cores_cover_every_pixel_once_and_each_crop_holds_its_margins(size, core):
    height, width = size
    left_margin, context = 256, 64
    count = np.zeros(size, int)
    for tile in tile_grid(height, width, core, left_margin, context):
        (cy0, cy1, cx0, cx1), (y0, y1, x0, x1) = tile.core, tile.crop
        count[cy0:cy1, cx0:cx1] += 1
        assert y0 % ALIGN == 0 and x0 % ALIGN == 0  # the whole image's sampling grid
        assert y0 <= max(0, cy0 - context) and y1 >= min(height, cy1 + context)
        assert x0 <= max(0, cx0 - left_margin) and x1 >= min(width, cx1 + context)
        assert 0 <= y0 < y1 <= height and 0 <= x0 < x1 <= width
    assert (count == 1).all()


def test_stitching_a_local_operator_gives_the_whole_image_result():
    """A 5×5 box filter (a local operator: each output reads its 5×5 neighbourhood) tiled with 2 px of
    context or more is exactly the filter of the whole image."""
    import cv2

    rng = np.random.default_rng(0)
    left = rng.random((150, 333, 3)).astype(np.float32)
    right = np.roll(left, -4, axis=1)

    def run(l, r):
        d = cv2.blur(l[..., 0] - r[..., 1], (5, 5), borderType=cv2.BORDER_REFLECT)
        return Prediction(d, np.dstack([l[..., 2]] * 3), l[..., 1].copy(), 1.0)

    whole = run(left, right)
    tiles = tile_grid(150, 333, (64, 128), left_margin=64, context=64)
    tiled = run_tiled(run, left, right, tiles)
    np.testing.assert_allclose(tiled.disparity, whole.disparity, atol=1e-6)
    np.testing.assert_array_equal(tiled.normals, whole.normals)
    np.testing.assert_array_equal(tiled.confidence, whole.confidence)
    assert tiled.seconds == len({t.crop for t in tiles})  # one run per distinct crop


def test_auto_tiles_only_when_the_pair_does_not_fit():
    lite = 0.25
    needed = memory.forward_bytes(8000, 8000, lite) + memory.full_size_bytes(8000, 8000)
    assert not plan_tiles(8000, 8000, "auto", lite, 192, available=2 * needed).tiled
    assert not plan_tiles(8000, 8000, "auto", lite, 192, available=None).tiled  # unknown memory: no guard
    plan = plan_tiles(8000, 8000, "auto", lite, 192, available=20e9)
    assert plan.tiled and plan.tile_needed <= memory.HEADROOM * 20e9
    # every crop's own estimate is inside the plan's
    for tile in plan.tiles:
        y0, y1, x0, x1 = tile.crop
        assert memory.forward_bytes(y1 - y0, x1 - x0, lite) + memory.full_size_bytes(8000, 8000) <= plan.tile_needed + 1
    assert "8000×8000 needs ≈" in plan.describe() and "tiles of" in plan.describe()


def test_refusals_name_the_size_the_estimate_and_the_way_out():
    with pytest.raises(DataError, match=r"8000×8000: .* even 64×64 tiles need .* downscale both views by \d+"):
        plan_tiles(8000, 8000, "auto", 0.25, 192, available=1e9)
    with pytest.raises(DataError, match=r"8000×8000: the pair needs ≈ .* untiled but 20.0 GB is available"):
        plan_tiles(8000, 8000, "off", 0.25, 192, available=20e9)
    with pytest.raises(DataError, match="tiles of 4096×4096 need"):
        plan_tiles(8000, 8000, (4096, 4096), 0.25, 192, available=5e9)


@pytest.fixture()
def kitti_pair(fixtures):
    from ninet import io

    root = fixtures / "kitti2015/training"
    left, right = io.read_image(root / "image_2/000001_10.png"), io.read_image(root / "image_3/000001_10.png")
    return left[-192:, :640], right[-192:, :640]  # the road and the cars: near and far disparities


def test_tiled_network_stays_close_to_the_untiled_one(kitti_pair):
    """The bundled model on a 640×192 KITTI crop, forced 256×96 tiles (6 tiles, 3 distinct crops: 192 px
    of context reach the full height) against one pass: the network's receptive field spans the image,
    so the result is close, not equal."""
    from ninet.predict import NetworkPredictor

    predictor = NetworkPredictor.from_checkpoint(None, device="cpu", precision="fp32", tile=(96, 256))
    left, right = kitti_pair
    assert predictor.plan(*left.shape[:2]).tiled
    tiled = predictor.predict(left, right).disparity
    whole = predictor._predict_whole(left, right).disparity
    diff = np.abs(tiled - whole)
    # measured: mean 0.062 px, 0.91 % of pixels > 1 px, max 2.9 px
    assert diff.mean() < 0.15 and (diff > 1).mean() < 0.03, (diff.mean(), (diff > 1).mean())


def test_a_pair_whose_band_match_would_not_fit_is_tiled_though_the_network_alone_would():
    from ninet.predict import memory

    network_only = memory.forward_bytes(4000, 6000, 0.25) + memory.full_size_bytes(4000, 6000)
    with_band = memory.forward_bytes(4000, 6000, 0.25, band_radius=24) + memory.full_size_bytes(4000, 6000)
    available = (network_only + with_band) / 2 / memory.HEADROOM  # room for the network, not for the band
    assert not plan_tiles(4000, 6000, "auto", 0.25, 192, available=available).tiled
    plan = plan_tiles(4000, 6000, "auto", 0.25, 192, available=available, band_radius=24)
    assert plan.tiled and plan.needed == pytest.approx(with_band) and plan.tile_needed <= memory.HEADROOM * available
