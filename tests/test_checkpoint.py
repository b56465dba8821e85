import json

import pytest
import torch

import ninet
from ninet.checkpoint import average_checkpoints, export_checkpoint, load_weights, read_metadata, read_tensors
from ninet.errors import CheckpointError, DataError
from ninet.train.state import load_training_state, save_training_state


@pytest.fixture
def saved(tmp_path):
    model = ninet.create_model("arl-ndp", max_disp=64, propagation_iterations=2)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p) * 0.01)
    path = ninet.save_checkpoint(tmp_path / "model.safetensors", model, metrics={"epe": 1.25}, steps=10)
    return model, path


def test_round_trip_is_bit_exact(saved):
    model, path = saved
    loaded, meta = ninet.load_checkpoint(path)
    assert meta["variant"] == "arl-ndp" and meta["config"]["propagation_iterations"] == 2
    assert meta["metrics"] == {"epe": 1.25} and meta["steps"] == 10
    assert meta["versions"]["torch"] == torch.__version__ and meta["versions"]["ninet"] == ninet.__version__
    assert loaded.config == model.config
    original = model.state_dict()
    for key, value in loaded.state_dict().items():
        assert value.dtype == original[key].dtype and torch.equal(value, original[key]), key
    model.eval()
    pair = torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64)
    with torch.no_grad():
        assert torch.equal(model(*pair).disparity, loaded(*pair).disparity)


def test_metadata_is_plain_json_in_the_header(saved):
    _, path = saved
    header_len = int.from_bytes(path.read_bytes()[:8], "little")
    header = json.loads(path.read_bytes()[8 : 8 + header_len])
    meta = json.loads(header["__metadata__"]["ninet"])
    assert meta["config"]["name"] == "arl-ndp"


def test_wrong_variant_names_the_keys(saved):
    _, path = saved
    other = ninet.create_model("baseline", max_disp=64)
    with pytest.raises(CheckpointError) as info:
        load_weights(other, path)
    message = str(info.value)
    assert "variant 'baseline'" in message and "unexpected keys" in message
    assert "normal_net.* ×" in message and "confidence.* ×" in message and "propagation.* ×" in message


def test_wrong_width_names_shape_mismatch(saved):
    _, path = saved
    other = ninet.create_model("arl-ndp", max_disp=64, width=0.5)
    with pytest.raises(CheckpointError, match=r"\d+ shape-mismatched keys \(.*cost_volume\.\* ×47.*checkpoint \(64,\) vs model \(128,\)"):
        load_weights(other, path)


@pytest.mark.parametrize(
    "content, problem",
    [
        (b"", "too short"),
        (b"version https://git-lfs.github.com/spec/v1\noid sha256:abc\nsize 123\n", "Git LFS pointer"),
        (b"<html><body>404 Not Found</body></html>", "not a valid safetensors"),
        (b"\xff" * 64, "not a valid safetensors"),
        (b"\x80\x04\x95" + b"\x00" * 64, "pickle / torch.save file, refused"),
        (b"PK\x03\x04" + b"\x00" * 64, "pickle / torch.save file, refused"),
    ],
)
def test_bad_files_raise_checkpoint_error(tmp_path, content, problem):
    path = tmp_path / "bad.safetensors"
    path.write_bytes(content)
    with pytest.raises(CheckpointError, match=problem) as info:
        ninet.load_checkpoint(path)
    assert str(path) in str(info.value)


def test_truncated_checkpoint(saved, tmp_path):
    _, path = saved
    cut = tmp_path / "cut.safetensors"
    cut.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with pytest.raises(CheckpointError, match="cut.safetensors"):
        read_tensors(cut)


def test_safetensors_without_ninet_metadata(tmp_path):
    from safetensors.torch import save_file

    path = tmp_path / "plain.safetensors"
    save_file({"a": torch.zeros(2)}, str(path))
    with pytest.raises(CheckpointError, match="without ninet metadata"):
        ninet.read_metadata(path)


