import torch

from ninet.models.attention import ErrorAttention


def test_eq7_gates_by_sigmoid_of_query():
    module = ErrorAttention(query_ch=4, out_ch=6, hidden=5, spatial=False)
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


def test_the_default_is_one_spatial_map_broadcast_over_the_channels():
    module = ErrorAttention(query_ch=4, out_ch=6, hidden=5)
    assert module.net[-1].out_channels == 1
    torch.nn.init.zeros_(module.net[-1].weight)
    with torch.no_grad():
        module.net[-1].bias.fill_(1.0)
    x = torch.randn(2, 6, 3, 3)
    torch.testing.assert_close(module(torch.randn(2, 4, 3, 3), x), x * torch.sigmoid(torch.tensor(1.0)))  # σ(1) = 0.731…
    # a map that varies over the pixels scales every channel of a pixel by the same factor
    torch.nn.init.normal_(module.net[-1].weight)
    out = module(torch.randn(2, 4, 3, 3), torch.ones(2, 6, 3, 3))
    assert torch.equal(out, out[:, :1].expand_as(out)) and out.std() > 0


def test_per_channel_maps_are_an_option():
    assert ErrorAttention(query_ch=4, out_ch=6, hidden=5, spatial=False).net[-1].out_channels == 6
