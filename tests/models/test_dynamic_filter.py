import pytest
import torch

from ninet.models.dynamic_filter import DynamicLocalFilter, dynamic_filter


def one_hot(index, k, h, w):
    a = torch.zeros(1, k * k, h, w)
    a[:, index] = 1
    return a


def test_one_hot_centre_is_identity():
    x = torch.randn(2, 4, 5, 7)
    assert torch.equal(dynamic_filter(x, one_hot(4, 3, 5, 7).expand(2, -1, -1, -1), 3), x)


def test_one_hot_left_neighbour_shifts_by_one_pixel():
    x = torch.randn(1, 3, 5, 7)
    out = dynamic_filter(x, one_hot(3, 3, 5, 7), 3)  # tap (a, b) = (0, −1)
    assert torch.equal(out[..., 1:], x[..., :-1])
    assert torch.all(out[..., 0] == 0)


@pytest.mark.parametrize("export", [False, True])
@pytest.mark.parametrize("k, h, w", [(5, 4, 6), (3, 5, 7), (5, 2, 3)])
def test_eq8_equals_explicit_sum(k, h, w, export):
    x = torch.randn(1, 2, h, w, dtype=torch.float64)
    a = torch.softmax(torch.randn(1, k * k, h, w, dtype=torch.float64), 1)
    out = dynamic_filter(x, a, k, export=export)
    r = k // 2
    for i in range(h):
        for j in range(w):
            total = torch.zeros(2, dtype=torch.float64)
            for ia in range(k):
                for ib in range(k):
                    y, xx = i + ia - r, j + ib - r
                    if 0 <= y < h and 0 <= xx < w:
                        total += x[0, :, y, xx] * a[0, ia * k + ib, i, j]
            torch.testing.assert_close(out[0, :, i, j], total)


def test_fresh_filter_is_centre_heavy():
    module = DynamicLocalFilter(query_ch=13, hidden=8, kernel=3)
    q, x = torch.randn(1, 13, 6, 6), torch.ones(1, 4, 6, 6)
    out = module(q, x)
    centre = torch.softmax(module.logits.bias, 0)[4]
    assert centre > 0.8
    torch.testing.assert_close(out[..., 1:-1, 1:-1], x[..., 1:-1, 1:-1])  # kernels sum to 1


def test_channels_last_input_gives_the_same_values_and_layout():
    x = torch.randn(1, 6, 9, 11)
    a = torch.softmax(torch.randn(1, 9, 9, 11), 1)
    out = dynamic_filter(x.contiguous(memory_format=torch.channels_last), a.contiguous(memory_format=torch.channels_last), 3)
    assert out.is_contiguous(memory_format=torch.channels_last)
    torch.testing.assert_close(out, dynamic_filter(x, a, 3))


def test_in_place_accumulation_keeps_gradients_exact():
    x = torch.randn(1, 2, 4, 5, dtype=torch.float64, requires_grad=True)
    a = torch.rand(1, 9, 4, 5, dtype=torch.float64, requires_grad=True)
    assert torch.autograd.gradcheck(lambda x, a: dynamic_filter(x, a, 3), (x, a))
