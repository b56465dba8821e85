import csv
import json
import math

import numpy as np
import pytest
import torch

import ninet
from ninet.errors import CheckpointError, ConfigError, DataError, NinetError
from ninet.eval import evaluate


@pytest.fixture(scope="module")
def sf_sgbm():
    from tests.conftest import FIXTURES

    if not FIXTURES.is_dir():
        pytest.skip(f"real stereo fixtures not found at {FIXTURES}")
    return evaluate(f"sceneflow:{FIXTURES / 'flyingthings3d'}", method="sgbm")


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    torch.manual_seed(0)
    return ninet.save_checkpoint(
        tmp_path_factory.mktemp("ckpt") / "m.safetensors", ninet.create_model("baseline", width=0.125)
    )


@pytest.fixture
def v2_scenes(fixtures, tmp_path):
    """teddy and cones (the scenes with Middlebury v2 masks), in a folder of their own."""
    root = tmp_path / "mb"
    root.mkdir()
    for scene in ("cones", "teddy"):
        (root / scene).symlink_to(fixtures / "middlebury2001_2003" / scene, target_is_directory=True)
    return root


def finite(x) -> bool:
    return x is not None and math.isfinite(x)


# -- Scene Flow ----------------------------------------------------------------------------------


def test_sgbm_on_sceneflow_test_frame(sf_sgbm):
    r = sf_sgbm
    assert r.method == "sgbm" and r.checkpoint is None
    assert list(r.splits.values()) == ["test"]
    assert [row.name for row in r.rows] == ["TEST/A/0000/left/0006"]  # the TEST frame, not the TRAIN one
    row = r.rows[0]
    assert row.size == (540, 960) and row.left.endswith("TEST/A/0000/left/0006.png") and row.seconds > 0
    assert finite(r.epe) and 0 < r.epe < 50 and r.epe == row.metrics["all"]["epe"]
    assert set(r.totals) == {"all", "noc", "occ", "border"}
    assert r.totals["noc"]["pixels"] + r.totals["occ"]["pixels"] == r.totals["all"]["pixels"] == 540 * 960
    assert r.totals["occ"]["epe"] > r.totals["noc"]["epe"]  # SGBM fails where nothing can match
    assert row.occlusion == "lr-left-gt" and row.border == "gt-jumps"  # no mask, no right ground truth in the fixture
    assert 0.3 < r.density < 1 and row.density == r.density
    assert r.normal_source == "disparity" and finite(r.totals["all"]["normal_median"])


def test_sgbm_confidence_ranks_its_filled_holes_and_normals_spread(sf_sgbm):
    # SGBM's confidence is 1 where it matched and 0 where a hole was filled: the split at 0.5 is its
    # density, and the filled holes are the worse pixels (a real frame)
    c = sf_sgbm.confidence
    assert c["images"] == 1 and c["high_share"] == pytest.approx(100 * sf_sgbm.density, abs=0.01)
    assert c["high_bad"] < c["low_bad"] and c["ratio"] < 1
    assert c["oracle_auc"] < c["auc"] < c["bad"]  # ranks better than nothing, worse than the oracle
    assert len(c["curve"]) == 20 and c["curve"][-1] == pytest.approx(c["bad"])
    assert c["bad"] == pytest.approx(sf_sgbm.totals["all"]["bad2"], abs=1e-6)  # one image: the same pixels
    spread = sf_sgbm.normal_spread
    assert spread["gt"] > 0.3 and spread["pred"] > 0.3  # a real scene's normals are not one direction (a constant map: 0)
    assert sf_sgbm.rows[0].normal_spread == spread and sf_sgbm.to_json()["confidence"]["auc"] == c["auc"]


