import json

import numpy as np
import pytest
import torch

import ninet
from ninet_cli.main import main


@pytest.mark.slow
def test_demo_runs_the_whole_chain(tmp_path, capsys):
    model = ninet.create_model("arl-ndp", width=0.125)
    with torch.no_grad():
        model.head.conv.bias.fill_(12.0)  # a constant 12 px start, so the plumbing has points to build
    checkpoint = ninet.save_checkpoint(tmp_path / "m.safetensors", model)
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), "--checkpoint", str(checkpoint), "--precision", "fp32", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    for name in ("left.png", "right.png", "disp.npy", "disp.png", "normals.png", "panel.png", "cloud.ply", "preview.png"):
        assert (out / name).exists(), name
    assert result["cloud"]["points"] > 1000 and result["cloud"]["has_normals"] and result["cloud"]["has_colors"]
    assert result["metrics"]["epe"] > 0 and np.load(out / "disp.npy").shape == (320, 640)
    import open3d as o3d

    cloud = o3d.io.read_point_cloud(str(out / "cloud.ply"))
    points = np.asarray(cloud.points)
    assert len(points) == result["cloud"]["points"] and np.isfinite(points).all() and cloud.has_normals()


@pytest.mark.parametrize("option, value, fragment", [
    ("--precision", "fp8", "'fp8' is not one of"),
    ("--device", "tpu", "'tpu' is not auto, cpu, cuda"),
])  # fmt: skip
def test_bad_options_write_nothing(tmp_path, capsys, option, value, fragment):
    out = tmp_path / "demo"
    assert main(["demo", "-o", str(out), option, value]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and fragment in err and "Traceback" not in err
    assert not out.exists()


def test_the_library_refuses_before_writing(tmp_path):
    from ninet.demo import run_demo
    from ninet.errors import ConfigError

    with pytest.raises(ConfigError, match="--precision fp8"):
        run_demo(tmp_path / "demo", precision="fp8")  # was: NaN files and "the point cloud is empty"
    assert not (tmp_path / "demo").exists()
    (tmp_path / "file").write_text("x")
    with pytest.raises(ninet.DataError, match="exists and is not a folder"):
        run_demo(tmp_path / "file")


def test_the_demo_pair_is_textured_like_a_real_pair():
    # the criterion is the image's texture, never a network's score: a scene of flat surfaces is one
    # no matcher solves (seed 2026 was 94 % low texture; SGBM's EPE on it was 9.3 px)
    from ninet.demo import DEMO_MAX_LOW_TEXTURE, DEMO_SEED, demo_scene
    from ninet.eval.breakdown import low_texture

    def share(seed):
        left = demo_scene(seed)["left"]
        return float(low_texture(torch.from_numpy(left).permute(2, 0, 1).float() / 255).float().mean())

    assert share(DEMO_SEED) <= DEMO_MAX_LOW_TEXTURE, "the generator changed: pick the first seed from 2026 on that passes"
    assert all(share(seed) > DEMO_MAX_LOW_TEXTURE for seed in range(2026, DEMO_SEED))  # the first that passes
