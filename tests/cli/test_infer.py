import sys
from pathlib import Path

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


# -- issue 14: every refusal is one line, exit 2, before anything is computed or written ------------


def snapshot(folder):
    """Every file under ``folder`` with its bytes, and every sub-folder: what a refused run must not change."""
    if not folder.exists():
        return None
    return {str(p.relative_to(folder)): (p.read_bytes() if p.is_file() else "dir") for p in sorted(folder.rglob("*"))}


def refused(capsys, args, fragment, out):
    """Run ``ninet ARGS``; assert exit 2, one stderr line holding ``fragment``, no traceback, ``out`` unchanged."""
    before = snapshot(out)
    code = main(args)
    err = capsys.readouterr().err
    assert code == 2, (args, code, err)
    assert len(err.strip().splitlines()) == 1 and fragment in err and "Traceback" not in err, (args, err)
    assert snapshot(out) == before, args
    return err


@pytest.fixture()
def pair(tmp_path):
    _pair(tmp_path / "in", "a")
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    return tmp_path / "in/left/a.png", tmp_path / "in/right/a.png", out


@pytest.mark.parametrize("option, value, fragment", [
    ("--precision", "fp8", "'fp8' is not one of"),
    ("--precision", "xyz", "'xyz' is not one of"),
    ("--device", "tpu", "'tpu' is not auto, cpu, cuda"),
    ("--max-disp", "-5", "--max-disp -5"),
    ("--max-disp", "0", "must be a positive number"),
    ("--tile", "10x10", "--tile 10x10"),
    ("--tile", "big", "expected auto, off or HxW"),
    ("--set", "nonsense=1", "with nonsense=1 is not valid (unknown option(s) nonsense"),
    ("--set", "window_match_steps=2,1,1,1", "repeats scale 0's window match: it needs window_match = true"),
    ("--set", "local_cost_radius=2", "local_cost_radius=2 changes the weights, only options that keep them apply here"),
    ("--set", "propagation_iterations", "--set 'propagation_iterations': expected KEY=VALUE"),
])  # fmt: skip
def test_bad_options_are_refused_before_the_network_runs(pair, tiny_checkpoint, capsys, option, value, fragment):
    left, right, out = pair
    args = ["infer", str(left), str(right), "-o", str(out), "--checkpoint", str(tiny_checkpoint), option, value]
    refused(capsys, args, fragment, out)


def test_cuda_without_cuda_is_one_line(pair, tiny_checkpoint, capsys):
    if __import__("torch").cuda.is_available():
        pytest.skip("a GPU is present")
    left, right, out = pair
    refused(capsys, ["infer", str(left), str(right), "-o", str(out), "--checkpoint", str(tiny_checkpoint), "--device", "cuda"],
            "--device cuda: no CUDA device", out)  # fmt: skip


def test_the_library_refuses_unknown_names_too(tiny_checkpoint):
    from ninet.errors import ConfigError
    from ninet.predict import open_predictor

    for options, match in (({"precision": "fp8"}, "--precision fp8"), ({"device": "tpu"}, "--device tpu"),
                           ({"max_disp": -5}, "--max-disp -5"), ({"tile": "1x1"}, "--tile 1x1")):  # fmt: skip
        with pytest.raises(ConfigError, match=match):
            open_predictor("network", tiny_checkpoint, **options)


def test_outputs_are_checked_before_computing(pair, tiny_checkpoint, capsys, tmp_path, monkeypatch):
    from ninet.predict import network

    left, right, out = pair
    ran = []
    monkeypatch.setattr(network.NetworkPredictor, "_predict_whole", lambda *a: ran.append(1))
    a_file = tmp_path / "result.bin"
    a_file.write_bytes(b"keep")
    base = ["infer", str(left), str(right), "--checkpoint", str(tiny_checkpoint)]
    refused(capsys, [*base, "-o", str(a_file)], "result.bin: exists and is not a folder", out)
    assert a_file.read_bytes() == b"keep"
    refused(capsys, [*base, "-o", str(a_file / "sub")], "result.bin is a file", out)
    if sys.platform.startswith("linux") and Path("/sys").is_dir():  # nobody, root included, may create files in /sys
        refused(capsys, [*base, "-o", "/sys/ninet-test-out/x"], "cannot write the outputs here", out)
    assert not ran  # the network never ran