def test_report_json_and_csv(sf_sgbm, tmp_path):
    obj = sf_sgbm.to_json()
    text = json.dumps(obj, allow_nan=False)
    back = json.loads(text)
    assert back["epe"] == sf_sgbm.epe and back["images"] == 1 and back["method"] == "sgbm"
    assert back["occ_epe"] == sf_sgbm.totals["occ"]["epe"] and back["border_epe"] == sf_sgbm.totals["border"]["epe"]
    assert set(back["regions"]) == {"all", "noc", "occ", "border"} and back["occlusion_sources"] == {"lr-left-gt": 1}
    assert len(back["rows"]) == 1 and back["rows"][0]["epe"] == sf_sgbm.epe
    path = sf_sgbm.write_csv(tmp_path / "out" / "rows.csv")
    with open(path, newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert len(rows) == 1
    assert rows[0]["name"] == "TEST/A/0000/left/0006" and (rows[0]["height"], rows[0]["width"]) == ("540", "960")
    assert float(rows[0]["epe"]) == pytest.approx(sf_sgbm.epe, rel=1e-5)
    assert float(rows[0]["occ_epe"]) == pytest.approx(sf_sgbm.totals["occ"]["epe"], rel=1e-5)
    assert rows[0]["occlusion"] == "lr-left-gt" and float(rows[0]["sgbm_density"]) > 0


def test_network_with_a_fresh_checkpoint(fixtures, tiny_checkpoint):
    r = evaluate(f"sceneflow:{fixtures / 'flyingthings3d'}", checkpoint=tiny_checkpoint, method="network")
    assert [row.name for row in r.rows] == ["TEST/A/0000/left/0006"]
    assert finite(r.epe) and r.rows[0].seconds > 0 and r.density is None
    assert "baseline" in r.checkpoint and str(tiny_checkpoint) in r.checkpoint
    assert r.normal_source == "disparity"  # the baseline has no normal branch
    assert r.precision == "fp32" and r.device == "cpu"


def test_max_disp_excludes_far_ground_truth(fixtures):
    spec = f"middlebury:{fixtures / 'middlebury2001_2003' / 'tsukuba'}"
    everything, near = evaluate(spec, method="sgbm"), evaluate(spec, method="sgbm", max_disp=10)
    assert 0 < near.totals["all"]["pixels"] < everything.totals["all"]["pixels"] and near.max_disp == 10


# -- KITTI, Middlebury, folders ------------------------------------------------------------------


def test_kitti2015_val_split_reports_d1(fixtures):
    r = evaluate(f"kitti2015:{fixtures / 'kitti2015'}", method="sgbm")
    assert list(r.splits.values()) == ["val"] and [row.name for row in r.rows] == ["kitti2015/000046_10"]
    d1 = r.totals["all"]["d1"]
    assert finite(d1) and 0 <= d1 <= 100 and r.to_json()["d1"] == d1
    # sparse LiDAR ground truth, no disp_noc for this frame: occlusion unknown, no noc/occ region
    assert r.rows[0].occlusion == "none" and "noc" not in r.totals and "occ" not in r.totals


def test_kitti_disp_noc_gives_the_noc_region(fixtures):
    r = evaluate(f"kitti2015:{fixtures / 'kitti2015'}@training", method="sgbm", limit=2)
    assert [(row.name, row.occlusion) for row in r.rows] == [
        ("kitti2015/000000_10", "none"),
        ("kitti2015/000001_10", "kitti-noc"),
    ]
    noc, occ = r.rows[1].metrics["noc"], r.rows[1].metrics["occ"]
    assert (
        noc["pixels"] > 0 and occ["pixels"] > 0 and noc["pixels"] + occ["pixels"] == r.rows[1].metrics["all"]["pixels"]
    )
    assert r.totals["noc"]["pixels"] == noc["pixels"] and finite(r.totals["noc"]["d1"])


def test_middlebury_v2_scenes_report_noc_and_occ(v2_scenes):
    from ninet.data.spec import open_dataset

    r = evaluate(f"middlebury:{v2_scenes}", method="sgbm", limit=2)
    assert [row.name for row in r.rows] == ["cones", "teddy"]
    assert {row.occlusion for row in r.rows} == {"dataset"} and {row.border for row in r.rows} == {"disc-mask"}
    assert {"all", "noc", "occ", "border"} <= set(r.totals)
    teddy = open_dataset(f"middlebury:{v2_scenes / 'teddy'}", "all")[0]
    m = r.rows[1].metrics
    assert m["noc"]["pixels"] == int((teddy.valid & teddy.masks["nonocc"]).sum())
    assert m["border"]["pixels"] == int((teddy.valid & teddy.masks["disc"]).sum())
    assert m["all"]["pixels"] == int((teddy.valid & teddy.masks["all"]).sum())
    assert finite(r.totals["occ"]["epe"]) and finite(r.totals["all"]["bad2"]) and finite(r.totals["all"]["rmse"])


def test_middlebury_without_masks_uses_the_right_ground_truth(fixtures):
    r = evaluate(f"middlebury:{fixtures / 'middlebury2001_2003'}", method="sgbm", limit=2)
    assert [(row.name, row.occlusion) for row in r.rows] == [("barn1", "lr-right-gt"), ("barn2", "lr-right-gt")]
    assert r.totals["occ"]["pixels"] > 0 and r.totals["noc"]["pixels"] > r.totals["occ"]["pixels"]


def test_folder_occlusion_masks_are_used(fixtures):
    r = evaluate(f"folder:{fixtures / 'sceneflow_flat'}", method="sgbm")
    assert r.rows[0].occlusion == "dataset" and r.totals["occ"]["pixels"] > 0


def write_pair(root, left_size, right_size, with_gt=True):
    import cv2

    for view, (h, w) in (("left", left_size), ("right", right_size)):
        (root / view).mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(root / view / "a.png"), np.random.default_rng(0).integers(0, 255, (h, w, 3), dtype=np.uint8))
    if with_gt:
        (root / "disparity" / "left").mkdir(parents=True)
        np.save(root / "disparity" / "left" / "a.npy", np.full(left_size, 4.0, np.float32))


