import math

import pytest
import torch

from ninet.models.propagation import NEIGHBOURS, Propagation, affinities, normalise_affinities, propagate


def bilinear_zero(img, y, x):
    """img (H, W) at float (y, x), zeros outside: the textbook formula."""
    h, w = img.shape
    y0, x0 = math.floor(y), math.floor(x)
    total = 0.0
    for yy, wy in ((y0, 1 - (y - y0)), (y0 + 1, y - y0)):
        for xx, wx in ((x0, 1 - (x - x0)), (x0 + 1, x - x0)):
            if 0 <= yy < h and 0 <= xx < w:
                total += wy * wx * float(img[yy, xx])
    return total


def naive_propagate(d, c, a, off, eps=1e-6):
    h, w = d.shape
    out = torch.zeros(h, w, dtype=torch.float64)
    for y in range(h):
        for x in range(w):
            dn, cn = [], []
            for i, (py, px) in enumerate(NEIGHBOURS):
                qy, qx = y + py + float(off[i, 0, y, x]), x + px + float(off[i, 1, y, x])
                dn.append(bilinear_zero(d, qy, qx))
                cn.append(bilinear_zero(c, qy, qx))
            ac = [float(a[i, y, x]) * cn[i] for i in range(8)]
            norm = max(eps, sum(abs(v) for v in ac))
            at = [v / norm for v in ac]  # Eq. 5
            out[y, x] = sum(at[i] * dn[i] for i in range(8)) + (1 - sum(at)) * float(d[y, x])  # Eq. 6
    return out


def test_eq6_equals_per_pixel_loop():
    h, w = 5, 6
    d = torch.rand(1, 1, h, w, dtype=torch.float64) * 10
    c = torch.rand(1, 1, h, w, dtype=torch.float64)
    a = torch.randn(1, 8, h, w, dtype=torch.float64)
    off = torch.randn(1, 8, 2, h, w, dtype=torch.float64) * 1.5
    got = propagate(d, c, a, off)
    torch.testing.assert_close(got[0, 0], naive_propagate(d[0, 0], c[0, 0], a[0], off[0]))


def test_normalised_affinities_satisfy_eq5():
    a = torch.randn(2, 8, 4, 5, dtype=torch.float64)
    c = torch.rand(2, 8, 4, 5, dtype=torch.float64)
    got = normalise_affinities(a, c)
    expected = a * c / (a * c).abs().sum(1, keepdim=True)
    torch.testing.assert_close(got, expected)
    torch.testing.assert_close(got.abs().sum(1), torch.ones(2, 4, 5, dtype=torch.float64))
    assert torch.equal(torch.sign(got), torch.sign(a * c))


def test_nlspn_normalisation_only_shrinks_large_sums():
    a = torch.full((1, 8, 1, 1), 0.01, dtype=torch.float64)
    c = torch.ones_like(a)
    torch.testing.assert_close(normalise_affinities(a, c, "nlspn"), a)  # Σ = 0.08 < 1: unchanged
    torch.testing.assert_close(normalise_affinities(a * 100, c, "nlspn").sum(), torch.tensor(1.0, dtype=torch.float64))


def test_zero_affinities_are_the_identity():
    d = torch.rand(1, 1, 5, 6)
    out = propagate(d, torch.rand(1, 1, 5, 6), torch.zeros(1, 8, 5, 6), torch.randn(1, 8, 2, 5, 6))
    assert torch.equal(out, d)


def test_ldp_equals_ndp_with_zero_offsets():
    d = torch.rand(2, 1, 5, 6, dtype=torch.float64)
    c = torch.rand(2, 1, 5, 6, dtype=torch.float64)
    a = torch.randn(2, 8, 5, 6, dtype=torch.float64)
    torch.testing.assert_close(propagate(d, c, a, None), propagate(d, c, a, torch.zeros(2, 8, 2, 5, 6, dtype=torch.float64)))


