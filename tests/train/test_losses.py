"""The §10 losses against values computed by hand on tiny maps."""

import math
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from ninet.disparity_normals import normals_from_disparity
from ninet.data.sample import StereoSample, collate
from ninet.errors import ConfigError, ShapeError
from ninet.train.losses import (
    LossTerms,
    LossWeights,
    NINetLoss,
    confidence_loss,
    disparity_loss,
    normal_loss,
    normal_only_loss,
)
from ninet.models.output import StereoOutput


def _map(values, dtype=torch.float64) -> torch.Tensor:
    """A (1, 1, h, w) map from nested lists."""
    t = torch.tensor(values, dtype=dtype)
    return t.view(1, 1, *t.shape)


def _normals(*vectors) -> torch.Tensor:
    """A (1, 3, 1, N) map of N normals."""
    return torch.tensor(vectors, dtype=torch.float64).t().reshape(1, 3, 1, len(vectors))


# ----------------------------------------------------------------------------------------- disparity


def test_disparity_loss_by_hand():
    pred, target = _map([[0.5, 2.0]]), _map([[0.0, 0.0]])
    valid = torch.ones(1, 1, 1, 2, dtype=torch.bool)
    assert disparity_loss(pred, target, valid).item() == pytest.approx((0.125 + 1.5) / 2)  # ½·0.5², 2 − ½


def test_disparity_loss_ignores_invalid_pixels_and_their_nans():
    pred = _map([[10.5, 12.0], [50.0, 11.0]]).requires_grad_()
    target = _map([[10.0, 10.0], [float("nan"), 10.0]])
    valid = _map([[True, True], [False, True]], torch.bool)
    loss = disparity_loss(pred, target, valid)
    assert loss.item() == pytest.approx((0.125 + 1.5 + 0.5) / 3)  # errors 0.5, 2, 1; the 40 px one is invalid
    loss.backward()
    torch.testing.assert_close(pred.grad, _map([[0.5, 1.0], [0.0, 1.0]]) / 3)  # d SmoothL1 = x (|x| < 1) or sign x


def test_disparity_loss_beta():
    pred, target, valid = _map([[1.0, 3.0]]), _map([[0.0, 0.0]]), torch.ones(1, 1, 1, 2, dtype=torch.bool)
    assert disparity_loss(pred, target, valid, beta=2.0).item() == pytest.approx((0.5 * 1 / 2 + (3 - 1)) / 2)


def test_disparity_loss_without_valid_pixels_is_zero_and_differentiable():
    pred = torch.randn(2, 1, 3, 4, requires_grad=True)
    loss = disparity_loss(pred, torch.full((2, 1, 3, 4), float("nan")), torch.zeros(2, 1, 3, 4, dtype=torch.bool))
    assert loss.item() == 0.0 and loss.requires_grad
    loss.backward()
    assert pred.grad is not None and torch.equal(pred.grad, torch.zeros_like(pred))


def test_disparity_loss_checks_shapes():
    with pytest.raises(ShapeError, match="target"):
        disparity_loss(torch.zeros(1, 1, 2, 2), torch.zeros(1, 1, 2, 3), torch.ones(1, 1, 2, 2, dtype=torch.bool))
    with pytest.raises(ShapeError, match="bool"):
        disparity_loss(torch.zeros(1, 1, 2, 2), torch.zeros(1, 1, 2, 2), torch.ones(1, 1, 2, 2))


# ----------------------------------------------------------------------------------------- normal

#: three pixels: per-pixel losses ℓ = mean_c SmoothL1(n − n_gt)
_N_PRED = _normals((0.6, 0.0, 0.8), (0.0, 0.0, 1.0), (1.0, 0.0, 0.0))
_N_GT = _normals((0.0, 0.0, 1.0), (0.8, 0.0, 0.6), (0.0, 0.0, 1.0))
_L0 = (0.5 * 0.6**2 + 0 + 0.5 * 0.2**2) / 3  # 0.2 / 3
_L1 = (0.5 * 0.8**2 + 0 + 0.5 * 0.4**2) / 3  # 0.4 / 3
_L2 = (0.5 + 0 + 0.5) / 3  # |±1| − ½ per channel


