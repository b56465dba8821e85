"""The one entry of every training job (``ninet train``, ``finetune``, ``ablate``): start a run, or resume one."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from ninet.errors import ConfigError
from ninet.train.config import TrainConfig
from ninet.train.events import Events
from ninet.train.run_dir import CONFIG
from ninet.train.trainer import Trainer, TrainResult


def run(job: TrainConfig | str | os.PathLike, steps: int | None = None, *, events: Events | None = None,
        handle_signals: bool = False) -> TrainResult:  # fmt: skip
    """Start a run, or resume a run folder from its newest checkpoint, and train it to its end.

    Args:
        job: a :class:`TrainConfig`: a new run (in ``out/name``, or a fresh ``out/<variant>-<time>``);
            or a run folder: that run, continued exactly where its newest checkpoint left it, with
            the config it saved (``config.json``).
        steps: the run's total length in optimiser steps (not steps to add), replacing the config's
            steps and epochs; a resumed run that has reached it stops at once, one past it is
            refused, a longer one continues. None keeps the config's.
        events: progress reporting (:class:`~ninet.train.events.Events`).
        handle_signals: SIGINT/SIGTERM request a checkpoint and a clean stop at the next step.

    Returns:
        How the run ended (:class:`~ninet.train.trainer.TrainResult`): completed, interrupted or diverged.

    Nothing is created before the whole job is validated (options, output folder, data, initial
    weights), and a fresh run that fails before its first checkpoint removes its folder.

    Raises:
        ConfigError: a folder that is not a run, holds no checkpoint yet, or is past ``steps``; a bad
            config; an output folder that is a file or not writable.
        CheckpointError, DataError, DistributedError: from the run itself.
    """
    if isinstance(job, TrainConfig):
        config, run_path, resume = job, None, False
    else:
        run_path, resume = Path(job), True
        if not (run_path / CONFIG).is_file():
            raise ConfigError(f"{run_path}: not a ninet run folder (no {CONFIG}; start one with ninet train)")
        config = TrainConfig.load(run_path / CONFIG)
    if steps is not None:
        config = dataclasses.replace(config, steps=steps, epochs=None)
    trainer = Trainer(config, run_path=run_path, resume=resume, events=events, handle_signals=handle_signals)
    try:
        return trainer.fit()
    finally:
        trainer.close()