def test_ldp_module_equals_ndp_module_with_offsets_forced_to_zero():
    ndp = Propagation(guidance_ch=12, width=0.25, learn_offsets=True)
    ldp = Propagation(guidance_ch=12, width=0.25, learn_offsets=False)
    for module in (ndp, ldp):
        torch.nn.init.normal_(module.guidance[-1].weight, std=0.1)
    with torch.no_grad():
        ndp.guidance[-1].weight[:16] = 0  # offsets forced to zero
        ndp.guidance[-1].bias[:16] = 0
        for i in (0, 2):
            ldp.guidance[i].weight.copy_(ndp.guidance[i].weight)
            ldp.guidance[i].bias.copy_(ndp.guidance[i].bias)
        ldp.guidance[-1].weight.copy_(ndp.guidance[-1].weight[16:])
        ldp.guidance[-1].bias.copy_(ndp.guidance[-1].bias[16:])
    d, c, g = torch.rand(1, 1, 8, 8) * 20, torch.rand(1, 1, 8, 8), torch.randn(1, 12, 8, 8)
    torch.testing.assert_close(ldp(d, c, g), ndp(d, c, g))
    assert not torch.allclose(ldp(d, c, g), d)


@pytest.mark.parametrize("learn_offsets", [True, False])
def test_fresh_propagation_is_identity(learn_offsets):
    module = Propagation(guidance_ch=12, width=0.25, learn_offsets=learn_offsets)
    d = torch.rand(1, 1, 8, 8) * 50
    assert torch.equal(module(d, torch.rand(1, 1, 8, 8), torch.randn(1, 12, 8, 8)), d)


def test_constant_disparity_stays_constant_inside():
    # Σ ã d + (1 − Σ ã) d = d wherever all neighbours are inside the image
    d = torch.full((1, 1, 6, 7), 3.0, dtype=torch.float64)
    out = propagate(d, torch.ones_like(d), torch.randn(1, 8, 6, 7, dtype=torch.float64))
    torch.testing.assert_close(out[..., 1:-1, 1:-1], d[..., 1:-1, 1:-1])


def test_fusion_mixes_with_the_input():
    module = Propagation(guidance_ch=9, width=0.25, learn_offsets=True, fusion=0.3)
    full = Propagation(guidance_ch=9, width=0.25, learn_offsets=True, fusion=1.0)
    full.load_state_dict(module.state_dict())
    for m in (module, full):
        torch.nn.init.normal_(m.guidance[-1].weight, std=0.1)
    full.load_state_dict(module.state_dict())
    d, c, g = torch.rand(1, 1, 8, 8) * 9, torch.rand(1, 1, 8, 8), torch.randn(1, 9, 8, 8)
    torch.testing.assert_close(module(d, c, g), 0.7 * d + 0.3 * full(d, c, g))


@pytest.mark.parametrize("normalisation", ["paper", "nlspn"])
def test_propagate_is_eq6_on_the_normalised_affinities(normalisation):
    """propagate = a per-pixel Eq. 6 loop over normalise_affinities' ã (Eq. 5) at the sampled neighbours."""
    h, w = 4, 5
    d = torch.rand(2, 1, h, w, dtype=torch.float64) * 10
    c = torch.rand(2, 1, h, w, dtype=torch.float64)
    a = torch.randn(2, 8, h, w, dtype=torch.float64) * 3  # Σ|a c| > 1 at most pixels: the floor matters for neither
    off = torch.randn(2, 8, 2, h, w, dtype=torch.float64)
    got = propagate(d, c, a, off, normalisation)
    expected = torch.zeros_like(d)
    for b in range(2):
        dn = torch.zeros(8, h, w, dtype=torch.float64)
        cn = torch.zeros(8, h, w, dtype=torch.float64)
        for i, (py, px) in enumerate(NEIGHBOURS):
            for y in range(h):
                for x in range(w):
                    qy, qx = y + py + float(off[b, i, 0, y, x]), x + px + float(off[b, i, 1, y, x])
                    dn[i, y, x] = bilinear_zero(d[b, 0], qy, qx)
                    cn[i, y, x] = bilinear_zero(c[b, 0], qy, qx)
        at = normalise_affinities(a[b : b + 1], cn[None], normalisation)[0]
        for y in range(h):
            for x in range(w):
                mixed = sum(float(at[i, y, x]) * float(dn[i, y, x]) for i in range(8))
                expected[b, 0, y, x] = mixed + (1 - float(at[:, y, x].sum())) * float(d[b, 0, y, x])  # Eq. 6
    torch.testing.assert_close(got, expected)


def test_unknown_normalisation_is_a_config_error():
    from ninet.errors import ConfigError

    with pytest.raises(ConfigError, match="nlspn"):
        normalise_affinities(torch.ones(1, 8, 2, 2), torch.ones(1, 8, 2, 2), "softmax")


# ------------------------------------------------------------------ Eq. 5's floor and NLSPN's scale (issue 16)