def test_normal_loss_by_hand():
    valid = torch.ones(1, 1, 1, 3, dtype=torch.bool)
    assert _L0 == pytest.approx(0.2 / 3) and _L1 == pytest.approx(0.4 / 3) and _L2 == pytest.approx(1 / 3)
    assert normal_loss(_N_PRED, _N_GT, valid).item() == pytest.approx((_L0 + _L1 + _L2) / 3)  # 1.6 / 9


def test_normal_loss_kitti_weights():
    valid = torch.ones(1, 1, 1, 3, dtype=torch.bool)
    weight = _map([[1.5, 1.0, 0.5]])
    expected = (1.5 * _L0 + 1.0 * _L1 + 0.5 * _L2) / (1.5 + 1.0 + 0.5)  # (0.3 + 0.4 + 0.5) / 3 / 3 = 0.4 / 3
    assert expected == pytest.approx(0.4 / 3)
    assert normal_loss(_N_PRED, _N_GT, valid, weight).item() == pytest.approx(expected)
    # only relative weights matter
    assert normal_loss(_N_PRED, _N_GT, valid, 2 * weight).item() == pytest.approx(expected)


def test_normal_loss_ignores_invalid_pixels_even_with_weight():
    pred = torch.cat([_N_PRED, _normals((1.0, 0.0, 0.0))], dim=3)
    target = torch.cat([_N_GT, torch.full((1, 3, 1, 1), float("nan"), dtype=torch.float64)], dim=3)
    valid = _map([[True, True, True, False]], torch.bool)
    weight = _map([[1.5, 1.0, 0.5, 1.5]])
    assert normal_loss(pred, target, valid, weight).item() == pytest.approx(0.4 / 3)


def test_normal_loss_without_weight_is_zero():
    pred = torch.randn(1, 3, 2, 2, requires_grad=True)
    loss = normal_loss(pred, torch.randn(1, 3, 2, 2), torch.ones(1, 1, 2, 2, dtype=torch.bool), torch.zeros(1, 1, 2, 2))
    assert loss.item() == 0.0
    loss.backward()
    assert torch.equal(pred.grad, torch.zeros_like(pred))


# ----------------------------------------------------------------------------------------- confidence


def test_confidence_loss_three_regimes_by_hand():
    target = _map([[10.0, 10.0, 10.0, 10.0]])
    pred = _map([[10.2, 11.0, 7.0, 10.1]])  # |Δ| = 0.2 (< C1: right), 1.0 (between), 3.0 (> C2: wrong), 0.1
    c = _map([[0.8, 0.3, 0.6, 0.0]])
    valid = _map([[True, True, True, False]], torch.bool)  # the last would add 1 − 0 = 1
    expected = ((1 - 0.8) + 0.0 + 0.6) / 3
    assert confidence_loss(c, pred, target, valid).item() == pytest.approx(expected)