def test_missing_and_directory(tmp_path):
    with pytest.raises(CheckpointError, match="no such file"):
        ninet.read_metadata(tmp_path / "none.safetensors")
    with pytest.raises(CheckpointError, match="not a file"):
        ninet.read_metadata(tmp_path)


def test_save_leaves_no_temp_files_and_replaces_atomically(saved):
    model, path = saved
    ninet.save_checkpoint(path, model)
    assert [p.name for p in path.parent.iterdir()] == ["model.safetensors"]


def test_training_state_round_trip(tmp_path):
    model = torch.nn.Linear(3, 2)
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-3)
    model(torch.randn(4, 3)).sum().backward()
    optimizer.step()
    state = {"optimizer": optimizer.state_dict(), "step": 7, "rng": torch.get_rng_state(), "tuple": (1, "a", None)}
    path = save_training_state(tmp_path / "train.safetensors", state)
    back = load_training_state(path)
    assert back["step"] == 7 and back["tuple"] == (1, "a", None) and torch.equal(back["rng"], state["rng"])
    fresh = torch.optim.Adam(torch.nn.Linear(3, 2).parameters(), lr=1.0)
    fresh.load_state_dict(back["optimizer"])
    assert fresh.param_groups[0]["lr"] == 1e-3
    for key in ("exp_avg", "exp_avg_sq", "step"):
        assert torch.equal(fresh.state_dict()["state"][0][key], optimizer.state_dict()["state"][0][key])
    with pytest.raises(CheckpointError, match="not a ninet training-state"):
        load_training_state(ninet.save_checkpoint(tmp_path / "m.safetensors", ninet.create_model("baseline")))


def test_fp16_export_halves_the_size_and_loads_into_fp32(saved, tmp_path):
    from ninet.checkpoint import export_checkpoint

    model, path = saved
    small = export_checkpoint(path, tmp_path / "small.safetensors", card="x")
    assert small.stat().st_size < 0.55 * path.stat().st_size
    loaded, meta = ninet.load_checkpoint(small)
    assert meta["stored_dtype"] == "float16" and meta["card"] == "x" and meta["variant"] == "arl-ndp"
    p = next(iter(loaded.parameters()))
    assert p.dtype == torch.float32
    for key, value in loaded.state_dict().items():
        original = model.state_dict()[key]
        if original.is_floating_point():
            torch.testing.assert_close(value, original.half().float())


def _perturbed(seed: int, **config):
    torch.manual_seed(seed)
    model = ninet.create_model("ldp", max_disp=64, **config)
    with torch.no_grad():
        for p in model.parameters():
            p.add_(torch.randn_like(p))
        for name, buffer in model.named_buffers():
            if name.endswith("num_batches_tracked"):
                buffer.fill_(10 * seed)
            elif buffer.is_floating_point():
                buffer.add_(torch.rand_like(buffer))
    return model


def test_average_is_the_mean_of_each_tensor(tmp_path):
    models = [_perturbed(seed) for seed in (1, 2, 3)]
    paths = [ninet.save_checkpoint(tmp_path / f"s{i}.safetensors", m, metrics={"epe": i}, step=100 * i) for i, m in enumerate(models)]
    average_checkpoints(paths, tmp_path / "mean.safetensors")
    averaged = read_tensors(tmp_path / "mean.safetensors")
    states = [m.state_dict() for m in models]
    checked = 0
    for key, value in averaged.items():
        if key.endswith("num_batches_tracked"):  # a counter: the last source's
            assert value.dtype == torch.int64 and int(value) == 30, key
            continue
        expected = (states[0][key].double() + states[1][key].double() + states[2][key].double()) / 3
        assert value.dtype == torch.float32 and torch.allclose(value.double(), expected, atol=1e-6), key
        checked += 1
    assert checked == len([k for k in states[0] if not k.endswith("num_batches_tracked")])
    model, meta = ninet.load_checkpoint(tmp_path / "mean.safetensors")
    assert meta["metrics"] == {} and [s["step"] for s in meta["averaged_from"]] == [0, 100, 200]
    assert meta["averaged_from"][2]["path"] == str(paths[2]) and model.config == models[0].config


