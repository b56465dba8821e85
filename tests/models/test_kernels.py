"""The fused C++ kernels against the reference PyTorch ops: values, gradients, fp64 gradcheck, dispatch."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import threading

import pytest
import torch
from torch import nn

from ninet.errors import NinetError
from ninet.models import deform_conv, kernels, local_cost, propagation, warp
from ninet.models.kernels import loader
from tests.models.test_propagation import naive_propagate

pytestmark = pytest.mark.skipif(not kernels.available(), reason=f"fused kernels unavailable: {kernels.reason()}")

LAYOUTS = (torch.contiguous_format, torch.channels_last)


@pytest.fixture
def reference(monkeypatch):
    """Calls a model function on its reference path (``NINET_KERNELS=0``), whatever it dispatches to."""

    def call(fn, *args, **kwargs):
        with monkeypatch.context() as patch:
            patch.setenv(loader.ENV_SWITCH, "0")
            return fn(*args, **kwargs)

    return call


def grads(out: torch.Tensor, inputs, seed: int = 1) -> list[torch.Tensor]:
    """Gradients of <out, g> for a fixed random g, None where an input gets none."""
    g = torch.randn(out.shape, generator=torch.Generator().manual_seed(seed), dtype=torch.float64).to(out.dtype)
    return torch.autograd.grad(out, inputs, g, allow_unused=True)


def leaves(*tensors: torch.Tensor) -> list[torch.Tensor]:
    return [t.detach().clone().requires_grad_() for t in tensors]


def rel_error(got: torch.Tensor, want: torch.Tensor) -> float:
    got, want = got.detach().double(), want.detach().double()
    return float((got - want).norm() / want.norm().clamp_min(1e-12))


# -- DCNv2 columns and convolution --------------------------------------------------------------------


def dcn_inputs(b=2, c=5, h=7, w=9, o=4, spread=3.0, dtype=torch.float32):
    x = torch.randn(b, c, h, w, dtype=dtype)
    offset = spread * torch.randn(b, 18, h, w, dtype=dtype)  # many taps land outside the image
    mask = 2 * torch.rand(b, 9, h, w, dtype=dtype)
    return x, offset, mask, torch.randn(o, c, 3, 3, dtype=dtype), torch.randn(o, dtype=dtype)


def test_deform_zero_offsets_unit_masks_equal_conv2d():
    conv = nn.Conv2d(6, 3, 3, 1, 1)
    x = torch.randn(2, 6, 9, 11)
    got = kernels.deform_conv2d(x, torch.zeros(2, 18, 9, 11), torch.ones(2, 9, 9, 11), conv.weight, conv.bias)
    torch.testing.assert_close(got, conv(x), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("shape", [(2, 5, 7, 9), (1, 16, 13, 6), (1, 3, 1, 6), (2, 4, 5, 1)])
def test_deform_fp32_values_and_gradients_match_reference(reference, layout, shape):
    b, c, h, w = shape
    x, offset, mask, weight, bias = dcn_inputs(b, c, h, w)
    x = x.contiguous(memory_format=layout)
    ref_in, fused_in = leaves(x, offset, mask, weight, bias), leaves(x, offset, mask, weight, bias)
    want = reference(deform_conv.deform_conv2d, *ref_in)
    got = kernels.deform_conv2d(*fused_in)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    assert got.is_contiguous(memory_format=layout)
    for g, r in zip(grads(got, fused_in), grads(want, ref_in)):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("layout", LAYOUTS)
def test_deform_bf16_autocast_matches_reference(reference, layout):
    """The model's fast path: bf16 channels_last features, float32 offsets and masks, a bf16 GEMM."""
    x, offset, mask, weight, bias = dcn_inputs(2, 16, 9, 12)
    x = x.bfloat16().contiguous(memory_format=layout)
    ref_in, fused_in = leaves(x, offset, mask, weight, bias), leaves(x, offset, mask, weight, bias)
    with torch.autocast("cpu", dtype=torch.bfloat16):
        want = reference(deform_conv.deform_conv2d, *ref_in)
        got = kernels.deform_conv2d(*fused_in)
    assert got.dtype == want.dtype
    assert rel_error(got, want) < 1e-2  # both round the same float32 columns to bf16 for the GEMM
    for g, r in zip(grads(got, fused_in), grads(want, ref_in)):
        assert g.dtype == r.dtype
        assert rel_error(g, r) < 2e-2