def test_log_confidence_loss_by_hand_and_its_gradient_at_saturation():
    target = _map([[10.0, 10.0, 10.0, 10.0]])
    pred = _map([[10.2, 11.0, 7.0, 10.1]])  # right, neither, wrong, right (not valid)
    c = _map([[0.8, 0.3, 0.6, 0.0]])
    valid = _map([[True, True, True, False]], torch.bool)
    expected = (-math.log(0.8) + 0.0 - math.log(1 - 0.6)) / 3
    assert confidence_loss(c, pred, target, valid, log=True).item() == pytest.approx(expected)
    # a right pixel at z = −48 (c ≈ 1.4e-21, the bundled v5 heads): the linear form's pull on z is c(1 − c),
    # nothing; the log form's is 1 − c ≈ 1
    for log, pull in ((False, 1.4e-21), (True, 1.0)):
        z = torch.full((1, 1, 1, 1), -48.0, requires_grad=True)
        confidence_loss(torch.sigmoid(z), _map([[10.0]]).float(), _map([[10.0]]).float(), _map([[True]], torch.bool), log=log).backward()
        assert -z.grad.item() == pytest.approx(pull, rel=0.05)
    # c exactly 0 or 1 stays finite
    ends = confidence_loss(_map([[0.0, 1.0]]), _map([[10.0, 13.0]]), _map([[10.0, 10.0]]), _map([[True, True]], torch.bool), log=True)
    assert math.isfinite(ends.item()) and ends.item() > 10


def test_confidence_loss_thresholds_are_strict():
    target = torch.zeros(1, 1, 1, 2, dtype=torch.float64)
    pred = _map([[0.5, 1.5]])  # exactly C1 and exactly C2: neither regime
    valid = torch.ones(1, 1, 1, 2, dtype=torch.bool)
    assert confidence_loss(_map([[0.3, 0.7]]), pred, target, valid).item() == 0.0
    assert confidence_loss(_map([[0.3, 0.7]]), pred, target, valid, c1=0.6, c2=1.4).item() == pytest.approx(
        ((1 - 0.3) + 0.7) / 2
    )


def test_confidence_loss_clamps_out_of_range_confidence():
    target, valid = torch.zeros(1, 1, 1, 2, dtype=torch.float64), torch.ones(1, 1, 1, 2, dtype=torch.bool)
    # right pixel with c = 1.2: max(1 − 1.2, 0) = 0; wrong pixel with c = −0.5: max(−0.5, 0) = 0
    assert confidence_loss(_map([[1.2, -0.5]]), _map([[0.0, 5.0]]), target, valid).item() == 0.0


def test_confidence_loss_detaches_the_disparity():
    target = _map([[10.0, 10.0, 10.0]])
    pred = _map([[10.2, 11.0, 13.0]]).requires_grad_()
    c = _map([[0.8, 0.3, 0.6]]).requires_grad_()
    loss = confidence_loss(c, pred, target, torch.ones(1, 1, 1, 3, dtype=torch.bool))
    assert loss.grad_fn is not None
    loss.backward()
    assert pred.grad is None
    torch.testing.assert_close(c.grad, _map([[-1 / 3, 0.0, 1 / 3]]))


def test_balanced_confidence_loss_weighs_each_class_half():
    target = _map([[10.0] * 5])
    pred = _map([[10.2, 10.1, 13.0, 14.0, 7.0]])  # two right (|Δ| < C1), three wrong (> C2)
    c = _map([[0.8, 0.6, 0.6, 0.3, 0.0]]).requires_grad_()
    valid = torch.ones(1, 1, 1, 5, dtype=torch.bool)
    loss = confidence_loss(c, pred, target, valid, balanced=True)
    assert loss.item() == pytest.approx(0.5 * ((0.2 + 0.4) / 2) + 0.5 * ((0.6 + 0.3 + 0.0) / 3))
    loss.backward()  # each right pixel pulls with 1/4, each wrong one pushes with 1/6
    torch.testing.assert_close(c.grad, _map([[-1 / 4, -1 / 4, 1 / 6, 1 / 6, 1 / 6]]))
    # the plain mean at c = ½ everywhere pushes every c down while wrong pixels outnumber right ones
    half = torch.full_like(target, 0.5).requires_grad_()
    confidence_loss(half, pred, target, valid).backward()
    assert half.grad.sum() > 0
    half.grad = None
    confidence_loss(half, pred, target, valid, balanced=True).backward()
    assert half.grad.sum().item() == pytest.approx(0.0, abs=1e-12)  # balanced: no net push


