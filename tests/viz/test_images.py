import math

import cv2
import numpy as np
import pytest
import torch

from ninet import viz
from ninet.errors import DataError, ShapeError
from ninet.io.prediction import Prediction
from ninet.viz.plot import log_ticks, nice_ticks

WHITE = np.array([255, 255, 255], np.uint8)


def cv2_map(values_u8, colormap):
    """The expected colours, straight from OpenCV: (N,) uint8 → (N, 3) RGB."""
    return cv2.applyColorMap(np.asarray(values_u8, np.uint8).reshape(1, -1), colormap)[0, :, ::-1]


TURBO = cv2_map(np.arange(256), cv2.COLORMAP_TURBO)
INFERNO = cv2_map(np.arange(256), cv2.COLORMAP_INFERNO)

#: the KITTI devkit's error-image colours and class bounds (io_disp.h, ``LC``, bounds × 3 px)
DEVKIT = [
    (0.0, 0.1875, (49, 54, 149)), (0.1875, 0.375, (69, 117, 180)), (0.375, 0.75, (116, 173, 209)),
    (0.75, 1.5, (171, 217, 233)), (1.5, 3.0, (224, 243, 248)), (3.0, 6.0, (254, 224, 144)),
    (6.0, 12.0, (253, 174, 97)), (12.0, 24.0, (244, 109, 67)), (24.0, 48.0, (215, 48, 39)),
    (48.0, math.inf, (165, 0, 38)),
]  # fmt: skip


def near(image, color, tol=0):
    """(H, W) bool: pixels within ``tol`` of ``color`` in every channel."""
    return (np.abs(image.astype(int) - np.array(color)) <= tol).all(axis=-1)


# --- colour maps ---------------------------------------------------------------------------------


def test_disparity_ramp_matches_turbo_and_invalid_is_black():
    d = np.tile(np.linspace(0.0, 64.0, 256), (4, 1))  # column j has disparity 64·j/255 → entry j
    valid = np.ones_like(d, bool)
    valid[1, 10] = False
    d[2, 20] = np.nan
    out = viz.colorize_disparity(d, valid=valid, max_disp=64, scale_bar=False)
    assert out.shape == (4, 256, 3) and out.dtype == np.uint8
    assert (out[0] == TURBO).all()
    assert tuple(out[3, 0]) == tuple(TURBO[0]) and tuple(out[3, -1]) == tuple(TURBO[-1])
    assert (out[1, 10] == 0).all() and (out[2, 20] == 0).all()
    clipped = viz.colorize_disparity(np.array([[-5.0, 1000.0]]), max_disp=64, scale_bar=False)
    assert (clipped[0] == TURBO[[0, 255]]).all()


def test_disparity_default_range_is_99th_percentile_at_least_one():
    d = np.arange(10000, dtype=np.float64).reshape(100, 100) / 100.0  # 0 … 99.99
    top = np.percentile(d, 99)
    out = viz.colorize_disparity(d, scale_bar=False)
    assert (out[d >= top] == TURBO[255]).all()
    assert (out[d < top * 0.99] != TURBO[255]).any(axis=-1).all()
    small = viz.colorize_disparity(np.full((2, 2), 0.5), scale_bar=False)  # range 0…1, not 0…0.5
    assert (small == TURBO[128]).all()


def test_disparity_accepts_a_torch_tensor_and_checks_shapes():
    out = viz.colorize_disparity(torch.linspace(0, 10, 20).view(2, 10), max_disp=10, scale_bar=False)
    assert out.shape == (2, 10, 3)
    with pytest.raises(ShapeError, match="disparity"):
        viz.colorize_disparity(np.zeros((4, 5, 3)))
    with pytest.raises(ShapeError, match="valid"):
        viz.colorize_disparity(np.zeros((4, 5)), valid=np.ones((4, 6), bool))