def test_deform_columns_without_autocast_are_float32_for_bf16_input():
    x, offset, mask, *_ = dcn_inputs(1, 4, 5, 6)
    columns = kernels.deform.deform_columns(x.bfloat16(), offset, mask, 3, 3)
    assert columns.dtype == torch.float32 and columns.shape == (1, 30, 36)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf"), 1e30])
def test_deform_bad_offsets_match_reference(reference, bad):
    x, offset, mask, weight, bias = dcn_inputs(1, 3, 6, 7)
    offset[0, ::5, 1:4, 2:5] = bad
    want = reference(deform_conv.deform_conv2d, x, offset, mask, weight, bias)
    got = kernels.deform_conv2d(x, offset, mask, weight, bias)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_deform_columns_gradcheck_fp64():
    x, offset, mask, *_ = dcn_inputs(2, 2, 4, 5, spread=1.5, dtype=torch.float64)
    inputs = leaves(x, offset, mask)

    def columns(*t):
        return kernels.deform.deform_columns(*t, 3, 3)

    assert torch.autograd.gradcheck(columns, inputs)
    x_cl = inputs[0].detach().contiguous(memory_format=torch.channels_last).requires_grad_()
    assert torch.autograd.gradcheck(columns, [x_cl, *inputs[1:]], fast_mode=True)


def test_deform_dilation_matches_reference(reference):
    x, offset, mask, weight, bias = dcn_inputs(1, 3, 8, 9, dtype=torch.float64)
    want = reference(deform_conv.deform_conv2d, x, offset, mask, weight, bias, dilation=2)
    torch.testing.assert_close(kernels.deform_conv2d(x, offset, mask, weight, bias, dilation=2), want)


# -- NDP sample-and-propagate -------------------------------------------------------------------------


def ndp_inputs(b=2, h=6, w=7, spread=2.0, dtype=torch.float32):
    d = 10 * torch.rand(b, 1, h, w, dtype=dtype)
    c = torch.rand(b, 1, h, w, dtype=dtype)
    guidance = torch.randn(b, 24, h, w, dtype=dtype)
    offsets = spread * guidance[:, :16].reshape(b, 8, 2, h, w)  # a view of a larger tensor, as in the model
    return d, c, torch.tanh(guidance[:, -8:]) / 0.5, offsets


@pytest.mark.parametrize("normalisation, floor", [("paper", 1e-6), ("nlspn", 1.0)])
@pytest.mark.parametrize("shape", [(2, 6, 7), (1, 1, 9), (1, 5, 1), (3, 11, 4)])
def test_propagate_values_and_gradients_match_reference(reference, normalisation, floor, shape):
    inputs = ndp_inputs(*shape)
    ref_in, fused_in = leaves(*inputs), leaves(*inputs)
    want = reference(propagation.propagate, *ref_in, normalisation, 1e-6)
    got = kernels.propagate(*fused_in, floor)
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    for g, r in zip(grads(got, fused_in), grads(want, ref_in)):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-4)


def test_propagate_equals_the_per_pixel_loop():
    d, c, a, off = ndp_inputs(1, 5, 6, spread=1.5, dtype=torch.float64)
    got = kernels.propagate(d, c, a, off, 1e-6)
    torch.testing.assert_close(got[0, 0], naive_propagate(d[0, 0], c[0, 0], a[0], off[0]))


def test_propagate_under_bf16_autocast_stays_float32(reference):
    inputs = ndp_inputs()
    with torch.autocast("cpu", dtype=torch.bfloat16):
        want = reference(propagation.propagate, *inputs)
        got = kernels.propagate(*inputs, 1e-6)
    assert got.dtype == want.dtype == torch.float32
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 1e30])
def test_propagate_bad_offsets_match_reference(reference, bad):
    d, c, a, off = ndp_inputs(1, 6, 7)
    off = off.clone()
    off[0, 2, 0, 1:3, 2:4] = bad
    off[0, 5, 1, 3:5, 0:2] = bad
    want = reference(propagation.propagate, d, c, a, off)
    torch.testing.assert_close(kernels.propagate(d, c, a, off, 1e-6), want, rtol=1e-5, atol=1e-5)


