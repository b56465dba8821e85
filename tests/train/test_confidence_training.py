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
    for s, c in enumerate(confidences):
        assert c.std() > 0.05 and c.mean() > 0.05, f"scale {s}: mean {c.mean():.4f}, std {c.std():.4f}"
