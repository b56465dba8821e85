"""torchrun / DistributedDataParallel plumbing: one process per device, NCCL on CUDA, gloo on CPU."""

from __future__ import annotations

import os
from dataclasses import dataclass
from datetime import timedelta
from typing import Any

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class Dist:
    """This process's place in the job (rank 0 of 1 without torchrun)."""

    rank: int = 0
    world: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world > 1


#: seconds a collective may wait for a peer before the job fails (``NINET_DIST_TIMEOUT`` overrides)
DEFAULT_TIMEOUT_S = 300.0


def timeout_seconds() -> float:
    """The process-group timeout: ``NINET_DIST_TIMEOUT`` seconds, else :data:`DEFAULT_TIMEOUT_S`."""
    from ninet.errors import ConfigError

    text = os.environ.get("NINET_DIST_TIMEOUT", "")
    try:
        value = float(text) if text else DEFAULT_TIMEOUT_S
    except ValueError:
        raise ConfigError(f"NINET_DIST_TIMEOUT must be a number of seconds, got '{text}'") from None
    if not 0 < value < 86400:
        raise ConfigError(f"NINET_DIST_TIMEOUT must be between 0 and 86400 seconds, got {value}")
    return value


def restart_count() -> int:
    """How often torchrun has restarted this job's workers (``TORCHELASTIC_RESTART_COUNT``; 0 outside torchrun)."""
    try:
        return int(os.environ.get("TORCHELASTIC_RESTART_COUNT", "0"))
    except ValueError:
        return 0


def init_distributed(device: torch.device) -> Dist:
    """Join the process group that ``torchrun`` describes in the environment (RANK, WORLD_SIZE, …),
    with a finite timeout (:func:`timeout_seconds`): a peer that hangs ends the job instead of stalling it.

    On gloo (CPU) a timed-out collective raises, and the trainer turns it into one error line
    (:class:`~ninet.errors.DistributedError`, exit 1); on NCCL, PyTorch's watchdog aborts the process
    after the same timeout with its own message. Either way torchrun sees a failed worker.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return Dist()
    if not dist.is_initialized():
        from torch.distributed.rendezvous import rendezvous

        backend = "nccl" if device.type == "cuda" else "gloo"
        timeout = timedelta(seconds=timeout_seconds())
        store, rank, world = next(rendezvous("env://", timeout=timeout))
        # torchrun keeps one store across restarts: without a per-attempt prefix a restarted rank can
        # read the dead attempt's gloo addresses ("connectFullMesh … Connection refused")
        store = dist.PrefixStore(f"ninet/attempt-{restart_count()}", store)
        dist.init_process_group(backend=backend, store=store, rank=rank, world_size=world, timeout=timeout)
    return Dist(rank=dist.get_rank(), world=dist.get_world_size(), local_rank=int(os.environ.get("LOCAL_RANK", "0")))


def mean_across(value: torch.Tensor, d: Dist) -> torch.Tensor:
    """The mean of ``value`` over all ranks (for logging; a copy)."""
    if not d.enabled:
        return value
    value = value.detach().clone()
    dist.all_reduce(value, op=dist.ReduceOp.SUM)
    return value / d.world


def all_true(flag: bool, d: Dist, device: torch.device) -> bool:
    """True only if ``flag`` holds on every rank (so all ranks skip a bad step together)."""
    if not d.enabled:
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MIN)
    return bool(t.item() > 0.5)


def any_true(flag: bool, d: Dist, device: torch.device) -> bool:
    """True if ``flag`` holds on some rank (e.g. a stop request: every rank must stop at the same step)."""
    if not d.enabled:
        return flag
    t = torch.tensor([1.0 if flag else 0.0], device=device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0.5)


def broadcast_object(obj: Any, d: Dist) -> Any:
    """Rank 0's ``obj`` on every rank (e.g. the run folder, which only rank 0 may choose)."""
    if not d.enabled:
        return obj
    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


# Fragments of the messages gloo and NCCL raise when a peer is gone: a timeout on a send or receive ("Timed out
# waiting …ms for recv operation"), a pair closed for a hung peer ("Application timeout caused pair closure", raised
# from inside DDP's buffer broadcast) or a socket the peer closed.
PEER_LOST_MESSAGES = ("timed out", "timeout", "pair closure", "connection closed", "closed by peer",
                      "connection reset", "broken pipe")  # fmt: skip


def lost_peer(exc: BaseException) -> bool:
    """Whether ``exc`` is a collective that failed because a peer died, hung past the timeout or closed its socket."""
    if isinstance(exc, getattr(dist, "DistError", ())):
        return True
    text = str(exc).lower()
    return isinstance(exc, RuntimeError) and any(k in text for k in PEER_LOST_MESSAGES)


def barrier(d: Dist) -> None:
    if d.enabled:
        dist.barrier()


def shutdown(d: Dist) -> None:
    if d.enabled and dist.is_initialized():
        dist.destroy_process_group()