def test_propagate_gradcheck_fp64():
    inputs = leaves(*ndp_inputs(2, 4, 5, spread=1.5, dtype=torch.float64))
    assert torch.autograd.gradcheck(lambda *t: kernels.propagate(*t, 1e-6), inputs)
    assert torch.autograd.gradcheck(lambda *t: kernels.propagate(*t, 1.0), inputs)


# -- warp ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("layout", LAYOUTS)
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_warp_values_and_gradients_match_reference(reference, layout, dtype):
    right = torch.rand(2, 3, 5, 13).to(dtype).contiguous(memory_format=layout)
    disparity = 8 * torch.randn(2, 1, 5, 13)  # pushes both ways past the border
    ref_in, fused_in = leaves(right, disparity), leaves(right, disparity)
    want = reference(warp.warp_right_to_left, *ref_in)
    got = kernels.warp_right_to_left(*fused_in)
    assert got.dtype == want.dtype == torch.float32
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    tol = 1e-4 if dtype == torch.float32 else 1e-2
    for g, r in zip(grads(got, fused_in), grads(want, ref_in)):
        assert g.dtype == r.dtype
        torch.testing.assert_close(g, r, rtol=tol, atol=tol)


def test_warp_integer_disparity_shifts_rows():
    right = torch.arange(20.0).view(1, 1, 2, 10)
    out = kernels.warp_right_to_left(right, torch.full((1, 1, 2, 10), 3.0))
    expected = torch.cat([right[..., :1].expand(1, 1, 2, 3), right[..., :7]], -1)  # border: column 0 repeats
    torch.testing.assert_close(out, expected)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_warp_bad_disparity_matches_reference(reference, bad):
    right, disparity = torch.rand(1, 3, 4, 9), 3 * torch.rand(1, 1, 4, 9)
    disparity[0, 0, 1, 2:5] = bad
    want = reference(warp.warp_right_to_left, right, disparity)
    torch.testing.assert_close(kernels.warp_right_to_left(right, disparity), want)


def test_warp_gradcheck_fp64():
    right = torch.rand(2, 2, 3, 8, dtype=torch.float64)
    disparity = 0.3 + 2.5 * torch.rand(2, 1, 3, 8, dtype=torch.float64)
    assert torch.autograd.gradcheck(kernels.warp_right_to_left, leaves(right, disparity))


# -- the local cost window ----------------------------------------------------------------------------


def window_inputs(b=2, c=5, h=4, w=17, dtype=torch.float32):
    left = local_cost.unit_features(torch.randn(b, c, h, w, dtype=dtype)).to(dtype)
    right = local_cost.unit_features(torch.randn(b, c, h, w, dtype=dtype)).to(dtype)
    return left, right, 6 * torch.randn(b, 1, h, w, dtype=dtype)  # offsets past both borders


@pytest.mark.parametrize("radius", [0, 3])
def test_window_values_and_gradients_match_reference(reference, radius, threads):
    left, right, disparity = window_inputs()
    ref_in, fused_in = leaves(left, right), leaves(left, right)
    want = reference(local_cost.unit_correlation, *ref_in, disparity, radius)
    got = kernels.unit_correlation(*fused_in, disparity, radius)
    assert got.shape == (2, 2 * radius + 1, 4, 17) and got.dtype == want.dtype
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)
    for g, r in zip(grads(got, fused_in), grads(want, ref_in)):
        torch.testing.assert_close(g, r, rtol=1e-4, atol=1e-4)