def test_average_refuses_mixed_models_and_overwriting_a_source(tmp_path):
    a = ninet.save_checkpoint(tmp_path / "a.safetensors", _perturbed(1))
    b = ninet.save_checkpoint(tmp_path / "b.safetensors", _perturbed(2, propagation_iterations=5))
    with pytest.raises(CheckpointError, match=r"b\.safetensors: config differs from .*a\.safetensors's \(propagation_iterations\)"):
        average_checkpoints([a, b], tmp_path / "mean.safetensors")
    with pytest.raises(CheckpointError, match="at least two"):
        average_checkpoints([a], tmp_path / "mean.safetensors")
    before = a.read_bytes()
    c = ninet.save_checkpoint(tmp_path / "c.safetensors", _perturbed(3))
    with pytest.raises(DataError, match=r"a\.safetensors: is one of the checkpoints"):
        average_checkpoints([a, c], tmp_path / "." / "a.safetensors")
    assert a.read_bytes() == before and not (tmp_path / "mean.safetensors").exists()


def test_average_of_an_fp16_export_and_a_training_checkpoint_is_float32(tmp_path):
    a = ninet.save_checkpoint(tmp_path / "a.safetensors", _perturbed(1))
    half = export_checkpoint(a, tmp_path / "a16.safetensors")  # the bundled default is stored like this
    b = ninet.save_checkpoint(tmp_path / "b.safetensors", _perturbed(2))
    average_checkpoints([half, b], tmp_path / "mean.safetensors")
    mean, h, f = (read_tensors(p) for p in (tmp_path / "mean.safetensors", half, b))
    key = next(k for k, v in h.items() if v.is_floating_point() and v.numel() > 1)
    assert h[key].dtype == torch.float16 and mean[key].dtype == torch.float32
    assert torch.allclose(mean[key].double(), (h[key].double() + f[key].double()) / 2, atol=1e-6)
    assert "stored_dtype" not in ninet.load_checkpoint(tmp_path / "mean.safetensors")[1]
    average_checkpoints([half, half], tmp_path / "both16.safetensors")  # all fp16: stays fp16, and says so
    assert read_tensors(tmp_path / "both16.safetensors")[key].dtype == torch.float16
    assert read_metadata(tmp_path / "both16.safetensors")["stored_dtype"] == "float16"


def test_set_options_copies_the_weights_under_a_config_that_keeps_them(tmp_path):
    from ninet.checkpoint import load_checkpoint, set_options

    torch.manual_seed(0)
    model = ninet.create_model("arl-ndp", width=0.125, max_disp=64, local_cost_radius=2, window_match=True)
    source = ninet.save_checkpoint(tmp_path / "a.safetensors", model, step=7)
    copy = set_options(source, tmp_path / "b.safetensors", window_match_steps="4,1,2,1")
    stored, tensors = read_metadata(copy), read_tensors(copy)
    assert stored["config"]["window_match_steps"] == "4,1,2,1" and stored["step"] == 7
    assert stored["options_set"] == [{"window_match_steps": {"from": "1,1,1,1", "to": "4,1,2,1"}}]
    assert all(torch.equal(tensors[k], v) for k, v in read_tensors(source).items())
    loaded, _ = load_checkpoint(copy)  # describes itself: no override needed
    assert loaded.config == model.config.replace(window_match_steps="4,1,2,1")
    with pytest.raises(CheckpointError, match="width=0.25 changes the weights"):
        set_options(source, tmp_path / "c.safetensors", width=0.25)
    with pytest.raises(DataError, match="is the checkpoint to copy"):
        set_options(source, source, window_match_steps="2,1,1,1")
    assert not (tmp_path / "c.safetensors").exists()
    from ninet.checkpoint import _write

    old = read_metadata(source)
    del old["config"]["window_match_steps"]  # a checkpoint from before the field: one step per scale
    legacy = _write(tmp_path / "legacy.safetensors", read_tensors(source), old)
    assert read_metadata(set_options(legacy, tmp_path / "d.safetensors", window_match_steps="2,1,1,1"))["options_set"] == [
        {"window_match_steps": {"from": "1,1,1,1", "to": "2,1,1,1"}}
    ]
