import json

import numpy as np
import pytest
import torch

import ninet
from ninet import io
from ninet.errors import ConfigError
from ninet.eval.breakdown import (
    ERROR_EDGES,
    BreakdownAccumulator,
    breakdown_masks,
    fit_line,
    frame,
    image_breakdown,
    left_band,
    low_texture,
)
from ninet_cli.main import main

# a 2×8 case: ground truth in every bin, known errors (pred − gt); (1, 7) has no ground truth
GT = torch.tensor([[1.0, 5, 10, 20, 40, 80, 150, 200], [2, 7, 12, 30, 50, 100, 130, 0]])[None]
ERR = torch.tensor([[0.5, 3, -1, 2.5, 0, 10, -4, 1], [-2.5, 0, 1.5, -3, 6, 0, 2, 99]])[None]
VALID = GT > 0


def hand_case(occlusion=None) -> dict:
    acc = BreakdownAccumulator()
    left = torch.rand(3, 2, 8)
    acc.add(image_breakdown(GT + ERR, GT, breakdown_masks(GT, VALID, left, occlusion)))
    return acc.compute()


def test_bins_by_hand():
    bins = hand_case()["bins"]
    # (pixels, EPE px, bad-2 %, mean gt, mean pred), worked out by hand from GT and ERR
    expected = {
        "0-8": (4, (0.5 + 3 + 2.5 + 0) / 4, 50.0, 3.75, 4.0),
        "8-16": (2, 1.25, 0.0, 11.0, 11.25),
        "16-32": (2, 2.75, 100.0, 25.0, 24.75),
        "32-64": (2, 3.0, 50.0, 45.0, 48.0),
        "64-128": (2, 5.0, 50.0, 90.0, 95.0),
        ">128": (3, 7 / 3, 100 / 3, 160.0, 159.666666666),
    }
    assert list(bins) == list(expected)
    for name, (n, epe, bad2, gt_mean, pred_mean) in expected.items():
        row = bins[name]
        assert row["pixels"] == n, name
        assert row["share"] == pytest.approx(100 * n / 15), name
        assert row["epe"] == pytest.approx(epe), name
        assert row["bad2"] == pytest.approx(bad2), name
        assert row["gt_mean"] == pytest.approx(gt_mean) and row["pred_mean"] == pytest.approx(pred_mean), name


def test_error_histogram_and_the_all_region_by_hand():
    b = hand_case()
    # |errors| of the 15 valid pixels: 0 ×3 | – | 0.5 | 1, 1, 1.5 | 2, 2.5, 2.5, 3, 3 | 4, 6 | 10 | then none
    assert b["error_histogram"]["edges"] == list(ERROR_EDGES)
    assert b["error_histogram"]["counts"] == [3, 0, 1, 3, 5, 2, 1, 0, 0, 0, 0]
    assert b["regions"]["all"]["pixels"] == 15 and b["regions"]["all"]["share"] == 100.0
    assert b["regions"]["all"]["epe"] == pytest.approx(37.0 / 15)
    assert b["regions"]["all"]["bad2"] == pytest.approx(100 * 7 / 15)  # 3, 2.5, 10, 4, 2.5, 3, 6: 2.0 px is not > 2
    assert sum(b["disparity_histogram"]["gt"]) == sum(b["disparity_histogram"]["pred"]) == 15
    assert "noc" not in b["regions"]  # no occlusion mask given


def test_occlusion_splits_all_and_rest_is_visible_and_off_every_other_region():
    occlusion = torch.zeros_like(VALID)
    occlusion[0, 0, :3] = True
    b = hand_case(occlusion)["regions"]
    assert b["noc"]["pixels"] + b["occ"]["pixels"] == b["all"]["pixels"] and b["occ"]["pixels"] == 3
    masks = breakdown_masks(GT, VALID, torch.rand(3, 2, 8), occlusion)
    rest = masks["rest"]
    assert not (rest & occlusion).any()
    for name in ("edge", "low_texture", "left_band", "frame"):
        assert not (rest & masks[name]).any(), name


def test_fit_line_recovers_a_scaled_and_shifted_prediction():
    acc = BreakdownAccumulator()
    gt = torch.linspace(1, 60, 40).view(1, 5, 8)
    ok = torch.ones_like(gt, dtype=torch.bool)
    acc.add(image_breakdown(0.6 * gt + 7.5, gt, breakdown_masks(gt, ok, torch.rand(3, 5, 8))))
    fit = acc.compute()["fit"]
    assert fit["a"] == pytest.approx(0.6) and fit["b"] == pytest.approx(7.5) and fit["pixels"] == 40
    assert fit_line(np.array([1.0, 2.0, 2.0, 4.0, 4.0]))["a"] is None  # one pixel: no line


def test_low_texture_flat_vs_noise_and_the_slope_threshold():
    g = torch.Generator().manual_seed(0)
    image = torch.full((3, 20, 40), 0.5)
    image[:, :, 20:] = torch.rand(1, 20, 20, generator=g)
    mask = low_texture(image)[0]
    assert mask[:, :14].all() and not mask[:, 26:].any()  # 9×9 window: 4 px either side of the seam are mixed
    # a linear ramp of slope s grey units per pixel has mean gradient s: low texture iff s < 0.01
    x = torch.arange(40, dtype=torch.float32)
    for slope, low in ((0.008, True), (0.012, False)):
        ramp = (0.2 + slope * x).expand(3, 20, 40)
        assert bool(low_texture(ramp)[0, 10, 20]) is low, slope
    with pytest.raises(ConfigError):
        low_texture(image, window=4)