def test_window_equals_the_per_pixel_loop_and_the_model_path_takes_it():
    left, right, disparity = window_inputs(b=1, c=3, h=2, w=9)
    disparity[0, 0, 0, 0] = float("nan")  # reads the last column, as the warp does
    got = local_cost.unit_correlation(left, right, disparity, 2)  # dispatches to the kernel here
    for y in range(2):
        for x in range(9):
            for j, k in enumerate(range(-2, 3)):
                d = float(disparity[0, 0, y, x])
                pos = 8.0 if d != d else min(max(x - (d + k), 0.0), 8.0)
                x0 = int(pos // 1)
                fx = pos - x0
                x1 = min(x0 + 1, 8)
                sampled = (1 - fx) * right[0, :, y, x0] + fx * right[0, :, y, x1]
                want = float((left[0, :, y, x] * sampled).sum())
                assert float(got[0, j, y, x]) == pytest.approx(want, abs=1e-5)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_window_bad_disparity_matches_reference(reference, bad):
    left, right, disparity = window_inputs(b=1)
    disparity[0, 0, 1, 2:5] = bad
    want = reference(local_cost.unit_correlation, left, right, disparity, 2)
    torch.testing.assert_close(kernels.unit_correlation(left, right, disparity, 2), want)


def test_window_gradcheck_fp64():
    left, right, disparity = window_inputs(b=2, c=2, h=3, w=8, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda l, r: kernels.unit_correlation(l, r, disparity, 2), leaves(left, right))


@pytest.fixture(params=[1, 3], ids=["1-thread", "3-threads"])
def threads(request):
    """1 thread, and 3 (one image then splits into row slabs whose gradient planes are summed)."""
    before = torch.get_num_threads()
    torch.set_num_threads(request.param)
    yield request.param
    torch.set_num_threads(before)


def test_scatter_over_row_slabs_matches_reference(reference, threads):
    x, offset, mask, weight, bias = dcn_inputs(1, 16, 24, 64)
    ref_in, fused_in = leaves(x, offset, mask, weight, bias), leaves(x, offset, mask, weight, bias)
    got, want = kernels.deform_conv2d(*fused_in), reference(deform_conv.deform_conv2d, *ref_in)
    errors = [rel_error(g, r) for g, r in zip(grads(got, fused_in), grads(want, ref_in))]
    inputs = ndp_inputs(1, 24, 64, spread=4.0)
    ref_in, fused_in = leaves(*inputs), leaves(*inputs)
    got, want = kernels.propagate(*fused_in, 1e-6), reference(propagation.propagate, *ref_in)
    errors += [rel_error(g, r) for g, r in zip(grads(got, fused_in), grads(want, ref_in))]
    # float32 rounding; and the reference's grid round trip moves a few positions across a pixel edge, where the
    # offsets' gradient jumps
    assert max(errors) < 1e-4, errors


# -- dispatch and the loader --------------------------------------------------------------------------


def test_switch_and_tracing_select_the_reference_path(monkeypatch):
    x = torch.zeros(1, 2, 3, 3)
    assert kernels.use_fused(x)
    assert not kernels.use_fused(x.half())
    traced = []  # tracing is what the ONNX exporter does
    torch.jit.trace(lambda t: traced.append(kernels.use_fused(t)) or t + 1, (x,), check_trace=False)
    assert traced == [False]
    monkeypatch.setenv(loader.ENV_SWITCH, "0")
    assert not kernels.use_fused(x) and not kernels.available()
    assert "NINET_KERNELS" in kernels.reason()


def test_build_name_changes_with_the_cpu(monkeypatch):
    name = loader.build_name()
    monkeypatch.setattr(loader, "_cpu_flags", lambda: "a different instruction set")
    assert loader.build_name() != name


def fresh_loader(monkeypatch):
    """A fresh process's loader state, restored afterwards."""
    for name, value in (("_tried", False), ("_module", None), ("_reason", None)):
        monkeypatch.setattr(loader, name, value)


def test_without_a_compiler_the_models_use_the_reference_path(monkeypatch, tmp_path):
    fresh_loader(monkeypatch)
    monkeypatch.setenv(loader.ENV_CACHE, str(tmp_path))  # no finished build to import either
    monkeypatch.setenv("CXX", "ninet-no-such-compiler")
    assert not kernels.available() and "no C++ compiler" in kernels.reason()
    conv = nn.Conv2d(3, 4, 3, 1, 1)
    x = torch.randn(1, 3, 5, 6)
    got = deform_conv.deform_conv2d(x, torch.zeros(1, 18, 5, 6), torch.ones(1, 9, 5, 6), conv.weight, conv.bias)
    torch.testing.assert_close(got, conv(x), rtol=1e-5, atol=1e-5)
    with pytest.raises(NinetError, match="unavailable"):
        kernels.warp_right_to_left(torch.rand(1, 3, 2, 4), torch.zeros(1, 1, 2, 4))


def test_a_build_removes_the_lock_file_a_killed_builder_left(monkeypatch, tmp_path):
    monkeypatch.setenv(loader.ENV_CACHE, str(tmp_path))
    folder = tmp_path / loader.build_name()
    folder.mkdir()
    (folder / "lock").touch()  # torch's FileBaton: while it exists, torch's build waits forever
    seen = []

    def compile_(name, directory):
        seen.append((directory / "lock").exists())
        (directory / f"{name}.so").touch()
        return "compiled"

    monkeypatch.setattr(loader, "_compile", compile_)
    monkeypatch.setattr(loader, "_import", lambda name, library: "imported")
    assert loader._build() == "compiled" and seen == [False]
    assert loader._build() == "imported" and seen == [False]  # finished: imported without compiling again


def test_a_killed_lock_holder_does_not_block_the_next_build(tmp_path):
    import fcntl

    path = tmp_path / "build.lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", f"from ninet.models.kernels import loader; import time\n"
         f"with loader.exclusive(__import__('pathlib').Path({str(path)!r})):\n print('held', flush=True); time.sleep(120)"],
        stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with open(path) as handle, pytest.raises(BlockingIOError):
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)  # held while the holder lives
    finally:
        os.kill(holder.pid, signal.SIGKILL)
        holder.wait(timeout=30)
    acquired = threading.Event()

    def take():
        with loader.exclusive(path):
            acquired.set()

    threading.Thread(target=take, daemon=True).start()
    assert acquired.wait(timeout=30)


