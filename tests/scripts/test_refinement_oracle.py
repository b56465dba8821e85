"""scripts/refinement_oracle.py: an untrained refinement (zero-initialised residuals and affinities) passes a
forced ground truth through unchanged, so its rows are known by hand."""

import pytest
import torch

import ninet
from ninet.data.spec import open_dataset
from tests.scripts import load_script


@pytest.fixture(scope="module")
def refinement_oracle():
    return load_script("refinement_oracle")


def test_a_fresh_refinement_keeps_a_forced_ground_truth_and_the_table_shows_every_row(refinement_oracle):
    torch.manual_seed(0)
    model = ninet.create_model("arl-ndp", width=0.125, max_disp=64).eval()
    dataset = open_dataset("synth:2@64x128@val")
    rows = refinement_oracle.oracle(model, dataset)
    # forced at full resolution: d_0 is the ground truth itself (R_0 = 0, ã = 0 at initialisation)
    assert rows[0, 0] == pytest.approx((0.0, 0.0), abs=1e-4)
    assert rows[None, 0][0] > 20  # untrained, the model as it runs is far off
    # forced at 1/2: d_1 is the 2×2 block means, d_0 their bilinear upsampling, near the truth but not on it
    assert rows[1, 0][1] < 0.5 * rows[None, 0][1] and rows[1, 1] == pytest.approx(rows[1, 0], rel=0.05)
    text = refinement_oracle.table({"synth": rows}, {"synth": 2})
    assert text.count("| synth (2 pairs) |") == 4 and "scale 1 (1/2)" in text