@pytest.mark.parametrize("width", [200, 800, 3000])
def test_scale_bar_adds_gradient_ticks_and_text(width):
    d = np.tile(np.linspace(0.0, 192.0, width), (30, 1))
    plain = viz.colorize_disparity(d, max_disp=192, scale_bar=False)
    out = viz.colorize_disparity(d, max_disp=192)
    bar_h = viz.scale_bar_height(width)
    assert out.shape == (30 + bar_h, width, 3) and bar_h > 10
    assert (out[:30] == plain).all()
    bar = out[30:]
    # the gradient: rows whose ends are the first and last turbo colours and that run through the map
    grad_rows = np.flatnonzero((bar[:, 0] == TURBO[0]).all(-1) & (bar[:, -1] == TURBO[255]).all(-1))
    assert len(grad_rows) >= 6
    assert (bar[grad_rows[0], width // 2] == TURBO[round(255 * (width // 2) / (width - 1))]).all()
    # tick marks: 3–6 black runs in the row under the gradient
    below = bar[grad_rows[-1] + 1]
    runs = np.diff(np.concatenate(([0], (below < 80).all(-1).astype(int), [0])))
    assert 3 <= int((runs == 1).sum()) <= 6
    # labels: dark text pixels below the ticks, taller the wider the image, never tiny
    text = bar[grad_rows[-1] + 2 :]
    ink_rows = np.flatnonzero((text < 100).all(-1).any(axis=1))
    assert len(ink_rows) > 0
    assert ink_rows[-1] - ink_rows[0] + 1 >= (8 if width < 1000 else width / 150)
    unlabelled = viz.colorize_disparity(d, max_disp=192, unit="")
    assert not (unlabelled == out).all()  # the unit is drawn


def test_normals_convention():
    n = np.array([[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [np.nan, 0.0, 1.0]]])
    valid = np.array([[True, True, False, True]])
    out = viz.colorize_normals(n, valid)
    assert out.dtype == np.uint8 and out.shape == (1, 4, 3)
    r, g, b = out[0, 0]
    assert r in (127, 128) and g in (127, 128) and b == 255
    assert out[0, 1, 0] == 255 and out[0, 1, 1] in (127, 128) and out[0, 1, 2] in (127, 128)
    assert (out[0, 2] == 0).all() and (out[0, 3] == 0).all()  # invalid, non-finite


def test_normals_are_shown_at_the_authors_gain():
    # a true-derivative normal of ∂d/∂x = 0.03 (a plane turned ≈ 45° at d/f = 0.03) tilts 1.7°: at gain 32 it is
    # (−0.96, 0, 1) / 1.386 = (−0.693, 0, 0.721): R = round(0.307 · 127.5) = 39, B = round(1.721 · 127.5) = 219
    n = np.array([[[-0.03, 0.0, 1.0]]]) / np.hypot(0.03, 1.0)
    assert tuple(viz.colorize_normals(n)[0, 0]) == (39, 128, 219)
    assert tuple(viz.colorize_normals(n, gain=1)[0, 0]) == (124, 128, 255)  # as given: within 4 levels of flat
    assert viz.NORMAL_DISPLAY_GAIN == 32.0


@pytest.mark.parametrize("index", range(1, len(DEVKIT)))
def test_error_colours_switch_at_devkit_thresholds(index):
    t = DEVKIT[index][0]
    out = viz.colorize_error(np.array([[t * 0.99, t * 1.01, -t * 1.01]]))
    assert tuple(out[0, 0]) == DEVKIT[index - 1][2]
    assert tuple(out[0, 1]) == DEVKIT[index][2] and tuple(out[0, 2]) == DEVKIT[index][2]


def test_error_extremes_invalid_and_max_error():
    out = viz.colorize_error(np.array([[0.0, 1e6, 1.0, np.inf]]), valid=np.array([[1, 1, 0, 1]], bool))
    assert tuple(out[0, 0]) == (49, 54, 149) and out[0, 0, 2] > out[0, 0, 0]  # blue for small
    assert tuple(out[0, 1]) == (165, 0, 38) and out[0, 1, 0] > out[0, 1, 2]  # red for large
    assert (out[0, 2:] == 0).all()
    scaled = viz.colorize_error(np.array([[95.0, 97.0, 5.9, 6.1]]), max_error=96)  # bounds × 2
    assert [tuple(c) for c in scaled[0]] == [DEVKIT[8][2], DEVKIT[9][2], DEVKIT[4][2], DEVKIT[5][2]]


def test_confidence_maps():
    c = np.array([[0.0, 1.0, 0.5, 2.0, 0.3]])
    valid = np.array([[1, 1, 1, 1, 0]], bool)
    out = viz.colorize_confidence(c, valid)
    assert (out[0, 0] == INFERNO[0]).all() and (out[0, 1] == INFERNO[255]).all()
    assert (out[0, 2] == INFERNO[128]).all() and (out[0, 3] == INFERNO[255]).all()
    assert (out[0, 4] == 0).all()
    grey = viz.colorize_confidence(c, colormap="grey")
    assert (grey[0, :3] == [[0] * 3, [255] * 3, [128] * 3]).all()
    with pytest.raises(ValueError, match="inferno"):
        viz.colorize_confidence(c, colormap="viridis")


# --- composition ---------------------------------------------------------------------------------


def test_label_adds_a_strip_with_text():
    image = np.full((20, 300, 3), 7, np.uint8)
    out = viz.label(image, "disparity")
    assert out.shape[1] == 300 and out.shape[0] > 20 + 10
    assert (out[-20:] == image).all()
    strip = out[:-20]
    assert (strip < 100).all(-1).any() and (strip == 255).all(-1).mean() > 0.5


def test_tile_size_arithmetic_and_placement():
    rng = np.random.default_rng(0)
    a, b, c = (rng.integers(0, 256, s, dtype=np.uint8) for s in [(10, 20, 3), (20, 40, 3), (30, 20, 3)])
    out = viz.tile([a, b, c], columns=2, pad=4)  # common width 40: heights 20, 20 | 60
    assert out.shape == (20 + 60 + 3 * 4, 2 * 40 + 3 * 4, 3)
    assert (out[4:24, 48:88] == b).all()  # the widest image is placed unchanged
    assert (out[:4] == WHITE).all() and (out[:, 44:48] == WHITE).all()
    assert (out[28:88, 48:88] == WHITE).all()  # the empty cell
    assert viz.tile([a], columns=3, pad=0).shape == (10, 20, 3)
    strip = viz.label(np.zeros((1, 40, 3), np.uint8), "x").shape[0] - 1
    labelled = viz.tile([a, b, c], columns=3, labels=["a", None, "c"], pad=2)
    assert labelled.shape == (60 + strip + 2 * 2, 3 * 40 + 4 * 2, 3)
    assert viz.tile([a, b], width=10).shape == (5 + 2 * 4, 2 * 10 + 3 * 4, 3)
    with pytest.raises(ValueError):
        viz.tile([])


def test_prediction_panel_layout():
    rng = np.random.default_rng(1)
    h, w = 24, 64
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    d = rng.uniform(0, 30, (h, w))
    n = np.dstack([np.zeros((h, w)), np.zeros((h, w)), np.ones((h, w))])
    strip = viz.label(np.zeros((1, w, 3), np.uint8), "x").shape[0] - 1
    bar = viz.scale_bar_height(w)
    full = viz.prediction_panel(left, d, normals=n, error=np.abs(d - 15), valid=d > 5)
    assert full.shape == (2 * (strip + h + bar) + 3 * 4, 2 * w + 3 * 4, 3)  # the error map carries its legend
    assert (full[4 + strip : 4 + strip + h, 4 : 4 + w] == left).all()
    only = viz.prediction_panel(left, d, max_disp=30)
    assert only.shape == (strip + h + bar + 2 * 4, 2 * w + 3 * 4, 3)
    assert (
        only[4 + strip : 4 + strip + h, 8 + w : 8 + 2 * w] == viz.colorize_disparity(d, max_disp=30, scale_bar=False)
    ).all()
    with pytest.raises(ShapeError, match="disparity"):
        viz.prediction_panel(left, d[:, :-1])


def test_save_png_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    image = rng.integers(0, 256, (13, 17, 3), dtype=np.uint8)
    path = viz.save_png(tmp_path / "a" / "b" / "x.png", image)
    assert path == tmp_path / "a" / "b" / "x.png" and path.is_file()
    assert (cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB) == image).all()
    grey = viz.save_png(str(tmp_path / "g.png"), image[..., 0])
    assert (cv2.imread(str(grey), cv2.IMREAD_GRAYSCALE) == image[..., 0]).all()
    assert cv2.imread(str(grey), cv2.IMREAD_UNCHANGED).shape == (13, 17, 3)  # grey written as three equal channels
    with pytest.raises(DataError, match="ending in .png"):
        viz.save_png(tmp_path / "x.jpg", image)
    assert not (tmp_path / "x.jpg").exists()


def test_prediction_pictures():
    rng = np.random.default_rng(3)
    disparity = rng.uniform(0, 50, (9, 11)).astype(np.float32)
    normals = np.tile(np.float32([0.0, 0.6, 0.8]), (9, 11, 1))
    prediction = Prediction(disparity, normals, None, seconds=0.0)
    pictures = viz.prediction_pictures(prediction)
    assert list(pictures) == ["disp.png", "normals.png"]
    np.testing.assert_array_equal(pictures["disp.png"], viz.colorize_disparity(disparity))
    np.testing.assert_array_equal(pictures["normals.png"], viz.colorize_normals(normals))
    assert list(viz.prediction_pictures(Prediction(disparity, None, None, 0.0))) == ["disp.png"]


# --- charts --------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    "lo, hi", [(0, 1), (0, 4999), (-3.2, 7.7), (0.013, 0.0171), (1e6, 3.5e6), (-1e-5, 0), (5, 5), (0, 1e9)]
)
def test_nice_ticks(lo, hi):
    a, b, ticks = nice_ticks(lo, hi)
    assert 4 <= len(ticks) <= 8 and a <= lo and hi <= b and (a, b) == (ticks[0], ticks[-1])
    step = ticks[1] - ticks[0]
    mantissa = step / 10 ** math.floor(math.log10(step))
    assert min(abs(mantissa - m) for m in (1, 2, 5, 10)) < 1e-6
    assert np.allclose(np.diff(ticks), step)