def test_depth_edge_is_three_pixels_either_side_of_a_jump():
    gt = torch.full((1, 9, 30), 10.0)
    gt[..., 10:] = 20.0  # the jump lies between x = 9 and x = 10
    ok = torch.ones_like(gt, dtype=torch.bool)
    edge = breakdown_masks(gt, ok, torch.rand(3, 9, 30))["edge"][0]
    expected = torch.zeros(30, dtype=torch.bool)
    expected[6:14] = True  # 9 − 3 … 10 + 3
    assert (edge == expected).all()


def test_left_band_and_frame():
    gt = torch.tensor([[0.0, 1.0, 3.2, 2.0, 1.0, 0.5, 7.0, 1.0, 1.0, 1.0]])[None]
    evaluated = gt > 0
    evaluated[0, 0, 6] = False  # the 7 px pixel is not evaluated: the band is ⌈3.2⌉ = 4 columns
    assert left_band(gt, evaluated)[0, 0].tolist() == [True] * 4 + [False] * 6
    f = frame((1, 10, 12), px=2)[0]
    assert f.sum() == 120 - 6 * 8 and not f[2:8, 2:10].any() and f[0].all() and f[:, -1].all()


# -- the CLI -------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    return ninet.save_checkpoint(
        tmp_path_factory.mktemp("ckpt") / "m.safetensors", ninet.create_model("baseline", width=0.125)
    )


def test_cli_breakdown_json_and_png_on_kitti2015(capsys, fixtures, tmp_path):
    spec = f"kitti2015:{fixtures / 'kitti2015'}@training"
    png = tmp_path / "bd.png"
    assert main(["eval", spec, "--method", "sgbm", "--limit", "1", "--json", "--breakdown-png", str(png)]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert list(obj["breakdown"]) == ["sgbm"] and obj["images"] == 1
    sgbm = obj["breakdown"]["sgbm"]
    assert sgbm["images"] == 1 and sgbm["method"] == "sgbm"
    assert sum(row["pixels"] for row in sgbm["bins"].values()) == sgbm["regions"]["all"]["pixels"]
    assert sum(row["share"] for row in sgbm["bins"].values()) == pytest.approx(100.0)
    assert set(sgbm["regions"]) == {"all", "edge", "low_texture", "left_band", "frame", "rest"}  # frame 0: no occlusion
    assert sum(sgbm["error_histogram"]["counts"]) == sgbm["regions"]["all"]["pixels"]
    # the breakdown's "all" is the report's: same pixels, same kernel
    everything = sgbm["regions"]["all"]
    assert everything["pixels"] == obj["pixels"] and everything["epe"] == pytest.approx(obj["epe"])
    assert 0.5 < sgbm["fit"]["a"] < 1.5  # SGBM on KITTI: about the right scale
    picture = io.read_image(png)
    assert picture.ndim == 3 and picture.shape[1] == 1800 and picture.shape[0] > 800


def test_cli_compare_puts_both_methods_in_one_table_and_the_json(capsys, fixtures, tiny_checkpoint, tmp_path):
    spec = f"middlebury:{fixtures / 'middlebury2001_2003' / 'tsukuba'}"
    args = [spec, "--checkpoint", str(tiny_checkpoint), "--compare", "sgbm", "--csv", str(tmp_path / "rows.csv")]
    assert main(["eval", *args, "--json"]) == 0
    obj = json.loads(capsys.readouterr().out)
    assert io.read_image(tmp_path / "rows_breakdown.png").shape[1] == 1800  # the default picture, next to the CSV
    assert list(obj["breakdown"]) == ["network", "sgbm"] and obj["method"] == "network"
    network, sgbm = obj["breakdown"]["network"], obj["breakdown"]["sgbm"]
    assert network["regions"]["all"]["pixels"] == sgbm["regions"]["all"]["pixels"]
    assert set(sgbm["regions"]) >= {"noc", "occ"}  # tsukuba has both views' ground truth


def test_breakdown_table_has_the_methods_side_by_side():
    from rich.console import Console

    from ninet.eval.breakdown import BreakdownRun
    from ninet_cli.eval import breakdown_table

    run = BreakdownRun(reports={}, breakdowns={"network": hand_case(), "sgbm": hand_case()}, examples=[])
    columns, rows = run.table()
    assert columns == [("share", "network"), ("epe", "network"), ("epe", "sgbm"), ("bad2", "network"), ("bad2", "sgbm"),
                       ("d1", "network"), ("d1", "sgbm")]  # fmt: skip
    assert [name for name, _ in rows][:2] == ["gt px 0-8", "gt px 8-16"]
    assert rows[0][1][:3] == pytest.approx([100 * 4 / 15, 1.5, 1.5])
    console = Console(width=100, record=True)
    console.print(breakdown_table(run))
    text = console.export_text()
    assert "error breakdown: network vs sgbm" in text and "gt px >128" in text and "left_band" in text
    assert "26.7" in text  # the 0-8 bin's share, % (4 of 15 pixels)


def test_bar_chart_heights_are_proportional_to_the_values():
    from ninet.viz.breakdown import bar_chart
    from ninet.viz.plot import PALETTE

    chart = bar_chart(["a", "b"], {"s": [40.0, 80.0]}, size=(400, 600), values=False)
    blue = (chart == np.array(PALETTE[0], np.uint8)).all(-1)
    blue[:60] = False  # the legend swatch, above the plot
    columns = blue.sum(0)
    first, second = columns[: chart.shape[1] // 2].max(), columns[chart.shape[1] // 2 :].max()
    assert first > 50 and second == pytest.approx(2 * first, abs=2)  # the y axis starts at 0