def test_balanced_confidence_loss_with_one_class_or_none():
    target, valid = _map([[0.0, 0.0]]), torch.ones(1, 1, 1, 2, dtype=torch.bool)
    c = _map([[0.2, 0.4]])
    assert confidence_loss(c, _map([[3.0, 4.0]]), target, valid, balanced=True).item() == pytest.approx(0.5 * 0.3)
    nothing = torch.zeros_like(valid)
    c.requires_grad_()
    loss = confidence_loss(c, _map([[3.0, 0.0]]), target, nothing, balanced=True)
    loss.backward()
    assert loss.item() == 0.0 and torch.equal(c.grad, torch.zeros_like(c))


def test_balanced_confidence_loss_counts_the_classes_over_the_batch():
    """Per image, an image without right pixels would only push c down (the collapse of issue 16)."""
    target = _map([[10.0] * 4])
    one = (_map([[10.1, 13.0, 14.0, 7.0]]), _map([[0.8, 0.6, 0.3, 0.1]]))  # 1 right, 3 wrong
    two = (_map([[10.1, 10.2, 10.3, 17.0]]), _map([[0.4, 0.5, 0.9, 0.7]]))  # 3 right, 1 wrong
    valid = torch.ones(2, 1, 1, 4, dtype=torch.bool)
    batch = confidence_loss(
        torch.cat([one[1], two[1]]), torch.cat([one[0], two[0]]), torch.cat([target] * 2), valid, balanced=True
    )
    # by hand: right pixels c = 0.8, 0.4, 0.5, 0.9 → mean(1 − c) = 0.35; wrong c = 0.6, 0.3, 0.1, 0.7 → 0.425
    assert batch.item() == pytest.approx(0.5 * 0.35 + 0.5 * 0.425)  # per image it would be 0.408…


def test_the_confidence_term_rates_the_disparity_the_head_saw():
    """c_s is predicted for the disparity entering scale s; the final d_s (after propagation and
    residual) is another disparity, and its error must not label c_s."""
    out = _output(normals=False)
    # the head saw 10 + 3 at s = 0 (|Δ| = 3 > C2: wrong), the final d_0 is 10.5 (|Δ| = 0.5: neither)
    out.rated_disparities = [torch.full_like(d, 13.0) for d in out.disparities]
    terms = NINetLoss(LossWeights(confidence_balanced=False, confidence_log=False))(out, _batch()).terms
    # every scale: |Δ| = 3, wrong, loss c_s: 0.9, 0.9, 0.3, 0.25 (the final disparities would give 0, 0.9, 0, 0.75)
    for s, expected in enumerate(_CONF):
        assert terms[f"confidence/s{s}"] == pytest.approx(expected, rel=1e-6)


# ----------------------------------------------------------------------------------------- NINetLoss

#: per-scale constant errors and outputs of the hand-built pyramid, s = 0 … 3
_ERR = [0.5, -2.0, 1.0, 0.0]
_NORMAL = [(0.6, 0.0, 0.8), (0.0, 0.0, 1.0), (0.8, 0.0, 0.6), (1.0, 0.0, 0.0)]
_CONF = [0.9, 0.9, 0.3, 0.25]
#: the terms by hand (GT: d = 10, n = (0, 0, 1) everywhere)
_LD = [0.125, 1.5, 0.5, 0.0]
_LN = [0.2 / 3, 0.0, 0.4 / 3, 1 / 3]
_LC_PLAIN = [0.0, 0.9, 0.0, 0.75]  # linear: |Δ| = 0.5 (= C1: neither), 2 (> C2: c), 1 (neither), 0 (< C1: 1 − c)
#: the default (log form, class-balanced): −log(1 − 0.9) at s = 1 (wrong), −log 0.25 at s = 3 (right), each class ½
_LC = [0.0, -math.log(0.1) / 2, 0.0, -math.log(0.25) / 2]