@pytest.mark.parametrize("lo, hi", [(1, 10), (0.02, 3), (1e-3, 1e4), (1e-9, 1e9), (3, 3.0001)])
def test_log_ticks(lo, hi):
    a, b, ticks, labels = log_ticks(lo, hi)
    assert 4 <= len(ticks) <= 10 and a <= lo and hi <= b and len(labels) == len(ticks)


def test_plot_size_and_series_colours():
    xs = np.arange(100)
    out = viz.plot_curves({"a": (xs, np.sin(xs / 10)), "b": (xs[::3], np.cos(xs[::3] / 10) * 2)}, title="t", ylabel="y")
    assert out.shape == (480, 800, 3) and out.dtype == np.uint8
    for color in viz.PALETTE[:2]:
        assert near(out, color, tol=10).sum() > 50
    assert viz.plot_curves({"a": ([0, 1], [0, 1])}, size=(200, 300)).shape == (200, 300, 3)


@pytest.mark.parametrize(
    "series, drawn",  # drawn: (on a linear y axis, on a log y axis)
    [({}, (False, False)), ({"a": ([], [])}, (False, False)), ({"a": ([3], [7])}, (True, True)),
     ({"a": ([0, 1, 2], [5, 5, 5])}, (True, True)), ({"a": ([0, 1, 2, 3], [1, np.nan, np.inf, 2])}, (True, True)),
     ({"b": ([1, 2], [np.nan, np.nan]), "a": ([0, 1, 2], [1, 2])}, (True, True)), ({"a": ([0, 1], [0, 0])}, (True, False))],
)  # fmt: skip
@pytest.mark.parametrize("log_y", [False, True])
def test_plot_degenerate_series(series, drawn, log_y):
    out = viz.plot_curves(series, log_y=log_y, size=(240, 320))
    assert out.shape == (240, 320, 3)
    color = viz.PALETTE[list(series).index("a")] if "a" in series else viz.PALETTE[0]
    line_pixels = near(out, color, tol=10).sum()
    legend_only = viz.plot_curves({k: ([], []) for k in series}, size=(240, 320))
    assert (line_pixels > near(legend_only, color, tol=10).sum()) == drawn[log_y]


