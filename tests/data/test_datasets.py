"""Every dataset reader on the real fixtures (../shared/data) and on layouts built here."""

import cv2
import numpy as np
import pytest
import torch

from ninet import io
from ninet.data.folder import folder
from ninet.data.kitti import kitti, kitti_mixed, train_val_split
from ninet.data.middlebury import middlebury
from ninet.data.sample import collate
from ninet.data.sceneflow import sceneflow
from ninet.errors import DataError


def test_flyingthings3d_official_split(fixtures):
    root = fixtures / "flyingthings3d"
    everything = sceneflow(root, "all")
    assert len(everything) == 2 and everything.splits() == {"test": 1, "train": 1}
    test = sceneflow(root, "test")
    assert len(test) == 1 and "/TEST/" in str(test.records[0].left)
    sample = test[0]
    assert sample.left.shape == (3, 540, 960) and sample.disparity.shape == (1, 540, 960)
    reference = io.read_pfm(root / "disparity/TEST/A/0000/left/0006.pfm")
    assert torch.equal(sample.disparity[0], torch.from_numpy(reference))
    assert sample.valid.float().mean() > 0.99 and sample.normal_valid.float().mean() > 0.9
    torch.testing.assert_close(sample.normals.norm(dim=0)[sample.normal_valid[0]], torch.ones(int(sample.normal_valid.sum())))
    assert sample.meta["split"] == "test" and sample.meta["subset"] == "flyingthings3d"
    assert sample.meta["left"].endswith("TEST/A/0000/left/0006.png")


def test_kitti2015_partial_ground_truth_is_named(fixtures):
    root = fixtures / "kitti2015"
    occ = kitti(root, "kitti2015", "all")
    assert len(occ) == 5
    assert sorted(r.left.stem for r in occ.records if r.disparity is not None) == ["000000_10", "000001_10", "000046_10"]
    assert any("disp_occ_0/000002_10.png" in p for p in occ.problems) and any("000003_10" in p for p in occ.problems)
    noc = kitti(root, "kitti2015", "training", gt="noc")
    assert sorted(r.left.stem for r in noc.records) == ["000001_10", "000002_10", "000003_10"]
    sample = noc[0]
    raw = cv2.imread(str(root / "training/disp_noc_0/000001_10.png"), cv2.IMREAD_UNCHANGED)
    assert sample.left.shape == (3, 375, 1242)
    assert torch.equal(sample.valid[0], torch.from_numpy(raw > 0))
    torch.testing.assert_close(sample.disparity[0], torch.from_numpy(raw.astype(np.float32) / 256))
    assert 0.1 < sample.valid.float().mean() < 0.7


def test_kitti2012(fixtures):
    data = kitti(fixtures / "kitti2012", "kitti2012", "training")
    assert len(data) == 2 and data[1].left.shape == (3, 370, 1226)


def test_mixed_kitti_split_is_reproducible_and_disjoint(fixtures):
    args = (fixtures / "kitti2012", fixtures / "kitti2015")
    train, val = kitti_mixed(*args, "train"), kitti_mixed(*args, "val")
    names = lambda d: [r.name for r in d.records]  # noqa: E731
    assert names(train) == names(kitti_mixed(*args, "train"))
    assert not set(names(train)) & set(names(val))
    assert len(train) + len(val) == 5 and len(train) == round(5 * 300 / 394)
    assert {r.extra["year"] for r in train.records + val.records} == {"kitti2012", "kitti2015"}
    # the full-size split is 300 / 94
    fake = [type(train.records[0])(left=train.records[0].left, right=train.records[0].right, name=f"f{i:03d}") for i in range(394)]
    tr, va = train_val_split(fake)
    assert (len(tr), len(va)) == (300, 94)


def test_middlebury_2001_2003_scenes(fixtures):
    root = fixtures / "middlebury2001_2003"
    data = middlebury(root)
    assert sorted(r.name for r in data.records) == sorted(
        ["tsukuba", "venus", "sawtooth", "barn1", "barn2", "bull", "poster", "map", "teddy", "cones", "teddyH", "conesH"]
    )
    by_name = {r.name: i for i, r in enumerate(data.records)}
    tsukuba = data[by_name["tsukuba"]]
    raw = cv2.imread(str(root / "tsukuba/truedisp.row3.col3.pgm"), cv2.IMREAD_UNCHANGED)
    torch.testing.assert_close(tsukuba.disparity[0], torch.from_numpy(np.where(raw > 0, raw / 16.0, 0).astype(np.float32)))
    assert tsukuba.has_occlusion and set(tsukuba.masks) == {"nonocc", "all", "disc"}
    teddy_h = data[by_name["teddyH"]]
    raw = cv2.imread(str(root / "teddyH/disp2.pgm"), cv2.IMREAD_UNCHANGED)
    assert teddy_h.left.shape == (3, 750, 900)
    torch.testing.assert_close(teddy_h.disparity[0].max(), torch.tensor(raw.max() / 2.0, dtype=torch.float32))
    grey = data[by_name["map"]]
    assert torch.equal(grey.left[0], grey.left[1]) and torch.equal(grey.left[1], grey.left[2])
    assert not data[by_name["barn1"]].has_occlusion


