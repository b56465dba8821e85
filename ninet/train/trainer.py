"""The training loop: the paper's losses and schedule, validation, verified checkpoints, exact resume, NaN guard."""

from __future__ import annotations

import contextlib
import gc
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from torch.utils.data import DataLoader

from ninet.checkpoint import grows, load_weights, read_config, save_checkpoint
from ninet.data.sample import collate
from ninet.errors import CheckpointError, ConfigError, DataError, DistributedError
from ninet.geometry import rescale_normals
from ninet.train.losses import NINetLoss, normal_only_loss
from ninet.eval import MetricAccumulator
from ninet.registry import create_model
from ninet.runtime import autocast, memory_format, resolve_device, resolve_precision
from ninet.train import distributed as dist_utils
from ninet.train.config import TrainConfig
from ninet.train.datasets import open_train_set, open_val_sets
from ninet.train.ema import WeightAverage
from ninet.train.events import Events, _Silent
from ninet.train.guard import BufferSnapshot, batch_problem, gradients_finite
from ninet.train.manifest import CheckpointStore
from ninet.train.run_dir import BEST, CONFIG, RunDir
from ninet.train.sampler import EpochIndexed, ResumableSampler
from ninet.train.schedule import Schedule, parameter_groups
from ninet.train.state import load_training_state, save_training_state
from ninet.train.teacher_forcing import forcing_for_step


@dataclass
class TrainResult:
    """How a run ended: ``status`` is "completed", "interrupted" (checkpoint written) or "diverged"."""

    run_dir: Path
    status: str
    step: int
    total_steps: int
    skipped_steps: int = 0
    best_epe: float | None = None  # the EPE of best.safetensors (mean over the val sets), px
    best_score: float | None = None  # its ``select`` metric, which picked it
    last_validation: dict[str, Any] | None = None
    message: str = ""
    info: dict[str, Any] = field(default_factory=dict)


#: what a validation row records of each set
VAL_KEYS = ("epe", "bad1", "bad2", "bad3", "d1", "pixels")


def mean_over_sets(sets: list[dict[str, Any]]) -> dict[str, Any]:
    """Each metric's mean over the val sets (each set counts once, whatever its pixel count); None
    where a set has no valid pixel; ``pixels`` is their sum.

    >>> mean_over_sets([{"epe": 1.0, "bad2": 10.0, "pixels": 5}, {"epe": 3.0, "bad2": 30.0, "pixels": 7}])
    {'epe': 2.0, 'bad2': 20.0, 'pixels': 12}
    """
    keys = [k for k in sets[0] if k != "pixels"]
    mean = {k: None if any(s[k] is None for s in sets) else sum(s[k] for s in sets) / len(sets) for k in keys}
    return {**mean, "pixels": sum(s["pixels"] for s in sets)}


def _batch_epe(disparity: torch.Tensor, target: torch.Tensor, valid: torch.Tensor) -> float:
    err = (disparity.detach().float() - target).abs()[valid]
    return float(err.mean()) if err.numel() else float("nan")


