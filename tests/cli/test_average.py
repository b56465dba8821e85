import torch

import ninet
from ninet.checkpoint import read_tensors
from ninet_cli.main import main


def test_average_writes_the_mean_checkpoint(tmp_path, capsys):
    paths = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        paths.append(ninet.save_checkpoint(tmp_path / f"step-{seed}.safetensors", ninet.create_model("ldp", max_disp=64)))
    out = tmp_path / "avg" / "mean.safetensors"
    assert main(["average", *map(str, paths), "-o", str(out)]) == 0
    assert "the mean of 2 checkpoints" in capsys.readouterr().out
    first, second, mean = (read_tensors(p) for p in (*paths, out))
    key = next(k for k, v in first.items() if v.is_floating_point() and v.numel() > 1 and not torch.equal(v, second[k]))
    assert torch.allclose(mean[key], (first[key] + second[key]) / 2)


def test_average_bad_input_is_one_line(tmp_path, capsys):
    good = ninet.save_checkpoint(tmp_path / "good.safetensors", ninet.create_model("ldp", max_disp=64))
    state = tmp_path / "step-1.train.safetensors"
    state.write_bytes(b"not a checkpoint")
    assert main(["average", str(good), str(state), "-o", str(tmp_path / "m.safetensors")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "step-1.train.safetensors" in err
    assert main(["average", str(good), str(good), "-o", str(tmp_path / "m.onnx")]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "m.onnx" in err and ".safetensors" in err
    assert not (tmp_path / "m.safetensors").exists()