def test_middlebury_2014_layout(tmp_path):
    scene = tmp_path / "trainingQ" / "Toy"
    scene.mkdir(parents=True)
    rng = np.random.default_rng(0)
    io.write_image(scene / "im0.png", rng.integers(0, 255, (8, 12, 3), dtype=np.uint8))
    io.write_image(scene / "im1.png", rng.integers(0, 255, (8, 12, 3), dtype=np.uint8))
    disparity = np.full((8, 12), 5.5, np.float32)
    disparity[0, 0] = np.inf
    io.write_pfm(scene / "disp0GT.pfm", disparity)
    mask = np.full((8, 12), 255, np.uint8)
    mask[1, :] = 128
    mask[2, 3] = 0
    cv2.imwrite(str(scene / "mask0nocc.png"), mask)
    (scene / "calib.txt").write_text(
        "cam0=[100 0 6; 0 100 4; 0 0 1]\ncam1=[100 0 6; 0 100 4; 0 0 1]\ndoffs=0\nbaseline=100\nwidth=12\nheight=8\nndisp=20\n"
    )
    data = middlebury(tmp_path, resolution="Q")
    assert len(data) == 1 and data.records[0].extra["ndisp"] == 20 and data.records[0].split == "trainingQ"
    sample = data[0]
    assert not sample.valid[0, 0, 0] and not sample.valid[0, 2, 3] and sample.valid[0, 5, 5]
    assert torch.equal(sample.occlusion[0, 1], torch.ones(12, dtype=torch.bool)) and sample.occlusion.sum() == 12
    assert len(middlebury(tmp_path, resolution="H")) == 0


def test_custom_folder_flattened_sceneflow(fixtures):
    data = folder(fixtures / "sceneflow_flat")
    assert len(data) == 1
    record = data.records[0]
    assert record.disparity.suffix == ".pfm" and record.occlusion.name == "A-0032-0006.png"
    sample = data[0]
    assert sample.left.shape[0] == 3 and sample.has_occlusion and 0 < sample.occlusion.float().mean() < 0.5
    assert sample.valid.float().mean() > 0.99


def test_custom_folder_globs(tmp_path):
    rng = np.random.default_rng(1)
    for name in ("a", "b", "c"):
        io.write_image(tmp_path / f"{name}_L.png", rng.integers(0, 255, (6, 7, 3), dtype=np.uint8))
        if name != "c":
            io.write_image(tmp_path / f"{name}_R.png", rng.integers(0, 255, (6, 7, 3), dtype=np.uint8))
    np.save(tmp_path / "a_disp.npy", np.full((6, 7), 2.0, np.float32))
    data = folder(tmp_path, left="*_L.png", right="*_R.png", disp="*_disp.npy")
    assert [r.name for r in data.records] == ["a", "b"]
    assert any("c_R.png" in p for p in data.problems)
    assert data[0].has_disparity and not data[1].has_disparity


def _write_pair(folder_path, stem, size=(6, 8), right_size=None, disparity=True):
    rng = np.random.default_rng(0)
    for view, shape in (("left", size), ("right", right_size or size)):
        io.write_image(folder_path / "frames_cleanpass" / stem.parent / view / f"{stem.name}.png", rng.integers(0, 255, (*shape, 3), dtype=np.uint8))
    if disparity:
        io.write_pfm(folder_path / "disparity" / stem.parent / "left" / f"{stem.name}.pfm", np.full(size, 3.0, np.float32))


def test_monkaa_and_driving_layouts(tmp_path):
    from pathlib import Path

    _write_pair(tmp_path / "Monkaa", Path("a_rain_of_stones_x2/0000"))
    _write_pair(tmp_path / "Driving", Path("15mm_focallength/scene_forwards/fast/0001"))
    _write_pair(tmp_path / "FlyingThings3D", Path("TEST/B/0100/0006"))
    data = sceneflow(tmp_path, "all")
    assert sorted(r.extra["subset"] for r in data.records) == ["driving", "flyingthings3d", "monkaa"]
    assert len(sceneflow(tmp_path, "train")) == 2 and len(sceneflow(tmp_path, "test")) == 1


def test_bad_folders(tmp_path):
    from pathlib import Path

    with pytest.raises(DataError, match="not a folder"):
        sceneflow(tmp_path / "nope")
    with pytest.raises(DataError, match="no frames_cleanpass"):
        sceneflow(tmp_path)
    with pytest.raises(DataError, match="no image_2"):
        kitti(tmp_path, "kitti2015")
    with pytest.raises(DataError, match="no Middlebury scene"):
        middlebury(tmp_path)
    with pytest.raises(DataError, match="no stereo pairs"):
        folder(tmp_path)
    _write_pair(tmp_path, Path("TRAIN/A/0000/0006"), right_size=(6, 9))
    data = sceneflow(tmp_path)
    with pytest.raises(DataError, match="differs from the left view"):
        data[0]
    (tmp_path / "frames_cleanpass/TRAIN/A/0000/right/0006.png").unlink()
    assert len(sceneflow(tmp_path)) == 0 and "missing right view" in sceneflow(tmp_path).problems[0]


def test_collate_batches_samples(fixtures):
    from ninet.data.augment import Augment

    data = kitti(fixtures / "kitti2015", "kitti2015", "training", transform=Augment(crop=(64, 96)))
    batch = collate([data[0], data[1]])
    assert batch.left.shape == (2, 3, 64, 96) and batch.valid.dtype == torch.bool and len(batch.meta) == 2
    with pytest.raises(ValueError, match="different sizes"):
        collate([kitti(fixtures / "kitti2015", "kitti2015", "training")[0], data[0]])
