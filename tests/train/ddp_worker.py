"""One rank of a torchrun job for tests/train/test_distributed.py (gloo on CPU).

    python -m torch.distributed.run --nproc_per_node 2 tests/train/ddp_worker.py OUT CONFIG_JSON

Trains ``TrainConfig.from_dict(json.loads(CONFIG_JSON))`` with the real :class:`~ninet.train.Trainer`
(which joins the process group from torchrun's environment), then writes, outside the run folder:

* ``OUT/rank{R}.safetensors``: this rank's final ``model.state_dict()``;
With ``NINET_TEST_POISON=R:S`` rank R's loss is made infinite at its S-th step (one rank only).

* ``OUT/rank{R}.json``: how the run ended, the run folder this rank used, the
  ``(epoch, index)`` items this rank's data loader fetched, in order, and what the cross-rank
  helpers of :mod:`ninet.train.distributed` answered.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path

import torch
from safetensors.torch import save_file

import ninet.train.trainer as trainer_module
from ninet.train import TrainConfig
from ninet.train import distributed as dist_utils
from ninet.train.sampler import EpochIndexed

FETCHED: list[list[int]] = []


class RecordingEpochIndexed(EpochIndexed):
    """EpochIndexed that remembers which items were fetched (workers=0: same process)."""

    def __getitem__(self, item):
        FETCHED.append([int(item[0]), int(item[1])])
        return super().__getitem__(item)


def main() -> int:
    out, config = Path(sys.argv[1]), TrainConfig.from_dict(json.loads(sys.argv[2]))
    rank = int(os.environ["RANK"])
    torch.set_num_threads(1)
    trainer_module.EpochIndexed = RecordingEpochIndexed
    poison = os.environ.get("NINET_TEST_POISON")  # "RANK:STEP": that rank's loss is inf at that step only
    if poison and int(poison.split(":")[0]) == rank:
        real, calls, at = trainer_module.NINetLoss.forward, [0], int(poison.split(":")[1])

        def forward(self, output, batch):
            terms = real(self, output, batch)
            calls[0] += 1
            if calls[0] == at:
                terms.total = terms.total * float("inf")
            return terms

        trainer_module.NINetLoss.forward = forward
    trainer = trainer_module.Trainer(config)
    try:
        result = trainer.fit()
        state = {k: v.detach().cpu().contiguous() for k, v in trainer.model.state_dict().items()}
        save_file(state, str(out / f"rank{rank}.safetensors"))
        report = {"rank": rank, "world": trainer.dist.world, "status": result.status, "step": result.step,
                  "skipped": result.skipped_steps,
                  "run_dir": str(trainer.run.path), "writer": trainer.run.writer, "fetched": FETCHED}  # fmt: skip
        # the cross-rank helpers of ninet.train.distributed, with a different answer on each rank
        d, device = trainer.dist, trainer.device
        report["helpers"] = {"all_true": dist_utils.all_true(rank == 1, d, device),
                             "any_true": dist_utils.any_true(rank == 1, d, device),
                             "mean": float(dist_utils.mean_across(torch.tensor(float(rank)), d)),
                             "broadcast": dist_utils.broadcast_object({"from": rank}, d)}  # fmt: skip
        (out / f"rank{rank}.json").write_text(json.dumps(report))
    finally:
        trainer.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
