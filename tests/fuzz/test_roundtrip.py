"""Property tests: write → read is the identity (or the documented quantisation) on random shapes,
NaN and inf included. Extends tests/io/test_pfm.py and test_disparity_png.py (bit-exact PFM and
on-grid PNG round trips) with what they leave out: the ``read_disparity`` view of a PFM, float64
and (H, W, 1) input, KITTI PNGs of arbitrary (off-grid, out-of-range, non-finite) disparities, and
checkpoints and training states of random tensors."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import ninet
from ninet.checkpoint import read_tensors
from ninet.io import read_disparity, read_kitti_disparity, read_pfm, write_kitti_disparity, write_pfm
from ninet.train.state import load_training_state, save_training_state

SETTINGS = settings(max_examples=60, deadline=None, database=None)
sides = st.integers(1, 48)
float32s = st.floats(width=32, allow_nan=True, allow_infinity=True)


def _bits(array: np.ndarray) -> bytes:
    return np.ascontiguousarray(array).view(np.uint32 if array.dtype == np.float32 else np.uint64).tobytes()


@SETTINGS
@given(data=st.data(), h=sides, w=sides, colour=st.booleans(), little_endian=st.booleans())
def test_pfm_through_read_disparity_keeps_finite_values_and_marks_the_rest_invalid(data, h, w, colour, little_endian):
    array = data.draw(hnp.arrays(np.float32, (h, w, 3) if colour else (h, w), elements=float32s))
    array.flat[0], array.flat[-1] = np.nan, -np.inf
    with tempfile.TemporaryDirectory() as folder:
        path = write_pfm(Path(folder) / "d.pfm", array, little_endian=little_endian)
        raw, (disparity, valid) = read_pfm(path), read_disparity(path)
    first = array if not colour else array[:, :, 0]
    assert _bits(raw) == _bits(array)
    assert disparity.shape == valid.shape == (h, w) and disparity.dtype == np.float32
    np.testing.assert_array_equal(valid, np.isfinite(first))
    assert _bits(disparity[valid]) == _bits(first[valid]) and (disparity[~valid] == 0).all()


@SETTINGS
@given(data=st.data(), h=sides, w=sides, singleton=st.booleans())
def test_pfm_stores_float64_and_h_w_1_input_as_their_float32_values(data, h, w, singleton):
    array = data.draw(
        hnp.arrays(
            np.float64, (h, w, 1) if singleton else (h, w), elements=st.floats(allow_nan=True, allow_infinity=True)
        )
    )
    with tempfile.TemporaryDirectory() as folder, np.errstate(over="ignore"):  # beyond float32: ±inf, as documented
        out = read_pfm(write_pfm(Path(folder) / "d.pfm", array))
        expected = array.reshape(h, w).astype(np.float32)
    assert out.shape == (h, w)
    np.testing.assert_array_equal(np.isnan(out), np.isnan(expected))
    np.testing.assert_array_equal(out[~np.isnan(out)], expected[~np.isnan(expected)])


disparities = st.one_of(
    st.floats(-10, 300, allow_nan=False), st.sampled_from([np.nan, np.inf, -np.inf, 1 / 512, 255.998])
)


@SETTINGS
@given(data=st.data(), h=sides, w=sides)
def test_kitti_png_quantises_any_disparity_to_the_1_256_grid_within_range(data, h, w):
    d = data.draw(hnp.arrays(np.float64, (h, w), elements=disparities))
    with tempfile.TemporaryDirectory() as folder:
        out, valid = read_kitti_disparity(write_kitti_disparity(Path(folder) / "d.png", d))
    steps = np.where(np.isfinite(d), np.clip(np.rint(np.where(np.isfinite(d), d, 0) * 256), 0, 65535), 0)
    np.testing.assert_array_equal(valid, steps > 0)
    np.testing.assert_array_equal(out, (steps / 256).astype(np.float32))
    inside = valid & (d <= 65535 / 256)
    assert (np.abs(out[inside] - d[inside]) <= 1 / 512 + 1e-9).all()  # the quantisation bound
    assert (out[valid & (d > 65535 / 256)] == np.float32(65535 / 256)).all()  # clipped, still valid


DTYPES = [
    torch.float32,
    torch.float16,
    torch.bfloat16,
    torch.float64,
    torch.int64,
    torch.int32,
    torch.uint8,
    torch.bool,
]
shapes = st.lists(st.integers(0, 5), min_size=0, max_size=4).map(tuple)
json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**53), 2**53) | st.floats(allow_nan=False) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=8,
)


@st.composite
def tensors(draw):
    dtype = draw(st.sampled_from(DTYPES))
    shape = draw(shapes)
    if dtype == torch.bool:
        return torch.from_numpy(draw(hnp.arrays(bool, shape))).clone()  # clone: hypothesis may hand out one array twice
    if not dtype.is_floating_point:
        info = torch.iinfo(dtype)
        values = draw(hnp.arrays(np.int64, shape, elements=st.integers(info.min, info.max)))
        return torch.from_numpy(values).to(dtype).clone()
    values = torch.from_numpy(
        draw(hnp.arrays(np.float64, shape, elements=st.floats(allow_nan=True, allow_infinity=True)))
    )
    tensor = values.to(dtype).clone()
    if tensor.numel():
        tensor.view(-1)[0] = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
    return tensor


class _Holder(torch.nn.Module):
    """A module with a ninet config and arbitrary buffers: what save_checkpoint needs, nothing more."""

    def __init__(self, tensors: list[torch.Tensor]):
        super().__init__()
        self.config = ninet.get_config("baseline")
        for i, tensor in enumerate(tensors):
            self.register_buffer(f"t{i}", tensor)


def _same(a: torch.Tensor, b: torch.Tensor) -> bool:
    """Equal dtype, shape and bits (NaN payloads included)."""
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    as_bytes = lambda t: t.reshape(-1).contiguous().view(torch.uint8).numpy().tobytes() if t.numel() else b""
    return as_bytes(a) == as_bytes(b)


@SETTINGS
@given(
    stored=st.lists(tensors(), min_size=1, max_size=6),
    metrics=st.dictionaries(st.text(max_size=8), json_values, max_size=4),
    extra=json_values,
)
def test_checkpoint_round_trip_is_bit_exact_with_its_metadata(stored, metrics, extra):
    with tempfile.TemporaryDirectory() as folder:
        path = ninet.save_checkpoint(Path(folder) / "m.safetensors", _Holder(stored), metrics=metrics, extra=extra)
        meta, back = ninet.read_metadata(path), read_tensors(path)
    assert set(back) == {f"t{i}" for i in range(len(stored))}
    assert all(_same(back[f"t{i}"], tensor) for i, tensor in enumerate(stored))
    assert json.dumps(meta["metrics"], sort_keys=True) == json.dumps(metrics, sort_keys=True)
    assert json.dumps(meta["extra"]) == json.dumps(extra) and meta["config"] == ninet.get_config("baseline").to_dict()


@SETTINGS
@given(stored=st.lists(tensors(), max_size=4), numbers=st.lists(st.floats(allow_nan=False) | st.integers(), max_size=3))
def test_training_state_round_trip_keeps_structure_and_tensor_bits(stored, numbers):
    state = {
        "tensors": stored,
        "numbers": tuple(numbers),
        "by_step": {3: [t.clone() for t in stored[:1]], 7: None},
        "name": "run",
    }
    with tempfile.TemporaryDirectory() as folder:
        back = load_training_state(save_training_state(Path(folder) / "s.safetensors", state))
    assert back["numbers"] == tuple(numbers) and back["name"] == "run" and back["by_step"][7] is None
    assert len(back["tensors"]) == len(stored) and all(_same(a, b) for a, b in zip(back["tensors"], stored))
    assert list(back["by_step"]) == [3, 7] and all(_same(a, b) for a, b in zip(back["by_step"][3], stored[:1]))
