import pytest
import torch

from ninet.errors import ShapeError
from ninet.shapes import check_shapes


def test_binds_and_ties_dimensions():
    dims = check_shapes(a=(torch.zeros(2, 3, 4, 5), "B 3 H W"), b=(torch.zeros(2, 1, 4, 5), "B 1 H W"))
    assert dims == {"B": 2, "H": 4, "W": 5}


@pytest.mark.parametrize(
    "b, message",
    [(torch.zeros(2, 1, 4, 6), "W=5"), (torch.zeros(2, 2, 4, 5), "b: expected shape"), (torch.zeros(2, 4, 5), "b: expected shape")],
)
def test_mismatch_names_argument(b, message):
    with pytest.raises(ShapeError, match=message):
        check_shapes(a=(torch.zeros(2, 3, 4, 5), "B 3 H W"), b=(b, "B 1 H W"))


def test_model_rejects_mismatched_pair():
    import ninet

    model = ninet.create_model("baseline", max_disp=64)
    with pytest.raises(ShapeError, match="right"):
        model(torch.rand(1, 3, 64, 64), torch.rand(1, 3, 64, 72))
    with pytest.raises(ShapeError, match="left"):
        model(torch.rand(1, 1, 64, 64), torch.rand(1, 1, 64, 64))
