"""The confidence no longer collapses to 0 (issue 16): a few dozen steps of a tiny NINet on synthetic scenes.

Before the fix (the literal Eq. 5, the loss on the final disparity, HITNet's plain mean) the same run
ended with every confidence below 0.01 at every scale: with most errors above C2 the loss drives c to
0 everywhere and the sigmoid saturates there.
"""

import pytest
import torch

from ninet.data.sample import collate
from ninet.data.synth.dataset import SyntheticDataset
from ninet.registry import create_model
from ninet.train.losses import LossWeights, NINetLoss

pytestmark = pytest.mark.slow


def test_confidence_keeps_a_spread_after_30_steps():
    """30 steps (the log form, class-balanced: the defaults)."""
    torch.manual_seed(0)
    data = SyntheticDataset(count=120, height=96, width=192, max_disp=48)
    model = create_model("arl-ndp", width=0.125, max_disp=48).train()
    optimiser = torch.optim.Adam(model.parameters(), lr=1e-3)
    loss_fn = NINetLoss(LossWeights(max_disp=48.0))
    for step in range(30):
        batch = collate([data[4 * step + j] for j in range(4)])
        loss = loss_fn(model(batch.left, batch.right), batch).total
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    val = collate([SyntheticDataset(count=4, height=96, width=192, max_disp=48, validation=True)[j] for j in range(4)])
    with torch.no_grad():
        confidences = model.eval()(val.left, val.right).confidence_pyramid
    # neither end (the collapse sat at c < 0.01 everywhere), and the map varies with the input
    stats = [(round(float(c.mean()), 4), round(float(c.std()), 4)) for c in confidences]
    assert all(0.05 < mean < 0.95 and std > 0.01 for mean, std in stats), stats


@pytest.mark.parametrize("log", [False, True])
def test_a_saturated_head_comes_back_only_under_the_log_form(log):
    """The bundled v5 heads sat at c ≈ 1e-21 (z ≈ −48): with HITNet's linear loss the gradient through the
    sigmoid is c(1 − c) ≈ 1e-21 and nothing moves; the log form pulls with 1 − c."""
    torch.manual_seed(0)
    data = SyntheticDataset(count=8, height=64, width=128, max_disp=32)
    model = create_model("arl-ndp", width=0.125, max_disp=32).train()
    heads = [model.confidence[f"s{s}"].net.head for s in range(4)]
    with torch.no_grad():
        for head in heads:
            head.weight.zero_()
            head.bias.fill_(-48.0)
    optimiser = torch.optim.SGD([p for h in heads for p in h.parameters()], lr=1.0)
    loss_fn = NINetLoss(LossWeights(max_disp=32.0, disparity=0.0, normal=0.0, confidence_log=log))
    batch = collate([data[j] for j in range(2)])
    for _ in range(10):
        loss = loss_fn(model(batch.left, batch.right), batch).total
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    moved = [float(h.bias.detach()) + 48.0 for h in heads]
    if log:  # each step adds about ½ · share of right pixels to z, at every scale that has right pixels
        assert max(moved) > 1.0, moved
    else:
        assert max(abs(m) for m in moved) < 1e-6, moved
