import json

import pytest

from ninet.bench import measure_peak_gflops, run_bench
from ninet.models.complexity import forward_gflops
from ninet.registry import get_config
from ninet_cli.main import main


@pytest.fixture(scope="module")
def result():
    return run_bench("baseline", "lite", (64, 96), "fp32", "cpu", repeats=3, warmup=1, profile=True)


def test_the_numbers_are_consistent_with_each_other(result):
    res, rows = result
    assert res.min_s <= res.p25_s <= res.median_s <= res.p75_s <= res.max_s
    assert res.network_median_s <= res.median_s * 1.0001  # the network is part of the end-to-end call
    assert res.pairs_per_s == pytest.approx(1 / res.median_s)
    assert res.model_gflops == pytest.approx(forward_gflops(get_config("baseline"), 64, 96))
    assert res.gflops == pytest.approx(res.model_gflops / res.median_s)
    assert res.percent_of_peak == pytest.approx(100 * res.gflops / res.peak_gflops)
    assert res.peak_mem_mb > 50 and res.weights == "untrained" and res.repeats == 3


def test_profile_lists_operators_by_self_time(result):
    _, rows = result
    assert rows and all(r["op"].startswith("aten::") or r["op"] for r in rows)
    times = [r["self_ms"] for r in rows]
    assert times == sorted(times, reverse=True)
    assert any("conv" in r["op"] for r in rows)


def test_peak_is_a_real_measurement():
    peak = measure_peak_gflops("fp32", __import__("torch").device("cpu"), repeats=1)
    assert 1 < peak < 1e5


def test_cli_json_has_the_documented_keys(capsys):
    args = ["bench", "--variant", "baseline", "--size", "64x96", "--precision", "fp32", "--repeats", "2", "--warmup", "0", "--json"]
    assert main(args) == 0
    out = json.loads(capsys.readouterr().out)
    assert {"median_s", "peak_mem_mb", "gflops", "peak_gflops"} <= set(out)
    assert out["size"] == [64, 96] and out["precision"] == "fp32"


@pytest.mark.parametrize("args, message", [
    (["--size", "64by96"], "not HxW"),
    (["--width", "huge"], "--width"),
    (["--repeats", "0"], "--repeats"),
    (["--variant", "nope"], "nope"),
    (["--device", "cuda"], "CUDA"),
    (["--device", "tpu"], "'tpu' is not auto, cpu, cuda"),
    (["--precision", "fp8"], "'fp8' is not one of"),
    (["--threads", "0"], "--threads 0: must be at least 1"),
    (["--size", "20000x20000"], "20000×20000: the pair needs ≈"),
    (["--set", "propagation_iterations=2"], "--set propagation_iterations: sets a checkpoint's options; baseline lite has no"),
])  # fmt: skip
def test_bad_arguments_exit_2_with_one_line(args, message, capsys):
    if message == "CUDA" and __import__("torch").cuda.is_available():
        pytest.skip("a GPU is present")
    assert main(["bench", "--repeats", "1", "--warmup", "0", "--size", "64x64", "--variant", "baseline", *args]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and len(err.splitlines()) == 1


def test_the_library_refuses_what_the_cli_refuses():
    from ninet.errors import ConfigError

    for kwargs, match in (({"precision": "fp8"}, "--precision fp8"), ({"device": "tpu"}, "--device tpu"), ({"threads": 0}, "--threads 0")):
        with pytest.raises(ConfigError, match=match):
            run_bench("baseline", "lite", (64, 64), repeats=1, warmup=0, **{"precision": "fp32", "device": "cpu", **kwargs})


def test_set_times_a_checkpoint_with_the_option(tmp_path):
    import ninet

    torch = __import__("torch")
    torch.manual_seed(0)
    model = ninet.create_model("arl-ndp", width=0.125, local_cost_radius=2, window_match=True)
    checkpoint = ninet.save_checkpoint(tmp_path / "wm.safetensors", model)
    once, _ = run_bench(checkpoint=str(checkpoint), size=(64, 64), precision="fp32", device="cpu", repeats=1, warmup=0)
    thrice, _ = run_bench(checkpoint=str(checkpoint), size=(64, 64), precision="fp32", device="cpu", repeats=1, warmup=0,
                          overrides={"window_match_steps": "3,1,1,1"})  # fmt: skip
    assert thrice.weights == f"{checkpoint} with window_match_steps=3,1,1,1"
    assert thrice.model_gflops == pytest.approx(forward_gflops(model.config.replace(window_match_steps="3,1,1,1"), 64, 64))
    assert thrice.model_gflops > once.model_gflops  # two more full-resolution matches are counted