# -- bad input -----------------------------------------------------------------------------------


def test_bad_input_raises_the_library_errors(tmp_path, fixtures):
    with pytest.raises(DataError, match="unknown dataset spec"):
        evaluate("nosuch:/data", method="sgbm")
    with pytest.raises(DataError, match="not a folder"):
        evaluate(f"kitti2015:{tmp_path / 'missing'}", method="sgbm")
    with pytest.raises(DataError, match="no pairs in split 'test'"):
        evaluate(f"kitti2015:{fixtures / 'kitti2015'}@test", method="sgbm")
    with pytest.raises(ConfigError, match="known methods: network, sgbm"):
        evaluate(f"kitti2015:{fixtures / 'kitti2015'}", method="magic")
    with pytest.raises(ConfigError, match="--precision fp8"):
        evaluate(f"kitti2015:{fixtures / 'kitti2015'}", method="sgbm", precision="fp8")
    with pytest.raises(ConfigError, match="--device tpu"):
        evaluate(f"kitti2015:{fixtures / 'kitti2015'}", method="sgbm", device="tpu")
    with pytest.raises(ConfigError, match="method sgbm runs OpenCV SGBM, not a checkpoint"):
        evaluate(f"kitti2015:{fixtures / 'kitti2015'}", method="sgbm", checkpoint=tmp_path / "any.safetensors")
    pickle_file = tmp_path / "model.pt"
    torch.save({"weights": torch.zeros(3)}, pickle_file)
    with pytest.raises(CheckpointError, match="a pickle / torch.save file, refused"):
        evaluate(f"sceneflow:{fixtures / 'flyingthings3d'}", checkpoint=pickle_file)
    with pytest.raises(CheckpointError, match="no such file"):
        evaluate(f"sceneflow:{fixtures / 'flyingthings3d'}", checkpoint=tmp_path / "none.safetensors")


def test_images_of_different_sizes(tmp_path):
    write_pair(tmp_path / "pairs", (32, 48), (32, 40))
    with pytest.raises(DataError, match="differs from the left view"):
        evaluate(f"folder:{tmp_path / 'pairs'}", method="sgbm")


def test_no_ground_truth(tmp_path):
    write_pair(tmp_path / "pairs", (32, 48), (32, 48), with_gt=False)
    with pytest.raises(DataError, match="has ground truth"):
        evaluate(f"folder:{tmp_path / 'pairs'}", method="sgbm")


def test_no_checkpoint_and_no_bundled_default(monkeypatch, fixtures):
    from ninet.predict import network

    monkeypatch.setattr(network, "DEFAULT_WEIGHTS", "not-installed.safetensors")  # an install without the weights
    with pytest.raises(CheckpointError, match="--checkpoint"):
        evaluate(f"sceneflow:{fixtures / 'flyingthings3d'}")


def test_several_specs_each_on_its_natural_split(fixtures):
    tsukuba = f"middlebury:{fixtures / 'middlebury2001_2003' / 'tsukuba'}"
    r = evaluate(f"synth:1@64x96,{tsukuba}", method="sgbm")  # 96 px wide: SGBM's range is kept below the width
    assert r.splits == {"synth:1@64x96": "val", tsukuba: "all"}
    assert [(row.dataset, row.occlusion, row.border) for row in r.rows] == [
        ("synth", "dataset", "gt-jumps"),
        ("middlebury", "dataset", "disc-mask"),
    ]
    assert r.normal_source == "disparity" and finite(r.totals["all"]["normal_mean"])


def test_bundled_default_checkpoint_and_network_normals(monkeypatch, fixtures, tmp_path):
    from ninet.predict import network

    path = ninet.save_checkpoint(tmp_path / "r.safetensors", ninet.create_model("r", width=0.125))
    monkeypatch.setattr(network, "default_checkpoint", lambda: path)  # what a bundled default would return
    r = evaluate(f"middlebury:{fixtures / 'middlebury2001_2003' / 'tsukuba'}")  # no checkpoint given
    assert str(path) in r.checkpoint and "variant r" in r.checkpoint and finite(r.epe)
    assert r.normal_source == "network"  # variant r has the normal branch
    assert 0 <= r.totals["all"]["normal_median"] <= 180 and r.totals["all"]["normal_pixels"] > 0


def test_the_normals_of_a_model_that_derives_them_from_its_disparity_are_named_so(fixtures, tmp_path):
    path = ninet.save_checkpoint(tmp_path / "r.safetensors", ninet.create_model("r", width=0.125, disparity_normal_sigma=3.0))
    r = evaluate(f"middlebury:{fixtures / 'middlebury2001_2003' / 'tsukuba'}", path)
    assert r.normal_source == "disparity σ 3 px" and r.totals["all"]["normal_pixels"] > 0
