"""Teacher forcing of the refinement inputs: block targets by a naive loop, the forced disparity by hand,
the model's hook, and a run that forces the same samples again from the same seed."""

import pytest
import torch

import ninet
from ninet.errors import ConfigError
from ninet.train import Trainer
from ninet.train import teacher_forcing as forcing_module
from ninet.train.teacher_forcing import FORCED_SCALES, TeacherForcing, block_target
from tests.train.test_trainer import tiny


def _naive_block_target(target, valid, scale, size):
    block = 2**scale
    b = target.shape[0]
    mean = torch.zeros(b, 1, *size)
    known = torch.zeros(b, 1, *size, dtype=torch.bool)
    for n in range(b):
        for i in range(size[0]):
            for j in range(size[1]):
                rows, cols = slice(i * block, (i + 1) * block), slice(j * block, (j + 1) * block)
                values, ok = target[n, 0, rows, cols], valid[n, 0, rows, cols]
                if values.shape == (block, block) and bool(ok.all()):  # a block past the image is padding: unknown
                    mean[n, 0, i, j], known[n, 0, i, j] = values.mean(), True
    return mean, known


@pytest.mark.parametrize("scale", [0, 1, 2])
def test_block_target_is_the_mean_of_whole_valid_blocks_by_a_naive_loop(scale):
    torch.manual_seed(scale)
    target = torch.rand(2, 1, 13, 22) * 40
    valid = torch.rand(2, 1, 13, 22) > 0.15
    size = (-(-16 // 2**scale), -(-24 // 2**scale))  # the 16×24 padded input at scale s
    mean, known = block_target(target, valid, scale, size)
    expected_mean, expected_known = _naive_block_target(target, valid, scale, size)
    assert torch.equal(known, expected_known) and bool(known.any()) and not bool(known.all())
    assert torch.allclose(torch.where(known, mean, 0), expected_mean, atol=1e-4)


def test_probability_zero_forces_nothing_and_returns_the_input():
    target = torch.full((3, 1, 8, 8), 5.0)
    forcing = TeacherForcing(target, target > 0, probability=0.0, noise=1.0, generator=torch.Generator().manual_seed(0))
    assert forcing.scales.tolist() == [-1, -1, -1]
    d = torch.rand(3, 1, 4, 4)
    assert all(forcing(s, d) is d for s in FORCED_SCALES)


def test_a_forced_sample_enters_its_scale_at_the_block_target_where_known_and_keeps_its_own_elsewhere():
    target = torch.arange(64.0).view(1, 1, 8, 8).repeat(4, 1, 1, 1)
    valid = torch.ones_like(target, dtype=torch.bool)
    valid[:, :, 0, 0] = False  # the top-left block of every scale above 0 is unknown
    forcing = TeacherForcing(target, valid, probability=1.0, noise=0.0, generator=torch.Generator().manual_seed(3))
    forcing.scales = torch.tensor([2, 1, 0, 1])
    own = torch.full((4, 1, 2, 2), -7.0)  # the model's own disparity at scale 2 (−7: told apart from any target)
    out = forcing(2, own)
    # sample 0 at scale 2 by hand: blocks of 4×4 of r·8 + c have means 8·1.5 + 1.5 (+ 4 right, + 32 down)
    assert out[0, 0].tolist() == [[-7.0, 17.5], [45.5, 49.5]]
    assert torch.equal(out[1:], own[1:])  # forced at another scale: untouched here
    at_one = forcing(1, torch.full((4, 1, 4, 4), -7.0))
    assert at_one[1, 0, 0, 0] == -7.0 and at_one[1, 0, 0, 1] == pytest.approx((2 + 3 + 10 + 11) / 4)
    assert torch.equal(at_one[3], at_one[1]) and bool((at_one[0] == -7).all()) and bool((at_one[2] == -7).all())
    at_zero = forcing(0, torch.full((4, 1, 8, 8), -7.0))
    assert at_zero[2, 0, 0, 0] == -7.0 and torch.equal(at_zero[2, 0, 1:], target[2, 0, 1:])


def test_the_noise_is_sized_in_pixels_of_the_forced_scale_and_repeats_from_the_same_seed():
    target = torch.full((64, 1, 64, 64), 100.0)
    valid = torch.ones_like(target, dtype=torch.bool)

    def offset(seed, scale):  # the same draws at both scales: one shape, 16×16, entering either
        forcing = TeacherForcing(target, valid, 1.0, noise=1.0, generator=torch.Generator().manual_seed(seed))
        forcing.scales[:] = scale
        return forcing(scale, torch.zeros(64, 1, 16, 16)) - 100

    at_one = offset(0, 1)
    assert torch.equal(at_one, offset(0, 1)) and not torch.equal(at_one, offset(1, 1))
    assert torch.allclose(offset(0, 2), 2 * at_one, atol=1e-4)  # σ ∝ 2^s: the same draw, twice as far at 1/4
    # σ_iid, σ_smooth ~ U(0, 2) full-res px at s = 1, so E[σ²] = 4/3 for each; the smooth part's
    # bilinear field has a variance below 1: the batch's pooled variance is 4/3 (1 + that) ≈ 2
    assert 1.2 < float(at_one.var()) < 3.2


def test_the_model_hands_each_scale_its_entering_disparity_padded():
    model = ninet.create_model("arl-ndp", width=0.125, max_disp=64).eval()
    torch.manual_seed(0)
    left, right = torch.rand(1, 3, 70, 100), torch.rand(1, 3, 70, 100)  # padded to 128×128
    seen = []

    def entering(scale, d):
        seen.append((scale, tuple(d.shape)))
        return torch.full_like(d, 9.0) if scale == 0 else d

    with torch.no_grad():
        plain = model(left, right)
        identity = model(left, right, lambda s, d: d)
        forced = model(left, right, entering)
    assert torch.equal(identity.disparity, plain.disparity)
    assert seen == [(3, (1, 1, 16, 16)), (2, (1, 1, 32, 32)), (1, (1, 1, 64, 64)), (0, (1, 1, 128, 128))]
    assert bool((forced.rated_disparities[0] == 9.0).all())  # what the full-resolution stage received
    assert torch.equal(forced.disparities[1], plain.disparities[1])  # the scales above are untouched


def test_a_run_forces_the_same_samples_from_the_same_seed_and_none_when_off(tmp_path, monkeypatch):
    calls = []

    class Recording(TeacherForcing):
        def __call__(self, scale, disparity):
            calls.append((scale, tuple(self.scales.tolist())))
            return super().__call__(scale, disparity)

    monkeypatch.setattr(forcing_module, "TeacherForcing", Recording)
    runs = []
    for name, share in (("a", 1.0), ("b", 1.0), ("off", 0.0)):
        calls.clear()
        result = Trainer(tiny(tmp_path, name=name, teacher_forcing=share, seed=4)).fit()
        assert result.status == "completed" and result.skipped_steps == 0
        runs.append(list(calls))
    assert len(runs[0]) == 3 * 4 and [s for s, _ in runs[0][:4]] == [3, 2, 1, 0]  # 3 steps, every scale
    assert all(all(scale in FORCED_SCALES for scale in scales) for _, scales in runs[0])  # share 1: all forced
    assert runs[0] == runs[1] and runs[2] == []


@pytest.mark.parametrize("values, fragment", [({"teacher_forcing": 1.5}, "--teacher-forcing"), ({"teacher_forcing": -0.1}, "--teacher-forcing"),
                                              ({"teacher_noise": -1.0}, "--teacher-noise"), ({"teacher_noise": float("nan")}, "--teacher-noise")])  # fmt: skip
def test_out_of_range_forcing_is_a_config_problem_naming_the_option(tmp_path, values, fragment):
    with pytest.raises(ConfigError, match=fragment):
        tiny(tmp_path, **values)
