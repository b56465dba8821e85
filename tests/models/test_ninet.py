import pytest
import torch

import ninet
from ninet.config import NINetConfig
from ninet.errors import ConfigError
from ninet.models.ninet import EXPORTABLE


@pytest.fixture(scope="module")
def model():
    torch.manual_seed(0)
    m = ninet.create_model("arl-ndp", width=0.125, squeezed_volume=True, max_disp=64).eval()
    with torch.no_grad():
        for p in m.parameters():
            p.add_(torch.randn_like(p) * 0.05)  # non-trivial propagation, residuals and filters
    return m


def test_for_export_switches_every_exportable_module_and_back(model):
    kinds = {type(m) for m in model.modules() if isinstance(m, EXPORTABLE)}
    assert kinds == set(EXPORTABLE)  # the correlation, the squeezed volume and the dynamic filters are all there
    keys = list(model.state_dict())
    assert model.for_export() is model
    assert all(m.export for m in model.modules() if isinstance(m, EXPORTABLE))
    assert list(model.state_dict()) == keys  # a flag, not a weight
    model.for_export(False)
    assert not any(m.export for m in model.modules() if isinstance(m, EXPORTABLE))


def test_export_paths_give_the_same_disparity(model):
    left, right = torch.rand(1, 3, 64, 128), torch.rand(1, 3, 64, 128)
    with torch.no_grad():
        expected = model(left, right)
        got = model.for_export()(left, right)
    model.for_export(False)
    torch.testing.assert_close(got.disparity, expected.disparity, rtol=0, atol=1e-4)
    torch.testing.assert_close(got.normals, expected.normals, rtol=0, atol=1e-5)


def test_normalise_is_imagenet_mean_std(model):
    image = torch.ones(1, 3, 2, 2)
    expected = torch.tensor([(1 - 0.485) / 0.229, (1 - 0.456) / 0.224, (1 - 0.406) / 0.225]).view(1, 3, 1, 1)
    torch.testing.assert_close(model.normalise(image), expected.expand(1, 3, 2, 2))


class _Shift(torch.nn.Module):
    """A stand-in propagation that returns d − 100: below zero everywhere."""

    def forward(self, disparity, confidence, guidance):
        return disparity - 100.0


@pytest.mark.parametrize("clamp", [True, False])
def test_the_propagated_disparity_is_clamped_at_zero(clamp):
    model = ninet.create_model("ndp", width=0.125, max_disp=64, propagation_clamp=clamp).eval()
    model.propagation["s3"] = _Shift()
    with torch.no_grad():
        out = model(torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64))
    # s = 3 has no residual stage: d_3 is the propagation's output
    if clamp:
        assert torch.equal(out.disparities[3], torch.zeros_like(out.disparities[3]))
    else:
        torch.testing.assert_close(out.disparities[3], out.rated_disparities[3] - 100.0)


def test_the_rated_disparities_are_those_entering_each_scale(model):
    with torch.no_grad():
        out = model(torch.rand(1, 3, 64, 128), torch.rand(1, 3, 64, 128))  # a multiple of 64: nothing cropped
    assert [r.shape for r in out.rated_disparities] == [d.shape for d in out.disparities]
    # d̂_s = up2(d_{s+1}) (§4 step 1): the confidence rates that, not the refined d_s
    for s in (2, 1, 0):
        up = torch.nn.functional.interpolate(out.disparities[s + 1], scale_factor=2, mode="bilinear", align_corners=False)
        torch.testing.assert_close(out.rated_disparities[s], up)
        assert not torch.equal(out.rated_disparities[s], out.disparities[s])
    without = ninet.create_model("r", width=0.125, max_disp=64).eval()
    assert without(torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64)).rated_disparities is None


def test_the_output_declares_the_gain_of_its_normals():
    for normalised, gain in ((False, 32.0), (True, 1.0)):
        m = ninet.create_model("r", width=0.125, max_disp=64, normal_gt_normalised_kernel=normalised).eval()
        assert m(torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 64)).normal_gain == gain


# ------------------------------------------------------------------ the output disparity's own normals


@pytest.mark.parametrize("normalised", [False, True])
def test_the_output_normals_are_the_disparitys_own_at_inference_only(normalised):
    from ninet.disparity_normals import surface_normals

    torch.manual_seed(0)
    plain = ninet.create_model("arl-ndp", max_disp=64, normal_gt_normalised_kernel=normalised).eval()
    derived = ninet.create_model("arl-ndp", max_disp=64, normal_gt_normalised_kernel=normalised, disparity_normal_sigma=3.0)
    derived.load_state_dict(plain.state_dict())  # same weights: the option adds none
    left, right = torch.rand(1, 3, 64, 96), torch.rand(1, 3, 64, 96)
    with torch.no_grad():
        base, out = plain(left, right), derived.eval()(left, right)
        torch.testing.assert_close(out.disparity, base.disparity)
        # at the network's gain (1 or 32), so every conversion downstream stays exact
        assert out.normal_gain == base.normal_gain == (1.0 if normalised else 32.0)
        torch.testing.assert_close(out.normals, surface_normals(base.disparity, 3.0, normalised=normalised))
        torch.testing.assert_close(out.normal_pyramid[0], base.normals)  # the sub-net's n_0 is kept
        with torch.autocast("cpu", dtype=torch.bfloat16):
            assert derived(left, right).normals.dtype == torch.float32
        trained = derived.train()(left, right)  # training sees the sub-net's normals
    plain.train()
    with torch.no_grad():
        torch.testing.assert_close(trained.normals, plain(left, right).normals)


def test_a_bad_normal_sigma_is_refused():
    with pytest.raises(ConfigError, match="disparity_normal_sigma must be in 0…32"):
        NINetConfig(disparity_normal_sigma=-1.0)