def test_a_finished_build_imports_without_a_compiler_or_the_lock(tmp_path):
    kernels.extension()
    built = loader.cache_root() / loader.build_name()
    shutil.copytree(built, tmp_path / built.name, ignore=shutil.ignore_patterns("*.o"))
    (tmp_path / built.name / "lock").touch()  # a stale torch lock: the import must not wait on it
    env = {**os.environ, loader.ENV_CACHE: str(tmp_path), "CXX": "ninet-no-such-compiler"}
    probe = "from ninet.models.kernels import loader; print(loader.available(), loader.reason())"
    done = subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, text=True, timeout=120)
    assert done.stdout.split() == ["True", "None"], done.stderr


@pytest.mark.parametrize("threads", [1, 3])
def test_band_paths_equal_the_reference_and_the_pixel_loop(threads):
    from ninet.models.band_sgm import semi_global_cost
    from tests.models.test_band_sgm import naive_path

    torch.manual_seed(9)
    cost = torch.rand(2, 9, 13, 17) * 2
    centre = torch.randint(4, 12, (2, 1, 13, 17)).float()  # jumps of up to 7 px, past a band of 9
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        fused = kernels.band_aggregate(cost, centre, 0.4, 2.0)
    finally:
        torch.set_num_threads(before)
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("NINET_KERNELS", "0")
        reference = semi_global_cost(cost, centre, 0.4, 2.0)
    torch.testing.assert_close(fused, reference, rtol=1e-5, atol=1e-4)
    c, d = cost[1].numpy(), centre[1, 0].long().numpy()
    row = naive_path(c[:, 5], d[5], 0.4, 2.0) + naive_path(c[:, 5, ::-1], d[5, ::-1], 0.4, 2.0)[:, ::-1]  # by hand
    column = naive_path(c[:, :, 8], d[:, 8], 0.4, 2.0) + naive_path(c[:, ::-1, 8], d[::-1, 8], 0.4, 2.0)[:, ::-1]
    torch.testing.assert_close(fused[1, :, 5, 8], torch.from_numpy(row[:, 8] + column[:, 5]).float(), rtol=1e-5, atol=1e-4)
