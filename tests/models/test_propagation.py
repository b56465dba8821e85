import math

import pytest
import torch

from ninet.models.propagation import NEIGHBOURS, Propagation, normalise_affinities, propagate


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