def _level_rows(image, color):
    """Centre rows of the long horizontal runs of ``color``: the steps of a staircase."""
    mask = near(image, color, tol=60)
    rows = np.flatnonzero(mask.sum(axis=1) > 0.15 * image.shape[1])
    groups = np.split(rows, np.flatnonzero(np.diff(rows) > 1) + 1)
    return [g.mean() for g in groups]


def test_log_y_places_decades_at_even_heights():
    xs = [0, 1, 1, 2, 2, 3, 3, 4]
    ys = [1, 1, 10, 10, 100, 100, 1000, 1000]  # a staircase: one flat step per decade
    levels = _level_rows(viz.plot_curves({"s": (xs, ys)}, log_y=True), viz.PALETTE[0])
    assert len(levels) == 4
    gaps = np.diff(levels)
    assert (gaps > 50).all() and np.ptp(gaps) <= 2.0  # equally spaced (top row first)
    linear = _level_rows(viz.plot_curves({"s": (xs, ys)}), viz.PALETTE[0])
    assert np.ptp(np.diff(linear)) > 50  # not so on a linear axis


def test_log_y_skips_non_positive_values():
    out = viz.plot_curves({"a": ([0, 1, 2, 3], [0, -1, 10, 100])}, log_y=True)
    assert out.shape == (480, 800, 3) and near(out, viz.PALETTE[0], tol=10).sum() > 50


