"""A tiny model overfits one synthetic pair: the loss, the schedule and the data agree with each other."""

import pytest
import torch

from ninet.eval import summarize
from ninet.registry import get_config
from ninet.train import TrainConfig, Trainer


def pair_epe(trainer: Trainer) -> float:
    sample = trainer.train_set[0]
    model = trainer.model.eval()
    with torch.inference_mode():
        disparity = model(sample.left[None], sample.right[None]).disparity
    return summarize(disparity, sample.disparity[None], sample.valid[None])["epe"]


@pytest.mark.slow
def test_tiny_model_overfits_one_pair(tmp_path):
    config = TrainConfig(model=get_config("baseline", width=0.125, max_disp=64), data="synth:1@64x128", crop=(64, 128),
                         batch_size=1, steps=150, lr=2e-3, milestones=(), lr_factors=(), precision="fp32", device="cpu",
                         val_count=1, checkpoint_every=10**6, out=str(tmp_path), name="overfit")  # fmt: skip
    trainer = Trainer(config)
    before = pair_epe(trainer)
    assert trainer.fit().status == "completed"
    after = pair_epe(trainer)
    print(f"EPE before {before:.2f} px, after {after:.2f} px")
    assert after < before / 5, (before, after)
