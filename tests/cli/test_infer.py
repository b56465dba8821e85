import numpy as np
import pytest

import ninet
from ninet import io
from ninet_cli.main import main


@pytest.fixture(scope="module")
def tiny_checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "tiny.safetensors"
    return ninet.save_checkpoint(path, ninet.create_model("arl-ndp", width=0.125))


def _pair(folder, name, size=(37, 70), seed=0):
    rng = np.random.default_rng(seed)
    left = rng.integers(0, 255, (*size, 3), dtype=np.uint8)
    io.write_image(folder / "left" / f"{name}.png", left)
    io.write_image(folder / "right" / f"{name}.png", np.roll(left, -3, axis=1))


def test_one_pair_writes_every_file_at_the_input_size(tmp_path, tiny_checkpoint, capsys, fixtures):
    left = fixtures / "kitti2015/training/image_2/000000_10.png"
    right = fixtures / "kitti2015/training/image_3/000000_10.png"
    out = tmp_path / "out"
    assert main(["infer", str(left), str(right), "-o", str(out), "--checkpoint", str(tiny_checkpoint), "--precision", "fp32"]) == 0
    disp = np.load(out / "disp.npy")
    assert disp.shape == (375, 1242) and disp.dtype == np.float32 and np.isfinite(disp).all()
    normals = np.load(out / "normals.npy")
    assert normals.shape == (375, 1242, 3)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=-1), 1, atol=1e-4)
    assert np.load(out / "confidence.npy").shape == (375, 1242)
    kitti, valid = io.read_kitti_disparity(out / "disp_kitti.png")
    np.testing.assert_allclose(kitti[valid], disp[valid], atol=1 / 512 + 1e-6)
    assert io.read_image(out / "disp.png").shape[1] == 1242 and io.read_image(out / "normals.png").shape[:2] == (375, 1242)
    assert "s/pair" in capsys.readouterr().out


def test_folders_and_globs(tmp_path, tiny_checkpoint):
    for i in range(2):
        _pair(tmp_path / "in", f"f{i}", seed=i)
    assert main(["infer", str(tmp_path / "in/left"), str(tmp_path / "in/right"), "-o", str(tmp_path / "a"), "--checkpoint", str(tiny_checkpoint)]) == 0
    assert {p.name for p in (tmp_path / "a").iterdir()} == {"f0", "f1"} and np.load(tmp_path / "a/f1/disp.npy").shape == (37, 70)
    code = main(["infer", "--left", str(tmp_path / "in/left/*.png"), "--right", str(tmp_path / "in/right/*.png"), "-o", str(tmp_path / "b"),
                 "--checkpoint", str(tiny_checkpoint)])  # fmt: skip
    assert code == 0 and (tmp_path / "b/f0/disp.npy").exists()


def test_bad_inputs_keep_what_was_written(tmp_path, tiny_checkpoint, capsys):
    _pair(tmp_path / "in", "a")
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    io.write_image(tmp_path / "small.png", np.zeros((10, 10, 3), np.uint8))
    (tmp_path / "notes.png").write_text("not an image")
    pickle = tmp_path / "model.pt"
    pickle.write_bytes(b"\x80\x04\x95" + b"\x00" * 64)  # a pickle protocol-4 header
    cases = [
        (["infer", str(tmp_path / "in/left/a.png"), str(tmp_path / "small.png")], "small.png: 10×10"),
        (["infer", str(tmp_path / "notes.png"), str(tmp_path / "notes.png")], "notes.png"),
        (["infer", str(tmp_path / "in/left/a.png"), str(tmp_path / "missing.png")], "missing.png: no such file"),
        (["infer", str(tmp_path / "in/left/a.png"), str(tmp_path / "in/right/a.png"), "--checkpoint", str(pickle)], "model.pt: a pickle / torch.save file, refused"),
    ]
    for args, fragment in cases:
        code = main([*args, "-o", str(out)] + ([] if "--checkpoint" in args else ["--checkpoint", str(tiny_checkpoint)]))
        err = capsys.readouterr().err
        assert code == 2 and fragment in err and len(err.strip().splitlines()) == 1, (args, err)
    assert (out / "keep.txt").read_text() == "mine"


def test_variant_mismatch(tmp_path, tiny_checkpoint, capsys):
    _pair(tmp_path / "in", "a")
    code = main(["infer", str(tmp_path / "in/left/a.png"), str(tmp_path / "in/right/a.png"), "-o", str(tmp_path / "o"),
                 "--checkpoint", str(tiny_checkpoint), "--variant", "baseline"])  # fmt: skip
    assert code == 2 and "holds variant 'arl-ndp'" in capsys.readouterr().err
