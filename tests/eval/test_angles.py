"""Normal errors: angles, their mean and their histogram median, over images (:mod:`ninet.eval.angles`)."""

import math

import numpy as np
import pytest
import torch

from ninet.errors import ShapeError
from ninet.eval.accumulate import RegionAccumulator
from ninet.eval.angles import ANGLE_BIN_DEG, histogram_median, normal_angles
from ninet.eval.sums import finalize, image_sums

T, F = True, False


def b(rows):
    return torch.tensor(rows, dtype=torch.bool)


def tilted(degrees: list[float]) -> torch.Tensor:
    """(3, 1, N) unit normals tilted by each angle from +z, in the x–z plane."""
    a = torch.tensor(degrees, dtype=torch.float64).deg2rad()
    return torch.stack((a.sin(), torch.zeros_like(a), a.cos())).view(3, 1, -1).float()


def up(n: int) -> torch.Tensor:
    return torch.tensor([0.0, 0.0, 1.0]).view(3, 1, 1).expand(3, 1, n).contiguous()


def test_normal_angles_mean_and_median_written_out():
    # angles 0, 30, 60, 90, 45 and a pixel without normal ground truth (180° away, never counted)
    pred = torch.cat((tilted([0, 30, 60, 90, 45]), -up(1)), dim=2)
    assert normal_angles(pred, up(6))[0].tolist() == pytest.approx([0, 30, 60, 90, 45, 180], abs=1e-4)
    d = torch.zeros(1, 6)
    valid, normal_valid = torch.ones(1, 6, dtype=torch.bool), b([[T, T, T, T, T, F]])
    m = finalize(image_sums(d, d, {"all": valid}, pred, up(6), normal_valid)["all"])
    assert m["normal_pixels"] == 5
    assert m["normal_mean"] == pytest.approx(45.0, abs=1e-4)  # (0 + 30 + 60 + 90 + 45) / 5
    assert m["normal_median"] == pytest.approx(45.0, abs=ANGLE_BIN_DEG / 2 + 1e-4)  # the histogram bin's centre


def test_normal_median_of_an_even_count_averages_the_middle_two():
    pred = tilted([10, 20, 30, 40])
    m = finalize(
        image_sums(torch.zeros(1, 4), torch.zeros(1, 4), {"all": torch.ones(1, 4, dtype=torch.bool)}, pred, up(4))[
            "all"
        ]
    )
    assert m["normal_median"] == pytest.approx(25.0, abs=ANGLE_BIN_DEG / 2 + 1e-4)
    assert histogram_median(np.zeros(10, np.int64)) is None


def test_normal_median_accumulates_over_images():
    rng = np.random.default_rng(0)
    acc, everything = RegionAccumulator(), []
    for n in (7, 12, 30):
        angles = rng.uniform(0, 80, n)
        everything += angles.tolist()
        z = torch.zeros(1, n)
        acc.add(image_sums(z, z, {"all": torch.ones(1, n, dtype=torch.bool)}, tilted(angles.tolist()), up(n)))
    m = acc.compute()["all"]
    assert m["normal_median"] == pytest.approx(float(np.median(everything)), abs=ANGLE_BIN_DEG / 2 + 1e-4)
    assert m["normal_mean"] == pytest.approx(float(np.mean(everything)), abs=1e-4)
    assert m["normal_pixels"] == 49


def test_normals_of_another_kernel_gain_are_compared_as_true_derivatives():
    # ∂d/∂x = 0.5: true-derivative normal (−0.5, 0, 1)/‖·‖; the authors' kernel (gain 32) gives (−16, 0, 1)/‖·‖
    truth = torch.tensor([-0.5, 0.0, 1.0]).view(3, 1, 1) / 1.25**0.5
    authors = torch.tensor([-16.0, 0.0, 1.0]).view(3, 1, 1) / 257**0.5
    assert normal_angles(authors, truth, pred_gain=32.0).item() == pytest.approx(0.0, abs=1e-5)
    assert normal_angles(truth, authors, target_gain=32.0).item() == pytest.approx(0.0, abs=1e-5)
    # read as gain 1 it is wrong by atan(16) − atan(0.5) = 59.84°
    assert normal_angles(authors, truth).item() == pytest.approx(np.degrees(np.arctan(16) - np.arctan(0.5)), abs=1e-4)


def test_normal_spread_by_hand():
    from ninet.eval.angles import normal_spread

    # three normals tilted 0°, +10° and -10° about y from the z axis: the mean is z, the median angle 10°
    t = math.radians(10.0)
    n = torch.tensor([[0.0, math.sin(t), -math.sin(t)], [0.0, 0.0, 0.0], [1.0, math.cos(t), math.cos(t)]], dtype=torch.float64).view(3, 1, 3)
    assert normal_spread(n, gain=1) == pytest.approx(10.0, abs=1e-9)
    # at gain 32 the tilted ones are (±32 sin t, 0, cos t): atan(32 tan 10°) = 79.97°
    assert normal_spread(n) == pytest.approx(math.degrees(math.atan(32 * math.tan(t))), abs=1e-9)
    # the valid mask leaves the tilted ones out; no valid pixel gives None
    assert normal_spread(n, torch.tensor([[True, False, False]])) == pytest.approx(0.0, abs=1e-5)
    assert normal_spread(n, torch.zeros(1, 3, dtype=torch.bool)) is None
    with pytest.raises(ShapeError):
        normal_spread(torch.ones(2, 4, 4))
