"""SGBM teacher proxies (their left-right check: tests/models/test_sgbm.py): proxies of a pair of known
disparity, the proxy folder's index, ``proxy:DIR`` as a dataset, and ``ninet proxies``."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ninet import io
from ninet.data.proxies import INDEX, proxies, read_index
from ninet.pseudo_labels import sgbm_proxy
from ninet.data.spec import open_dataset
from ninet.errors import DataError
from ninet_cli.main import app, main


def _shifted_pair(d: int, h: int = 96, w: int = 160, seed: int = 0):
    """A random texture seen with a constant disparity d: left(x) = right(x − d)."""
    rng = np.random.default_rng(seed)
    texture = (rng.random((h, w + d)) * 255).astype(np.uint8)
    texture = np.repeat(np.repeat(texture[::2, ::2], 2, 0), 2, 1)[:h, : w + d]  # 2-px grains: matchable
    right = np.stack([texture[:, d:]] * 3, -1)
    left = np.stack([texture[:, :w]] * 3, -1)
    return np.ascontiguousarray(left), np.ascontiguousarray(right)


def test_proxies_of_a_constant_disparity_pair_are_dense_and_exact():
    left, right = _shifted_pair(8)
    disparity, mask = sgbm_proxy(left, right, max_disp=32)
    assert mask.shape == left.shape[:2] and disparity.dtype == np.float32
    assert not mask[:, :8].any()  # the first 8 columns have no match in the right view
    assert mask.mean() > 0.6
    assert np.abs(disparity[mask] - 8).max() <= 1.0 and np.median(disparity[mask]) == pytest.approx(8, abs=0.1)
    assert (disparity[~mask] == 0).all()


def _folder_pairs(root, count=2):
    for i in range(count):
        left, right = _shifted_pair(6 + 2 * i, seed=i)
        io.write_image(root / "left" / f"p{i}.png", left)
        io.write_image(root / "right" / f"p{i}.png", right)
        io.write_kitti_disparity(root / "disp" / f"p{i}.png", np.full(left.shape[:2], 6.0 + 2 * i))
    return f"folder:{root}@left=left/*.png@right=right/*.png@disp=disp/*.png"


def test_ninet_proxies_writes_a_folder_that_trains_as_proxy_data(tmp_path, capsys):
    spec = _folder_pairs(tmp_path / "pairs")
    out = tmp_path / "proxies"
    result = CliRunner().invoke(app, ["proxies", spec, "-o", str(out), "--max-disp", "32"])
    assert result.exit_code == 0, result.output
    index = read_index(out)
    assert [p["name"] for p in index["pairs"]] == ["p0", "p1"] and index["teacher"]["max_disp"] == 32
    quality = index["teacher"]["quality"][0]
    assert quality["pairs"] == 2 and quality["bad2"] == 0.0 and quality["epe"] < 0.5  # against the constant GT
    assert quality["coverage"] == pytest.approx(quality["density"])  # the ground truth is dense
    assert (out / "preview.png").is_file() and "proxy:" in result.output
    dataset = open_dataset(f"proxy:{out}")
    assert len(dataset) == 2
    for i, pair in enumerate(index["pairs"]):
        sample = dataset[i]
        written, kept = io.read_kitti_disparity(out / pair["proxy"])
        np.testing.assert_array_equal(sample.valid[0].numpy(), kept)
        np.testing.assert_allclose(sample.disparity[0].numpy()[kept], written[kept])
        assert pair["density"] == pytest.approx(kept.mean())
    # a second run keeps what is there unless told
    before = (out / INDEX).read_bytes()
    capsys.readouterr()
    assert main(["proxies", spec, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--overwrite" in err[0] and (out / INDEX).read_bytes() == before


def test_proxy_index_problems_are_one_line_naming_the_file(tmp_path):
    with pytest.raises(DataError, match="not a proxy folder"):
        proxies(tmp_path)
    (tmp_path / INDEX).write_text("{broken")
    with pytest.raises(DataError, match=f"{INDEX}: not a proxy index"):
        proxies(tmp_path)
    (tmp_path / INDEX).write_text(json.dumps({"format_version": 99, "pairs": []}))
    with pytest.raises(DataError, match="version 99"):
        proxies(tmp_path)
    pair = {"left": str(tmp_path / "gone.png"), "right": str(tmp_path / "gone.png"), "proxy": "x.png"}
    (tmp_path / INDEX).write_text(json.dumps({"format_version": 1, "teacher": {}, "pairs": [pair]}))
    with pytest.raises(DataError, match="gone.png, which does not exist"):
        proxies(tmp_path)
