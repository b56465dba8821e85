import pytest
import torch

from ninet.models.squeezed_volume import SqueezedVolume


@pytest.mark.parametrize("export", [False, True])
def test_volume_concatenates_left_and_right_at_x_minus_d(export):
    """The 3-D volume built pixel by pixel, then the module's own Conv3d stack."""
    torch.manual_seed(0)
    module = SqueezedVolume(16, 4, 0.25).eval()
    module.export = export
    left, right = torch.randn(2, 16, 5, 9), torch.randn(2, 16, 5, 9)
    with torch.no_grad():
        fl, fr = module.squeeze(left), module.squeeze(right)
        c = fl.shape[1]
        volume = torch.zeros(2, 2 * c, 4, 5, 9)
        for d in range(4):
            for x in range(9):
                volume[:, :c, d, :, x] = fl[..., x]
                if x >= d:
                    volume[:, c:, d, :, x] = fr[..., x - d]
        torch.testing.assert_close(module(left, right), module.aggregate(volume)[:, 0], rtol=1e-5, atol=1e-6)