def _batch(b=1, h=8, w=8, d=10.0):
    normals = torch.zeros(b, 3, h, w)
    normals[:, 2] = 1.0
    return SimpleNamespace(
        disparity=torch.full((b, 1, h, w), d),
        valid=torch.ones(b, 1, h, w, dtype=torch.bool),
        normals=normals,
        normal_valid=torch.ones(b, 1, h, w, dtype=torch.bool),
        normal_weight=torch.ones(b, 1, h, w),
    )


def _output(b=1, h=8, w=8, normals=True, confidence=True, requires_grad=False) -> StereoOutput:
    sizes = [(-(-h // 2**s), -(-w // 2**s)) for s in range(4)]  # ⌈H / 2^s⌉

    def leaf(t):
        return t.requires_grad_() if requires_grad else t

    ds = [leaf(torch.full((b, 1, *hw), 10.0 + e)) for hw, e in zip(sizes, _ERR)]
    ns = [leaf(torch.tensor(n).view(1, 3, 1, 1).repeat(b, 1, *hw)) for hw, n in zip(sizes, _NORMAL)]
    cs = [leaf(torch.full((b, 1, *hw), c)) for hw, c in zip(sizes, _CONF)]
    return StereoOutput(
        disparity=ds[0],
        disparities=ds,
        normal_pyramid=ns if normals else None,
        confidence_pyramid=cs if confidence else None,
    )


def test_loss_weight_defaults_are_the_papers():
    w = LossWeights()
    assert w.scales == (1.0, 0.8, 0.8, 0.6) and (w.disparity, w.normal, w.confidence) == (5.0, 50.0, 1.0)
    assert (w.c1, w.c2, w.max_disp, w.smooth_l1_beta) == (0.5, 1.5, 192.0, 1.0)


def test_ninet_loss_equals_the_hand_summed_formula():
    out = NINetLoss()(_output(), _batch())
    assert isinstance(out, LossTerms)
    lam_s = [1.0, 0.8, 0.8, 0.6]
    expected = sum(lam_s[s] * (5.0 * _LD[s] + 50.0 * _LN[s] + 1.0 * _LC[s]) for s in range(4))
    # = 1.0·(0.625 + 3.333) + 0.8·(7.5 + 1.1513) + 0.8·(2.5 + 6.667) + 0.6·(16.667 + 0.6931)
    assert expected == pytest.approx(3.958333 + 6.921034 + 7.333333 + 10.415888, rel=1e-6)
    assert out.total.item() == pytest.approx(expected, rel=1e-6)
    for s in range(4):
        assert out.terms[f"disparity/s{s}"] == pytest.approx(_LD[s], abs=1e-6)
        assert out.terms[f"normal/s{s}"] == pytest.approx(_LN[s], abs=1e-6)
        assert out.terms[f"confidence/s{s}"] == pytest.approx(_LC[s], abs=1e-6)
    assert out.terms["disparity"] == pytest.approx(0.625 + 0.8 * 7.5 + 0.8 * 2.5, rel=1e-6)
    assert out.terms["normal"] == pytest.approx(50 * (0.2 / 3 + 0.8 * 0.4 / 3 + 0.6 / 3), rel=1e-6)
    assert out.terms["confidence"] == pytest.approx(0.8 * _LC[1] + 0.6 * _LC[3], rel=1e-6)
    parts = out.terms["disparity"] + out.terms["normal"] + out.terms["confidence"]
    assert out.terms["total"] == pytest.approx(parts, rel=1e-6) and all(
        isinstance(v, float) for v in out.terms.values()
    )


def test_ninet_loss_custom_weights():
    weights = LossWeights(scales=(0.0, 1.0, 0.0, 0.0), disparity=2.0, normal=0.0, confidence=3.0, confidence_log=False)
    out = NINetLoss(weights)(_output(), _batch())
    assert out.total.item() == pytest.approx(2.0 * 1.5 + 3.0 * 0.45, rel=1e-6)
    plain = LossWeights(scales=(0.0, 1.0, 0.0, 0.6), disparity=0.0, normal=0.0, confidence_balanced=False, confidence_log=False)
    assert NINetLoss(plain)(_output(), _batch()).total.item() == pytest.approx(0.9 + 0.6 * 0.75, rel=1e-6)


def test_variants_without_normals_or_confidence_skip_those_terms():
    lam_s = [1.0, 0.8, 0.8, 0.6]
    out = NINetLoss()(_output(normals=False, confidence=False), _batch())
    assert set(out.terms) == {f"disparity/s{s}" for s in range(4)} | {"disparity", "total"}
    assert out.total.item() == pytest.approx(sum(lam_s[s] * 5.0 * _LD[s] for s in range(4)), rel=1e-6)
    out = NINetLoss()(_output(normals=True, confidence=False), _batch())
    assert "normal" in out.terms and not any(k.startswith("confidence") for k in out.terms)
    assert out.total.item() == pytest.approx(sum(lam_s[s] * (5 * _LD[s] + 50 * _LN[s]) for s in range(4)), rel=1e-6)
    # a batch without normals is fine for a model without the normal branch
    batch = SimpleNamespace(disparity=torch.full((1, 1, 8, 8), 10.0), valid=torch.ones(1, 1, 8, 8, dtype=torch.bool))
    assert NINetLoss()(_output(normals=False, confidence=True), batch).terms["confidence"] == pytest.approx(
        0.8 * _LC[1] + 0.6 * _LC[3], rel=1e-6
    )
    linear = NINetLoss(LossWeights(confidence_log=False))(_output(normals=False, confidence=True), batch)
    assert linear.terms["confidence"] == pytest.approx(0.8 * 0.45 + 0.6 * 0.375, rel=1e-6)  # the paper's HITNet form


def test_gradients_reach_every_pyramid_level():
    sizes = [(16 >> s, 16 >> s) for s in range(4)]
    ds = [(10.0 + 2.0 * torch.randn(2, 1, *hw)).requires_grad_() for hw in sizes]  # errors in all three regimes
    ns = [torch.nn.functional.normalize(torch.randn(2, 3, *hw), dim=1).requires_grad_() for hw in sizes]
    cs = [torch.rand(2, 1, *hw).requires_grad_() for hw in sizes]
    out = StereoOutput(disparity=ds[0], disparities=ds, normal_pyramid=ns, confidence_pyramid=cs)
    NINetLoss()(out, _batch(b=2, h=16, w=16)).total.backward()
    for level in out.disparities + out.normal_pyramid + out.confidence_pyramid:
        assert level.grad is not None and level.grad.abs().sum() > 0


def test_outputs_one_pixel_larger_than_the_pooled_target_are_cropped():
    out = _output(h=9, w=13)  # d_1 is 5×7, its ground truth 4×6
    assert [tuple(d.shape[-2:]) for d in out.disparities] == [(9, 13), (5, 7), (3, 4), (2, 2)]
    loss = NINetLoss()(out, _batch(h=9, w=13))
    assert loss.terms["disparity/s1"] == pytest.approx(1.5) and loss.terms["normal/s3"] == pytest.approx(1 / 3)


def test_outputs_of_the_wrong_size_are_rejected():
    out = _output()
    out.disparities[2] = torch.zeros(1, 1, 4, 4)  # should be 2×2
    with pytest.raises(ShapeError, match=r"disparities\[2\]"):
        NINetLoss()(out, _batch())
    out = _output()
    out.normal_pyramid = out.normal_pyramid[:3]
    with pytest.raises(ConfigError, match="normal_pyramid"):
        NINetLoss()(out, _batch())
    with pytest.raises(ConfigError):
        NINetLoss(LossWeights(scales=(1.0, 1.0)))


def test_max_disp_excludes_large_ground_truth():
    batch = _batch(h=8, w=8)
    batch.disparity[..., :, 4:] = 250.0  # right half: beyond max_disp, predicted 10.5 (240 px error)
    out = _output(normals=False, confidence=False)
    loss = NINetLoss()(out, batch)
    assert loss.terms["disparity/s0"] == pytest.approx(0.125)  # only the left half counts
    assert loss.terms["disparity/s3"] == 0.0  # its one 8×8 block touches the far half
    loss = NINetLoss(LossWeights(max_disp=256.0))(out, batch)
    assert loss.terms["disparity/s0"] == pytest.approx((0.125 + (239.5 - 0.5)) / 2)


def test_nothing_valid_gives_zero_loss_and_zero_gradients():
    batch = _batch()
    batch.valid[:] = False
    batch.normal_valid[:] = False
    batch.normal_weight[:] = 0.0
    out = _output(requires_grad=True)
    loss = NINetLoss()(out, batch)
    assert loss.total.item() == 0.0
    loss.total.backward()
    levels = out.disparities + out.normal_pyramid + out.confidence_pyramid
    assert all(torch.equal(t.grad, torch.zeros_like(t)) for t in levels)  # zero, not NaN: no 0/0


def test_ninet_loss_on_a_collated_stereo_batch():
    rng = np.random.default_rng(0)
    h, w = 16, 24
    samples = []
    for _ in range(2):
        image = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
        disparity = rng.uniform(1, 50, (h, w)).astype(np.float32)
        n, ok = normals_from_disparity(torch.from_numpy(disparity).view(1, 1, h, w))
        samples.append(
            StereoSample.from_numpy(
                image, image, disparity, normals=n[0].permute(1, 2, 0).numpy(), normal_valid=ok[0, 0].numpy()
            )
        )
    batch = collate(samples)
    out = _output(b=2, h=h, w=w)
    loss = NINetLoss()(out, batch)
    assert math.isfinite(loss.total.item()) and loss.terms["normal/s0"] > 0


# ----------------------------------------------------------------------------------------- normal pre-training


def test_normal_only_loss():
    out = normal_only_loss(_output(), _batch(), LossWeights())
    assert set(out.terms) == {f"normal/s{s}" for s in range(4)} | {"normal", "total"}
    lam_s = [1.0, 0.8, 0.8, 0.6]
    assert out.total.item() == pytest.approx(sum(lam_s[s] * 50.0 * _LN[s] for s in range(4)), rel=1e-6)
    with pytest.raises(ConfigError, match="normal branch"):
        normal_only_loss(_output(normals=False), _batch())


def test_normal_only_loss_trains_only_the_normals():
    out = _output(requires_grad=True)
    normal_only_loss(out, _batch()).total.backward()
    assert all(d.grad is None for d in out.disparities + out.confidence_pyramid)
    assert all(n.grad.abs().sum() > 0 for n in out.normal_pyramid[:1] + out.normal_pyramid[2:])


def test_the_normal_targets_follow_the_gain_the_output_declares():
    """Sample normals are true derivatives, (−0.5, 0, 1)/‖·‖ here; a network of the authors' kernel (gain 32)
    is trained towards (−16, 0, 1)/‖·‖."""
    batch = _batch()
    batch.normals = (torch.tensor([-0.5, 0.0, 1.0]) / 1.25**0.5).view(1, 3, 1, 1).expand(1, 3, 8, 8).contiguous()
    out = _output(confidence=False)
    authors = (torch.tensor([-16.0, 0.0, 1.0]) / 257**0.5).view(1, 3, 1, 1)
    out.normal_pyramid = [authors.expand_as(n).contiguous() for n in out.normal_pyramid]
    out.normal_gain = 32.0
    assert NINetLoss()(out, batch).terms["normal"] == pytest.approx(0.0, abs=1e-9)
    out.normal_gain = 1.0
    assert NINetLoss()(out, batch).terms["normal"] > 1.0