# -- issue 14: one scale rule, colour bars and the error legend ------------------------------------


def test_one_scale_rule_the_99th_percentile_of_the_valid_disparities():
    from ninet.viz.images import disparity_range

    d = np.arange(1000, dtype=np.float32).reshape(10, 100)  # 0 … 999
    assert disparity_range(d) == pytest.approx(np.percentile(np.arange(1000), 99))
    valid = d < 500
    assert disparity_range(d, valid) == pytest.approx(np.percentile(np.arange(500), 99))
    assert disparity_range(np.full((2, 2), np.nan)) == 1.0 and disparity_range(np.zeros((2, 2))) == 1.0
    # colorize_disparity's automatic range is that rule
    assert (viz.colorize_disparity(d) == viz.colorize_disparity(d, max_disp=disparity_range(d))).all()


def test_a_panel_with_ground_truth_draws_both_on_the_ground_truths_range():
    from ninet.viz.images import disparity_range

    rng = np.random.default_rng(3)
    h, w = 24, 64
    left = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    gt = np.tile(np.linspace(10, 80, w), (h, 1))
    pred = gt * 0.5  # a prediction at half the range: on its own scale it would look like the ground truth
    panel = viz.prediction_panel(left, pred, error=np.abs(pred - gt), ground_truth=gt)
    strip = viz.label(np.zeros((1, w, 3), np.uint8), "x").shape[0] - 1
    bar = viz.scale_bar_height(w)
    top = disparity_range(gt)
    gt_cell = panel[4 + strip : 4 + strip + h + bar, 8 + w : 8 + 2 * w]
    assert (gt_cell == viz.colorize_disparity(gt, max_disp=top)).all()  # with its colour bar
    row2 = 4 + (strip + h + bar) + 4 + strip
    pred_cell = panel[row2 : row2 + h + bar, 4 : 4 + w]
    assert (pred_cell == viz.colorize_disparity(pred, max_disp=top)).all()
    assert not (pred_cell[:h] == viz.colorize_disparity(pred, scale_bar=False)).all()  # not its own range
    error_cell = panel[row2 : row2 + h + bar, 8 + w : 8 + 2 * w]
    assert (error_cell == viz.colorize_error(np.abs(pred - gt), legend=True)).all()


@pytest.mark.parametrize("width", [120, 640, 1242])
def test_the_error_legend_shows_each_kitti_class_with_its_bounds(width):
    error = np.tile(np.geomspace(0.05, 100, width), (20, 1))
    plain = viz.colorize_error(error)
    out = viz.colorize_error(error, legend=True)
    assert out.shape == (20 + viz.scale_bar_height(width), width, 3) and (out[:20] == plain).all()
    legend = out[20:]
    # a row of swatches: the ten devkit colours, in order, left to right, in equal widths
    rows = [r for r in range(legend.shape[0]) if (legend[r, 0] == DEVKIT[0][2]).all()]
    assert rows
    swatches = legend[rows[0]]
    changes = [tuple(swatches[0])] + [tuple(c) for a, c in zip(swatches[:-1], swatches[1:]) if (a != c).any()]
    assert changes == [colour for _, _, colour in DEVKIT]
    # labels under the swatches: dark text, and more of it on wider images
    text = legend[rows[-1] + 2 :]
    assert (text < 100).all(-1).any()
    if width >= 640:
        ink = (text < 100).all(-1).any(0)
        assert ink[: width // 2].any() and ink[width // 2 :].any()  # labels on both halves