#: a 3×3 disparity; at the centre (5) only the right neighbour (6) has an affinity, a = 0.1
_D = torch.tensor([[1.0, 2.0, 3.0], [4.0, 5.0, 6.0], [7.0, 8.0, 9.0]], dtype=torch.float64).view(1, 1, 3, 3)
_RIGHT = NEIGHBOURS.index((0, 1))


def _one_affinity(value: float = 0.1) -> torch.Tensor:
    a = torch.zeros(1, 8, 3, 3, dtype=torch.float64)
    a[0, _RIGHT, 1, 1] = value
    return a


@pytest.mark.parametrize("c", [0.9, 0.01])
def test_the_floor_lets_confidence_gate_and_the_paper_normalisation_does_not(c):
    confidence = torch.full_like(_D, c)
    # floor 1: Σ|a c| = 0.1 c < 1, so ã = 0.1 c and d̃ = 5 + 0.1 c (6 − 5): 5.09 for c = 0.9, 5.001 for c = 0.01
    floor = propagate(_D, confidence, _one_affinity(), None, "nlspn")[0, 0, 1, 1].item()
    assert floor == pytest.approx(5 + 0.1 * c, abs=1e-12)
    # paper: ã = 0.1 c / max(ε, 0.1 c) = 1 whatever c, so d̃ = 6 for both
    paper = propagate(_D, confidence, _one_affinity(), None, "paper")[0, 0, 1, 1].item()
    assert paper == pytest.approx(6.0, abs=1e-12)


def test_nlspn_affinities_divide_tanh_by_gamma_times_the_neighbours():
    logits = torch.tensor([0.0, 0.5, -2.0, 3.0, 0.1, -0.1, 1.0, 10.0]).view(1, 8, 1, 1)
    gamma = torch.tensor(0.5)
    torch.testing.assert_close(affinities(logits, gamma, per_neighbour=True), torch.tanh(logits) / 4.0)  # γ·K = 0.5·8
    torch.testing.assert_close(affinities(logits, gamma), torch.tanh(logits) / 0.5)
    module = Propagation(guidance_ch=9, width=0.25, learn_offsets=False, normalisation="nlspn", per_neighbour=True)
    with torch.no_grad():
        module.guidance[-1].bias[_RIGHT] = math.atanh(0.4)  # a = 0.4 / (0.5 · 8) = 0.1 everywhere for that neighbour
    d = torch.rand(1, 1, 3, 3) * 10
    out = module(d, torch.ones_like(d), torch.zeros(1, 9, 3, 3))
    assert out[0, 0, 1, 1].item() == pytest.approx(d[0, 0, 1, 1].item() + 0.1 * (d[0, 0, 1, 2] - d[0, 0, 1, 1]).item(), rel=1e-5)


def test_the_step0_gradient_is_bounded_with_the_floor():
    """At the zero-initialised start (â = 0, a = 0), ∂d̃_p/∂â_i = c_i (d_i − d_p) / (γ·K) with the floor of 1,
    against c_i (d_i − d_p) / (γ·ε) with the paper's: 1/ε larger."""
    gamma, k, eps = torch.tensor(0.5, dtype=torch.float64), 8, 1e-6
    c = torch.rand(1, 1, 3, 3, dtype=torch.float64)
    # by hand at the centre: the neighbours' c_i (d_i − 5)
    hand = torch.tensor(
        [float(c[0, 0, 1 + dy, 1 + dx]) * (float(_D[0, 0, 1 + dy, 1 + dx]) - 5.0) for dy, dx in NEIGHBOURS], dtype=torch.float64
    )
    for normalisation, per_neighbour, scale in (("nlspn", True, 1 / (0.5 * k)), ("paper", False, 1 / (0.5 * eps))):
        logits = torch.zeros(1, 8, 3, 3, dtype=torch.float64, requires_grad=True)
        out = propagate(_D, c, affinities(logits, gamma, per_neighbour), None, normalisation, eps)
        out[0, 0, 1, 1].backward()
        torch.testing.assert_close(logits.grad[0, :, 1, 1], hand * scale)
    # the floor's bound: |∂d̃/∂â| ≤ max |d_i − d| / (γ·K) = 4 / 4 = 1 (the paper's reaches ≈ 4/(γ·ε) = 8e6)
    logits = torch.zeros(1, 8, 3, 3, dtype=torch.float64, requires_grad=True)
    propagate(_D, c, affinities(logits, gamma, True), None, "nlspn").sum().backward()
    assert logits.grad.abs().max() <= 4 / (0.5 * k)
