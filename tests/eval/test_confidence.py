import itertools
import math

import numpy as np
import pytest
import torch

from ninet.errors import ShapeError
from ninet.eval.confidence import ConfidenceAccumulator, sparsification, threshold_sums


def naive_curve(confidence, bad, fractions):
    """Bad-τ % of the kept pixels, averaged over every order of tied confidences (brute force)."""
    n = len(confidence)
    orders = [p for p in itertools.permutations(range(n)) if all(confidence[p[i]] >= confidence[p[i + 1]] for i in range(n - 1))]
    out = []
    for f in fractions:
        k = f * n
        whole, part = int(math.floor(k)), k - math.floor(k)
        values = []
        for order in orders:  # k kept pixels: the first floor(k), and a share of the next one
            kept = sum(bad[i] for i in order[:whole]) + (part * bad[order[whole]] if part else 0.0)
            values.append(100.0 * kept / k)
        out.append(np.mean(values))
    return np.array(out)


@pytest.mark.parametrize("seed", range(6))
def test_sparsification_matches_brute_force_with_ties(seed):
    rng = np.random.default_rng(seed)
    n = 6
    confidence = rng.choice([0.1, 0.5, 0.9], size=n)  # many ties
    error = rng.choice([0.5, 1.0, 3.0, 7.0], size=n)
    curves = sparsification(torch.tensor(confidence), torch.tensor(error), tau=2.0, steps=4)
    bad = (error > 2.0).astype(float)
    np.testing.assert_allclose(curves["fractions"], [0.25, 0.5, 0.75, 1.0])
    np.testing.assert_allclose(curves["curve"], naive_curve(confidence, bad, curves["fractions"]), atol=1e-9)
    np.testing.assert_allclose(curves["oracle"], naive_curve(-error, bad, curves["fractions"]), atol=1e-9)


def test_sparsification_by_hand():
    # four pixels, confidence ranks them perfectly backwards: the two bad ones are the most confident
    conf = torch.tensor([0.9, 0.8, 0.2, 0.1])
    err = torch.tensor([5.0, 4.0, 0.0, 1.0])
    c = sparsification(conf, err, tau=2.0, steps=4)
    np.testing.assert_allclose(c["curve"], [100.0, 100.0, 200 / 3, 50.0])
    np.testing.assert_allclose(c["oracle"], [0.0, 0.0, 100 / 3, 50.0])
    # one tie group over everything: a flat curve at the overall rate
    flat = sparsification(torch.ones(4), err, tau=2.0, steps=4)
    np.testing.assert_allclose(flat["curve"], [50.0] * 4)


def test_threshold_split_and_accumulated_summary():
    acc = ConfidenceAccumulator(tau=2.0)
    # image 1: 3 confident pixels (1 bad), 1 unconfident (bad); image 2: 2 unconfident (1 bad); 1 not evaluated
    a = acc.add(torch.tensor([[0.9, 0.8, 0.7, 0.1]]), torch.tensor([[0.0, 0.0, 5.0, 9.0]]), torch.zeros(1, 4), torch.ones(1, 4, dtype=torch.bool))
    assert a["high_bad"] == pytest.approx(100 / 3) and a["low_bad"] == 100.0 and a["high_share"] == 75.0
    acc.add(torch.tensor([[0.2, 0.3, 0.9]]), torch.tensor([[3.0, 1.0, 99.0]]), torch.zeros(1, 3), torch.tensor([[True, True, False]]))
    s = acc.compute()
    assert s["images"] == 2 and s["high_share"] == pytest.approx(50.0)  # 3 of 6 evaluated pixels
    assert s["high_bad"] == pytest.approx(100 / 3) and s["low_bad"] == pytest.approx(200 / 3)
    assert s["ratio"] == pytest.approx(0.5)
    assert s["bad"] == pytest.approx((50.0 + 50.0) / 2)  # mean per-image bad-2
    assert s["oracle_auc"] <= s["auc"]
    assert threshold_sums(torch.tensor([0.5]), torch.tensor([3.0])) == {"high_pixels": 0.0, "high_bad": 0.0, "low_pixels": 1.0, "low_bad": 1.0}


def test_empty_and_mismatched_inputs():
    assert ConfidenceAccumulator().compute() is None
    with pytest.raises(ShapeError):
        sparsification(torch.ones(3), torch.ones(2))
    with pytest.raises(ShapeError):
        ConfidenceAccumulator().add(torch.ones(1, 2), torch.ones(1, 3), torch.ones(1, 3), torch.ones(1, 3, dtype=torch.bool))
