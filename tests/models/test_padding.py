import torch

from ninet.models.padding import InputPadder


def test_pad_to_multiple_and_crop_back():
    x = torch.randn(1, 3, 65, 127)
    padder = InputPadder(65, 127, 64)
    (padded,) = padder.pad(x)
    assert padded.shape[-2:] == (128, 128)
    assert torch.equal(padded[..., :65, :127], x)  # original pixels untouched, at the same place
    assert torch.equal(padded[..., 100, 127], x[..., 64, 126])  # replicated edge
    assert torch.equal(padder.unpad(padded), x)
    assert padder.unpad(torch.zeros(1, 1, 16, 16), scale=3).shape[-2:] == (9, 16)


def test_model_never_resizes():
    import ninet

    model = ninet.create_model("baseline", max_disp=64).eval()
    left = torch.rand(1, 3, 70, 90)
    with torch.no_grad():
        a = model(left, left).disparity
        # the same pixels, padded by the caller to the network's multiple, give the same answer in the overlap
        b = model(torch.nn.functional.pad(left, (0, 38, 0, 58), mode="replicate"), torch.nn.functional.pad(left, (0, 38, 0, 58), mode="replicate")).disparity
    assert a.shape == (1, 1, 70, 90)
    torch.testing.assert_close(a, b[..., :70, :90])