def test_positional_pair_and_globs_together_are_refused(pair, tiny_checkpoint, capsys, tmp_path):
    left, right, out = pair
    args = ["infer", str(left), str(right), "--left", str(tmp_path / "in/left/*.png"), "--right", str(tmp_path / "in/right/*.png"),
            "-o", str(out), "--checkpoint", str(tiny_checkpoint)]  # fmt: skip
    refused(capsys, args, "not both", out)


def test_a_bad_pair_in_a_batch_does_not_stop_the_others(tmp_path, tiny_checkpoint, capsys):
    for i in range(3):
        _pair(tmp_path / "in", f"f{i}", seed=i)
    (tmp_path / "in/left/f1.png").write_bytes(b"\x89PNG\r\n\x1a\n" + b"\x00" * 40)  # a corrupt PNG
    out = tmp_path / "out"
    code = main(["infer", str(tmp_path / "in/left"), str(tmp_path / "in/right"), "-o", str(out), "--checkpoint", str(tiny_checkpoint)])
    captured = capsys.readouterr()
    assert code == 2
    lines = captured.err.strip().splitlines()
    assert len(lines) == 2 and "f1.png" in lines[0] and "1 of 3 pairs failed" in lines[1], lines
    assert "Traceback" not in captured.err
    assert {p.name for p in out.iterdir()} == {"f0", "f2"} and np.load(out / "f2/disp.npy").shape == (37, 70)
    assert "2 pairs at 70×37" in captured.out


def test_a_pair_too_large_for_the_memory_is_tiled_or_refused(pair, tiny_checkpoint, capsys, monkeypatch):
    from ninet.predict import memory

    left, right, out = pair
    base = ["infer", str(left), str(right), "-o", str(out), "--checkpoint", str(tiny_checkpoint)]
    monkeypatch.setattr(memory, "_meminfo_available", lambda: 1e6)  # 1 MB: not even the smallest tile fits
    err = refused(capsys, base, "70×37: the pair needs ≈", out)
    assert "downscale both views by" in err and "1 MB is available" in err
    refused(capsys, [*base, "--tile", "off"], "ninet infer --tile auto", out)
    monkeypatch.setattr(memory, "_meminfo_available", lambda: None)  # unreadable: no guard
    assert main([*base, "--tile", "64x64"]) == 0
    assert "note: 70×37 needs ≈" in capsys.readouterr().err and np.load(out / "disp.npy").shape == (37, 70)


def test_set_runs_the_checkpoint_with_options_that_keep_its_weights(tmp_path):
    import torch

    from ninet.io.image import read_image

    torch.manual_seed(0)
    model = ninet.create_model("arl-ndp", width=0.125, max_disp=64, local_cost_radius=2, window_match=True)
    with torch.no_grad():
        for stage in model.window_match.values():
            stage.gate.bias.fill_(1.0)  # open: each repeat moves the disparity
    checkpoint = ninet.save_checkpoint(tmp_path / "wm.safetensors", model)
    _pair(tmp_path / "in", "a", size=(40, 72))
    left, right = tmp_path / "in/left/a.png", tmp_path / "in/right/a.png"
    base = ["infer", str(left), str(right), "--checkpoint", str(checkpoint), "--precision", "fp32"]
    assert main([*base, "-o", str(tmp_path / "once")]) == 0
    assert main([*base, "-o", str(tmp_path / "thrice"), "--set", "window_match_steps=3,1,1,1"]) == 0
    once, thrice = np.load(tmp_path / "once/disp.npy"), np.load(tmp_path / "thrice/disp.npy")
    repeated = ninet.create_model(model.config.replace(window_match_steps="3,1,1,1"))  # the reference: same weights
    repeated.load_state_dict(model.state_dict())
    as_tensor = lambda p: torch.from_numpy(read_image(p)).permute(2, 0, 1)[None].float() / 255  # noqa: E731
    with torch.no_grad():
        expected = repeated.eval()(as_tensor(left), as_tensor(right)).disparity[0, 0].numpy()
    np.testing.assert_allclose(thrice, expected, atol=1e-3)
    assert np.abs(thrice - once).max() > 1e-2