def _worker_ignores_stop_signals(worker_id: int) -> None:  # noqa: ARG001
    """Data workers leave SIGINT/SIGTERM to the main process (a scheduler signals the whole process group),
    which checkpoints at the next step boundary and then shuts the workers down."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)


def _frozen_bn(model: torch.nn.Module) -> None:
    for module in model.modules():
        if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            module.eval()


class Trainer:
    """One run. ``resume=True`` continues the run in ``run_path`` from its last checkpoint.

    :func:`ninet.train.run` is the entry that starts or resumes a job with it.

    Args:
        config: the run's settings.
        run_path: the run folder (default ``config.out/config.name`` or a fresh timestamped one).
        resume: continue an existing run exactly where its last checkpoint left it.
        events: progress reporting.
        handle_signals: SIGINT/SIGTERM request a checkpoint and a clean stop at the next step.
    """

    def __init__(self, config: TrainConfig, run_path: Path | None = None, resume: bool = False,
                 events: Events | None = None, handle_signals: bool = False):  # fmt: skip
        self.config = config
        self.events = events or _Silent()
        self.resume = resume
        self.handle_signals = handle_signals
        self.stop_requested = False
        self.device = resolve_device(config.device)
        self.dist = dist_utils.init_distributed(self.device)
        if self.device.type == "cuda" and self.dist.enabled:
            self.device = torch.device("cuda", self.dist.local_rank)
            torch.cuda.set_device(self.device)
        self.precision = resolve_precision(config.precision, self.device)
        self.memory_format = memory_format(self.precision, self.device)
        try:  # the setup's collectives (run folder broadcast, DDP's parameter broadcast) can lose a peer too
            self.run, self.resume = RunDir.for_job(config, run_path, resume, self.dist)
            self.store = CheckpointStore(self.run.path, keep=config.keep_checkpoints)
            self._committed: int | None = None  # the newest step this process checkpointed (or resumed from)
            self._build()  # everything is validated before the run folder is created or changed
            self.run.open()
            if self.resume:
                self.run.truncate_after(self.step)
        except RuntimeError as exc:
            self._raise_lost_peer(exc, "while starting")

    # ----------------------------------------------------------------------------------- setup
    def _build(self) -> None:
        from ninet.runtime import configure_cpu

        c = self.config
        if self.device.type == "cpu":
            configure_cpu(torch.get_num_threads())  # keep the caller's (or torchrun's) thread count; tune malloc
        torch.manual_seed(c.seed)
        model = create_model(c.model)
        if c.init_checkpoint:  # a model with inputs added (e.g. --set local_cost_radius=3) grows from its checkpoint
            load_weights(model, c.init_checkpoint, grow=grows(read_config(c.init_checkpoint), c.model))
        if c.reinit:
            from ninet.train.reinit import reinitialise

            reinitialise(model, c.reinit)  # a resumed run then loads its own weights over these
        self.model = model.to(self.device, memory_format=self.memory_format)
        self.average = WeightAverage(self.model, c.ema) if c.ema else None  # θ̄_0: the weights the run starts from
        self.train_set = open_train_set(c)
        self.val_sets = open_val_sets(c)
        self.sampler = ResumableSampler(len(self.train_set), c.batch_size, c.seed, self.dist.rank, self.dist.world)
        if self.sampler.batches_per_epoch < 1:
            raise DataError(f"{c.data}: {len(self.train_set)} training pairs are fewer than one batch of {c.batch_size} per process")
        steps_per_epoch = self.sampler.batches_per_epoch
        total = c.steps or int(math.ceil((c.epochs or 1.0) * steps_per_epoch))
        normal_fraction = c.normal_fraction if c.model.normal_branch else 0.0
        self.schedule = Schedule.build(total, steps_per_epoch, c.lr, normal_fraction, c.milestones, c.lr_factors, c.warmup)
        self.optimizer = torch.optim.Adam(parameter_groups(self.model, c.lr_scale), lr=c.lr, betas=c.betas)
        self.scaler = torch.amp.GradScaler("cuda") if self.precision == "fp16" else None
        self.loss_fn = NINetLoss(c.loss_weights())
        self.step, self.skipped, self.bad_in_a_row, self.best_epe, self.best_score = 0, 0, 0, None, None
        self.last_val: dict[str, Any] | None = None
        if self.resume:
            self._load_state()
        self.net = self.model
        if self.dist.enabled:
            self.net = torch.nn.parallel.DistributedDataParallel(
                self.model,
                device_ids=[self.device.index] if self.device.type == "cuda" else None,
                find_unused_parameters=self.schedule.normal_steps > 0,
            )

    # ----------------------------------------------------------------------------- state
    def _state(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "scaler": self.scaler.state_dict() if self.scaler is not None else None,
            "step": self.step,
            "skipped": self.skipped,
            "bad_in_a_row": self.bad_in_a_row,
            "best_epe": self.best_epe,
            "best_score": self.best_score,
            "last_val": self.last_val,
            "torch_rng": torch.get_rng_state(),
            "ema": self.average.state_dict() if self.average is not None else None,
        }

    def _load_state(self) -> None:
        checkpoint = self.store.newest(note=self.events.note)
        if checkpoint is None:
            raise CheckpointError(f"{self.run.path}: no checkpoint to resume from")
        state = load_training_state(checkpoint.state)
        missing = [k for k in ("model", "optimizer", "step", "skipped", "bad_in_a_row", "best_epe", "last_val", "torch_rng")
                   if k not in state]  # fmt: skip
        if missing:
            raise CheckpointError(f"{checkpoint.state}: not a training state of this trainer (no {', '.join(missing)})")
        self.model.load_state_dict(state["model"])
        if self.average is not None:
            if not state.get("ema"):
                raise CheckpointError(f"{checkpoint.state}: the run averages its weights (ema), but this state holds no average")
            self.average.load_state_dict(state["ema"])
        self.optimizer.load_state_dict(state["optimizer"])
        if self.scaler is not None and state.get("scaler"):
            self.scaler.load_state_dict(state["scaler"])
        self.step, self.skipped, self.bad_in_a_row = state["step"], state["skipped"], state["bad_in_a_row"]
        if self.step > self.schedule.total_steps:
            raise ConfigError(f"{self.run.path}: the run is already at step {self.step}, past a length of"
                              f" {self.schedule.total_steps} steps (a length counts all steps, not steps to add;"
                              f" give more than {self.step} to continue it)")  # fmt: skip
        self.best_epe, self.last_val = state["best_epe"], state["last_val"]
        # a state from before "best_score" chose by EPE (its config's ``select`` is "epe")
        self.best_score = state.get("best_score", self.best_epe if self.config.select == "epe" else None)
        torch.set_rng_state(state["torch_rng"])
        self._committed = self.step

    def _train_metadata(self) -> dict[str, Any]:
        """The run's settings for a checkpoint's metadata, less the model (the checkpoint's own ``config``)."""
        return {k: v for k, v in self.config.to_dict().items() if k != "model"}

    def _averaged(self) -> contextlib.AbstractContextManager[torch.nn.Module]:
        """A block where ``self.model`` holds what the run delivers: with ``--ema`` the average θ̄
        (:mod:`ninet.train.ema`), else its own weights."""
        return self.average.applied(self.model) if self.average is not None else contextlib.nullcontext(self.model)

    def _save_weights(self, path: Path, metrics: dict[str, Any], **info: Any) -> Path:
        with self._averaged() as model:
            return save_checkpoint(path, model, metrics=metrics, **info)

    def _checkpoint(self) -> None:
        """Rank 0 writes (weights, training state, then the manifest: :class:`CheckpointStore`) between two barriers."""
        if self._committed == self.step:  # e.g. a stop requested right after a checkpoint step
            return
        self._committed = self.step
        dist_utils.barrier(self.dist)
        if self.dist.is_main:
            info = {"step": self.step, "total_steps": self.schedule.total_steps, "train": self._train_metadata()}
            self.store.commit(
                self.step,
                lambda path: self._save_weights(path, self.last_val or {}, **info),
                lambda path: save_training_state(path, self._state()),  # the model's own weights, θ̄ apart
            )
        dist_utils.barrier(self.dist)

    # ------------------------------------------------------------------------------ loop
    def _request_stop(self, signum, frame) -> None:  # noqa: ARG002
        self.stop_requested = True

    def fit(self) -> TrainResult:
        """Train to ``schedule.total_steps``; returns how it ended (never exits the process)."""
        c, s = self.config, self.schedule
        if self.dist.is_main and not self.resume:
            self.config.save(self.run.file(CONFIG), precision=self.precision, device=str(self.device),
                             world_size=self.dist.world, total_steps=s.total_steps)  # fmt: skip
        previous = {}
        if self.handle_signals and threading.current_thread() is threading.main_thread():
            previous = {sig: signal.signal(sig, self._request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
        info = {"run_dir": str(self.run.path), "total_steps": s.total_steps, "start_step": self.step, "precision": self.precision,
                "device": str(self.device), "world_size": self.dist.world, "effective_batch": c.batch_size * self.dist.world,
                "train_pairs": len(self.train_set), "val_pairs": sum(len(v) for v in self.val_sets.values()),
                "val_sets": list(self.val_sets), "select": c.select, "normal_steps": s.normal_steps}  # fmt: skip
        self.events.started(info)
        self.sampler.set_position(s.epoch(self.step), self.step % s.steps_per_epoch)
        loader = DataLoader(EpochIndexed(self.train_set), batch_size=c.batch_size, sampler=self.sampler, num_workers=c.workers,
                            collate_fn=collate, persistent_workers=False, pin_memory=self.device.type == "cuda",
                            worker_init_fn=_worker_ignores_stop_signals if c.workers > 0 else None)  # fmt: skip
        status, message, failed = "completed", "", True
        try:
            try:
                self._loop(loader)
            except RuntimeError as exc:
                self._raise_lost_peer(exc, f"at step {self.step + 1}")
            status, message = self._ending
            failed = False
        finally:
            del loader
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            # a fresh single-process run that failed before its first checkpoint leaves no folder behind
            worthless = failed and not self.resume and not self.dist.enabled and self._committed is None
            if not (worthless and self.run.discard()):
                if self.dist.is_main:
                    self.run.plot_curves()
                self.run.close()
        return TrainResult(self.run.path, status, self.step, s.total_steps, self.skipped, self.best_epe, self.best_score, self.last_val, message, info)

    def close(self) -> None:
        """Leave the process group: the DDP wrapper first, then the group (a no-op without torchrun).

        The order matters. DDP's reducer holds the process group and is freed with the GIL held; if
        its reference is the group's last, gloo's destructor waits for its worker threads while one
        of them may still be freeing the last collective's tensors, which needs the GIL: the rank
        hangs at exit (1 run in ~20 here). Freed first, the reducer only drops a reference, and
        ``destroy_process_group`` frees the group without the GIL.
        """
        self.net = self.model
        gc.collect()  # DDP's hooks hold it in reference cycles
        dist_utils.shutdown(self.dist)

    def _raise_lost_peer(self, exc: RuntimeError, when: str) -> None:
        """Re-raise ``exc`` as a one-line DistributedError when a collective lost its peer, else unchanged."""
        if not (self.dist.enabled and dist_utils.lost_peer(exc)):
            raise exc
        where = f"; the newest checkpoint is in {self.run.path}" if hasattr(self, "run") else ""
        raise DistributedError(f"rank {self.dist.rank}: lost a peer {when} ({str(exc).splitlines()[0][:160]}){where}") from None

    def _loop(self, loader) -> None:
        """Steps until the schedule ends, a stop is requested or the run diverges; sets ``self._ending``."""
        c, s = self.config, self.schedule
        status, message = "completed", ""
        batches = iter(loader)
        window_start, window_samples = time.perf_counter(), 0
        while self.step < s.total_steps:
            if dist_utils.any_true(self.stop_requested, self.dist, self.device):  # every rank stops at the same step
                status = "interrupted"
                break
            batch = next(batches)
            self.run.log_samples(self.step + 1, [m.get("item") for m in batch.meta])
            row = self._train_step(batch)
            window_samples += c.batch_size * self.dist.world
            if row is None and self.bad_in_a_row >= c.max_bad_steps:
                status = "diverged"
                kept = f"step {self._committed} in {self.run.path}" if self._committed is not None else "none written yet"
                message = (f"stopped: {self.bad_in_a_row} consecutive bad steps (non-finite data, loss or gradient) at step"
                           f" {self.step + 1}; none reached the weights; last good checkpoint: {kept}")  # fmt: skip
                break
            self.step += 1
            self.events.advanced(self.step)
            if row is not None and (self.step % c.log_every == 0 or self.step == s.total_steps):
                elapsed = time.perf_counter() - window_start
                row["samples_per_s"] = window_samples / max(elapsed, 1e-9)
                window_start, window_samples = time.perf_counter(), 0
                self.run.log(row)
                self.events.stepped(row)
            last = self.step == s.total_steps
            if s.is_epoch_end(self.step - 1) or last or (c.val_every and self.step % c.val_every == 0):
                self._validate()
            if self.step % c.checkpoint_every == 0 or last:
                self._checkpoint()
        if status == "interrupted":
            self._checkpoint()
            message = f"interrupted at step {self.step}; resume with: ninet train --resume {self.run.path}"
        self._ending = (status, message)

    def _train_step(self, batch) -> dict[str, Any] | None:
        """One optimiser step; None when the step was bad and skipped (:mod:`ninet.train.guard`)."""
        c, s = self.config, self.schedule
        batch = batch.to(self.device)
        lr = s.lr(self.step)
        for group in self.optimizer.param_groups:
            group["lr"] = lr * group.get("lr_scale", 1.0)  # a state saved before lr_scale has one group
        phase = s.phase(self.step)
        self.net.train()
        if c.freeze_bn:
            _frozen_bn(self.net)
        problem = batch_problem(batch)
        if not dist_utils.all_true(problem is None, self.dist, self.device):  # every rank skips together
            return self._skip(problem or "a bad batch on another rank", buffers=None)
        buffers = BufferSnapshot(self.model)  # BatchNorm statistics move in the forward pass: undo them on a bad step
        left = batch.left.contiguous(memory_format=self.memory_format)
        right = batch.right.contiguous(memory_format=self.memory_format)
        entering = forcing_for_step(batch, c, self.step)
        with autocast(self.precision, self.device):
            output = self.net(left, right, entering)
        terms = normal_only_loss(output, batch, self.loss_fn.weights) if phase == "normal" else self.loss_fn(output, batch)
        self.optimizer.zero_grad(set_to_none=True)
        # decided together: under DDP, backward() is a collective that every rank must enter or none
        loss_ok = dist_utils.all_true(bool(torch.isfinite(terms.total)), self.dist, self.device)
        grads_ok = False
        if loss_ok:
            (self.scaler.scale(terms.total) if self.scaler else terms.total).backward()
            if self.scaler is not None:
                self.scaler.unscale_(self.optimizer)
            grads_ok = gradients_finite(self.model)
        if not dist_utils.all_true(loss_ok and grads_ok, self.dist, self.device):
            reason = "non-finite loss" if not loss_ok else "non-finite gradient"
            return self._skip(reason, buffers, unscaled=loss_ok)
        if self.scaler is not None:
            self.scaler.step(self.optimizer)
            self.scaler.update()
        else:
            self.optimizer.step()
        if self.average is not None:
            self.average.update(self.model)
        self.bad_in_a_row = 0
        valid = batch.valid & (batch.disparity < c.model.max_disp)
        loss = float(dist_utils.mean_across(terms.total.detach(), self.dist))
        return {"step": self.step + 1, "epoch": s.epoch(self.step), "phase": phase, "loss": loss,
                "epe": _batch_epe(output.disparity, batch.disparity, valid), "lr": lr, "skipped": self.skipped,
                **{k: v for k, v in terms.terms.items() if "/" not in k}}  # fmt: skip

    def _skip(self, reason: str, buffers: BufferSnapshot | None, unscaled: bool = False) -> None:
        """Leave no trace of a bad step (no optimiser step, buffers restored); count and log it."""
        self.optimizer.zero_grad(set_to_none=True)
        if buffers is not None:
            buffers.restore()
        if self.scaler is not None and unscaled:
            self.scaler.update()  # lowers the scale after an overflow
        self.skipped += 1
        self.bad_in_a_row += 1
        self.run.log({"step": self.step + 1, "event": "skipped", "reason": reason, "skipped": self.skipped,
                      "bad_in_a_row": self.bad_in_a_row})  # fmt: skip
        self.events.note(f"step {self.step + 1}: {reason}, skipped")

    def _validate(self) -> None:
        """Score every val set; log one row (the means, and each set's metrics under ``sets`` when there
        are several); keep best.safetensors by the mean of ``config.select``."""
        if self.dist.is_main:
            self.model.eval()
            with self._averaged():
                per_set = {label: self._score(data, save_first=i == 0)
                           for i, (label, data) in enumerate(self.val_sets.items())}  # fmt: skip
            row = {"step": self.step, "split": "val", **mean_over_sets(list(per_set.values()))}
            if len(per_set) > 1:
                row["sets"] = per_set
            self.last_val = row
            self.run.log(row)
            self.events.validated(row)
            score = row[self.config.select]
            if score is not None and (self.best_score is None or score < self.best_score):
                self.best_score, self.best_epe = score, row["epe"]
                self._save_weights(self.run.file(BEST), row, step=self.step, train=self._train_metadata())
        dist_utils.barrier(self.dist)

    def _score(self, dataset, save_first: bool) -> dict[str, Any]:
        """EPE, bad-1/2/3, D1 (pixel-weighted over the set) and valid pixels, below max_disp."""
        accumulator = MetricAccumulator()
        with torch.inference_mode(), autocast(self.precision, self.device):
            for i in range(len(dataset)):
                sample = dataset[i]
                left = sample.left[None].to(self.device).contiguous(memory_format=self.memory_format)
                right = sample.right[None].to(self.device).contiguous(memory_format=self.memory_format)
                out = self.model(left, right)
                disparity = out.disparity.float()
                target, valid = sample.disparity[None].to(self.device), sample.valid[None].to(self.device)
                valid = valid & (target < self.config.model.max_disp)
                accumulator.update(disparity, target, valid)
                if save_first and i == 0:
                    self._save_prediction(sample, out, disparity)
        result = accumulator.compute()
        return {k: result[k] for k in VAL_KEYS}

    def _save_prediction(self, sample, out, disparity: torch.Tensor) -> None:
        left = (sample.left.permute(1, 2, 0).numpy() * 255).round().astype("uint8")
        pred = disparity[0, 0].cpu().numpy()
        target, valid = sample.disparity[0].numpy(), sample.valid[0].numpy()
        normals = None
        if out.normals is not None:  # the network's kernel gain → true-derivative normals, as the panel takes them
            normals = rescale_normals(out.normals[0].float(), out.normal_gain, 1.0, axis=0).permute(1, 2, 0).cpu().numpy()
        self.run.save_prediction(left, pred, normals, abs(pred - target), valid, float(self.config.model.max_disp))
