import torch

from ninet.models.attention import ErrorAttention


def test_eq7_gates_by_sigmoid_of_query():
    module = ErrorAttention(query_ch=4, out_ch=6, hidden=5)
    for layer in module.net:
        if isinstance(layer, torch.nn.Conv2d):
            torch.nn.init.zeros_(layer.weight)
            torch.nn.init.zeros_(layer.bias)
    with torch.no_grad():
        module.net[-1].bias.copy_(torch.tensor([0.0, 1.0, -1.0, 2.0, 0.0, 10.0]))
    x = torch.randn(1, 6, 3, 3)
    expected = x * torch.sigmoid(module.net[-1].bias).view(1, 6, 1, 1)  # σ(0)=½, σ(1)=0.731…
    torch.testing.assert_close(module(torch.randn(1, 4, 3, 3), x), expected)
    torch.testing.assert_close(module(torch.randn(1, 4, 3, 3), x)[:, 0], x[:, 0] / 2)
