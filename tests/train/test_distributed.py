"""Two-process data parallel training (torchrun, gloo on CPU) equals one process with the global batch.

``torch.distributed.run`` starts tests/train/ddp_worker.py twice (batch 1 per process); the test
process then trains the same config with batch 2 in one process. BatchNorm is frozen
(``freeze_bn``): batch statistics are per process otherwise (SyncBatchNorm needs CUDA); for the same
reason the confidence term is the plain mean, not the class-balanced one (its class counts are per process).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

import ninet.train.trainer as trainer_module
from ninet.train import TrainConfig, Trainer
from ninet.train.run_dir import METRICS
from ninet.train.sampler import EpochIndexed, ResumableSampler
from tests.train.test_trainer import tiny

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
WORKER = Path("tests") / "train" / "ddp_worker.py"
WORLD, STEPS = 2, 3


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _rows(run: Path) -> list[dict]:
    return [json.loads(line) for line in (run / METRICS).read_text().splitlines() if line.strip()]


def _train_loss(run: Path) -> dict[int, float]:
    return {r["step"]: r["loss"] for r in _rows(run) if "loss" in r}


@dataclass
class Runs:
    out: Path  # the torchrun job's --out: run/ plus the workers' rank files
    ranks: list[dict]  # rank{R}.json
    weights: list[dict[str, torch.Tensor]]  # rank{R}.safetensors
    single_run: Path
    single_weights: dict[str, torch.Tensor]
    single_fetched: list[tuple[int, int]]


def _run_torchrun(out: Path, config: TrainConfig, **extra_env: str) -> None:
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")
    }
    env["OMP_NUM_THREADS"] = "1"
    env.update(extra_env)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    command = [sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc_per_node", str(WORLD),
               "--master_addr", "127.0.0.1", "--master_port", str(_free_port()), str(WORKER), str(out),
               json.dumps(config.to_dict())]  # fmt: skip
    with open(out.parent / "torchrun.log", "w") as log:
        try:
            code = subprocess.run(
                command, cwd=ROOT, env=env, stdout=log, stderr=subprocess.STDOUT, timeout=300, check=False
            ).returncode
        except subprocess.TimeoutExpired:
            code = "timeout"
    assert code == 0, f"torchrun: {code}\n{(out.parent / 'torchrun.log').read_text()[-6000:]}"


def _train_single(config: TrainConfig) -> tuple[Trainer, list[tuple[int, int]]]:
    """The one-process run, recording the (epoch, index) items its loader fetched.

    One intra-op thread, like each torchrun worker (OMP_NUM_THREADS=1): a CPU convolution's
    reductions are split by thread count, and after Adam's normalisation those last-bit differences
    grow to ~1e-5 in a few weights even between two *single-process* runs with 1 and 2 threads.
    """
    fetched: list[tuple[int, int]] = []

    class Recording(EpochIndexed):
        def __getitem__(self, item):
            fetched.append((int(item[0]), int(item[1])))
            return super().__getitem__(item)

    threads, original = torch.get_num_threads(), trainer_module.EpochIndexed
    torch.set_num_threads(1)
    trainer_module.EpochIndexed = Recording
    try:
        trainer = Trainer(config)
        result = trainer.fit()
    finally:
        trainer_module.EpochIndexed = original
        torch.set_num_threads(threads)
    assert result.status == "completed" and result.step == STEPS
    return trainer, fetched


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Runs:
    base = tmp_path_factory.mktemp("ddp")
    out = base / "ddp"
    out.mkdir()
    # the plain confidence mean: the class-balanced one counts its classes over each process's batch
    # (a batch statistic, like BatchNorm's), so it is not the mean of per-sample losses
    common = {"steps": STEPS, "freeze_bn": True, "log_every": 1, "seed": 0, "loss": {"confidence_balanced": False}}
    _run_torchrun(out, tiny(out, batch_size=1, **common))
    ranks = [json.loads((out / f"rank{r}.json").read_text()) for r in range(WORLD)]
    weights = [load_file(str(out / f"rank{r}.safetensors")) for r in range(WORLD)]
    trainer, fetched = _train_single(tiny(base / "single", batch_size=WORLD, **common))
    single = {k: v.detach().clone() for k, v in trainer.model.state_dict().items()}
    return Runs(out, ranks, weights, trainer.run.path, single, fetched)


def test_both_ranks_completed_in_one_job(runs):
    assert [r["rank"] for r in runs.ranks] == [0, 1]
    assert all(r["world"] == WORLD and r["status"] == "completed" and r["step"] == STEPS for r in runs.ranks)
    assert [r["writer"] for r in runs.ranks] == [True, False]


def test_cross_rank_helpers(runs):
    """all_true / any_true / mean_across / broadcast_object over ranks that disagree (rank 1 True, rank 0 False)."""
    for r in runs.ranks:
        assert r["helpers"] == {"all_true": False, "any_true": True, "mean": 0.5, "broadcast": {"from": 0}}


def test_replicas_hold_identical_weights(runs):
    a, b = runs.weights
    assert a.keys() == b.keys()
    assert [k for k in a if not torch.equal(a[k], b[k])] == []


def test_replicas_match_the_single_process_run(runs):
    """Equal to 1 % of one Adam step (lr 1e-3): the all-reduce sums a gradient in another order than
    the batch-2 backward, and Adam's g/√v turns that last-bit difference into up to ~6e-6 where a
    gradient is near 0 (one weight of 4096 in a normal-refinement layer). A wrong sample, loss or
    reduction moves most weights by ~lr instead."""
    ddp, single = runs.weights[0], runs.single_weights
    assert ddp.keys() == single.keys()
    for key in single:
        if single[key].is_floating_point():
            torch.testing.assert_close(ddp[key], single[key], rtol=1e-4, atol=1e-5, msg=lambda m, k=key: f"{k}: {m}")
        else:
            assert torch.equal(ddp[key], single[key]), key
    # and training moved them: equality is not that of two untouched initialisations
    initial = trainer_module.create_model("arl-ndp", width=0.125, max_disp=64).state_dict()
    assert any(not torch.allclose(initial[k], single[k]) for k in single if single[k].is_floating_point())


def test_rank0_logs_the_global_batch_loss(runs):
    ddp, single = _train_loss(runs.out / "run"), _train_loss(runs.single_run)
    assert sorted(ddp) == sorted(single) == list(range(1, STEPS + 1))
    assert ddp[1] == pytest.approx(single[1], rel=1e-5)
    assert all(ddp[s] == pytest.approx(single[s], rel=1e-4) for s in single)


def test_only_rank0_writes_the_run_folder(runs):
    run = runs.out / "run"
    assert runs.ranks[0]["run_dir"] == str(run)
    # the same files as a one-process run, each written once: nothing from rank 1
    assert sorted(p.name for p in run.iterdir()) == sorted(p.name for p in runs.single_run.iterdir())
    steps = [r["step"] for r in _rows(run) if "loss" in r]
    assert steps == list(range(1, STEPS + 1))
    assert len([r for r in _rows(run) if r.get("split") == "val"]) == 1
    # and no second run folder (out/run-1) beside it: only the workers' own result files
    expected = {"run"} | {f"rank{r}.{ext}" for r in range(WORLD) for ext in ("json", "safetensors")}
    assert {p.name for p in runs.out.iterdir()} == expected


def test_config_records_world_size(runs):
    config = json.loads((runs.out / "run" / "config.json").read_text())
    assert config["world_size"] == WORLD and config["train"]["batch_size"] == 1 and config["total_steps"] == STEPS


def test_global_batch_is_the_single_process_batch(runs):
    """Step k of the job fed rank r the r-th sample of the one-process step k batch."""
    per_rank = [[tuple(item) for item in r["fetched"]] for r in runs.ranks]
    assert all(len(items) == STEPS for items in per_rank)
    single = [runs.single_fetched[WORLD * k : WORLD * (k + 1)] for k in range(STEPS)]
    assert [sorted(items) for items in zip(*per_rank)] == [sorted(batch) for batch in single]
    assert [list(items) for items in zip(*per_rank)] == [
        list(batch) for batch in single
    ]  # interleaved, like DistributedSampler


@pytest.mark.parametrize("size,world,batch", [(8, 2, 1), (16, 2, 2), (17, 2, 3), (23, 3, 2), (10, 4, 1)])
def test_sampler_shards_are_the_single_process_batches(size, world, batch):
    """ResumableSampler on W ranks with batch b deals out exactly the one-process batches of W·b
    (same samples per step, same epoch length), epoch after epoch and from a resumed position."""
    single = ResumableSampler(size, world * batch, seed=3)
    shards = [ResumableSampler(size, batch, seed=3, rank=r, world=world) for r in range(world)]
    assert all(s.batches_per_epoch == single.batches_per_epoch for s in shards)
    steps = 3 * single.batches_per_epoch + 1
    for start in (0, 1):
        single.set_position(*divmod(start, single.batches_per_epoch))
        for s in shards:
            s.set_position(*divmod(start, s.batches_per_epoch))
        one = iter(single)
        ranks = [iter(s) for s in shards]
        for _ in range(steps):
            expected = [next(one) for _ in range(world * batch)]
            got = [[next(r) for _ in range(batch)] for r in ranks]
            assert sorted(x for g in got for x in g) == sorted(expected)
            assert len({e for e, _ in expected}) == 1  # a batch never straddles epochs


def test_a_bad_loss_on_one_rank_is_skipped_by_every_rank(tmp_path):
    """backward() is a collective under DDP: the ranks decide together to skip, or the job hangs."""
    out = tmp_path / "ddp"
    out.mkdir()
    config = tiny(out, batch_size=1, steps=STEPS, freeze_bn=True, log_every=1, seed=0)
    _run_torchrun(out, config, NINET_TEST_POISON="1:2")
    ranks = [json.loads((out / f"rank{r}.json").read_text()) for r in range(WORLD)]
    assert all(r["status"] == "completed" and r["step"] == STEPS and r["skipped"] == 1 for r in ranks), ranks
    w0, w1 = (load_file(str(out / f"rank{r}.safetensors")) for r in range(WORLD))
    assert all(torch.equal(w0[k], w1[k]) for k in w0)
    skipped = [r for r in _rows(Path(ranks[0]["run_dir"])) if r.get("event") == "skipped"]
    assert [(r["step"], r["reason"]) for r in skipped] == [(2, "non-finite loss")]


@pytest.mark.parametrize(
    "message, lost",
    [
        # gloo's messages for a hung or dead peer; the first is what rank 0 raised in CI when rank 1 was stopped
        ("Application timeout caused pair closure", True),
        ("[../third_party/gloo/gloo/transport/tcp/pair.cc:534] Connection closed by peer [127.0.0.1]:4242", True),
        ("[../third_party/gloo/gloo/transport/tcp/unbound_buffer.cc:81] Timed out waiting 10000ms for recv operation to complete", True),
        ("[../third_party/gloo/gloo/transport/tcp/pair.cc:589] Read error [127.0.0.1]: Connection reset by peer", True),
        # errors of the step itself are not a lost peer
        ("CUDA out of memory. Tried to allocate 2.00 GiB", False),
        ("The size of tensor a (64) must match the size of tensor b (32) at non-singleton dimension 3", False),
    ],
)
def test_lost_peer_recognises_the_collectives_failures_and_nothing_else(message, lost):
    from ninet.train.distributed import lost_peer

    assert lost_peer(RuntimeError(message)) is lost
    assert lost_peer(ValueError(message)) is False
