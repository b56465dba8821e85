import torch

from ninet.models.deform_conv import DeformConv2d
from ninet.models.residual import ResidualHourglass, ResidualStage, residual_update


def test_residual_update_scales_by_two_to_the_s_and_clamps_at_zero():
    d = torch.tensor([[[[1.0, 2.0, 5.0]]]])
    r = torch.tensor([[[[0.5, -3.0, 0.0]]]])
    # s = 2: d + 4 R = [3, −10, 5] → ReLU
    assert torch.equal(residual_update(d, r, 2), torch.tensor([[[[3.0, 0.0, 5.0]]]]))
    assert torch.equal(residual_update(d, r, 0), torch.tensor([[[[1.5, 0.0, 5.0]]]]))


def test_residual_update_adds_a_reduced_precision_residual_in_float32():
    d = torch.tensor([[[[100.0]]]])
    r = torch.tensor([[[[0.1]]]], dtype=torch.bfloat16)  # bf16 0.1 = 0.10009765625
    out = residual_update(d, r, 1)
    assert out.dtype == torch.float32 and torch.equal(out, torch.tensor([[[[100.0 + 2 * 0.10009765625]]]]))


def test_fresh_stage_leaves_the_disparity_unchanged():
    stage = ResidualStage(query_ch=13, feature_ch=8, width=0.125, attention=True, dynamic_filtering=True)
    d = torch.rand(1, 1, 8, 12) * 40
    residual = stage(torch.randn(1, 13, 8, 12), torch.randn(1, 8, 8, 12))
    assert torch.equal(residual_update(d, residual, 1), d)


def test_the_plain_hourglass_is_the_deformable_one_with_plain_convs():
    """With zero offsets and unit masks (its initialisation) DCNv2 is a 3×3 conv, so a plain hourglass
    given the deformable one's weights computes the same residual; it has no offset/mask layers."""
    torch.manual_seed(0)
    deformable, plain = ResidualHourglass(13, 0.125, deformable=True), ResidualHourglass(13, 0.125, deformable=False)
    assert not any(isinstance(m, DeformConv2d) for m in plain.modules())
    assert {n for n, _ in plain.named_children()} == {"down1", "conv1", "down2", "conv2", "up2", "skip1", "up1", "skip0", "out"}
    torch.nn.init.normal_(deformable.out.weight, std=0.1)
    weights = {}
    for key, value in deformable.state_dict().items():
        if "offset_mask" in key:
            continue
        weights[key.replace("deform", "conv").replace(".0.conv.", ".0.")] = value
    plain.load_state_dict(weights, strict=True)
    x = torch.randn(2, 13, 16, 20)
    expected = deformable(x)
    assert expected.abs().sum() > 0
    torch.testing.assert_close(plain(x), expected, rtol=1e-4, atol=1e-5)


def test_stage_options_reach_the_modules():
    stage = ResidualStage(13, 8, 0.125, attention=True, dynamic_filtering=False, spatial_attention=False, deformable=False)
    assert stage.attention.net[-1].out_channels == 21 and stage.hourglass.middle == ("conv1", "conv2")
    stage = ResidualStage(13, 8, 0.125, attention=True, dynamic_filtering=False)
    assert stage.attention.net[-1].out_channels == 1 and stage.hourglass.middle == ("deform1", "deform2")
