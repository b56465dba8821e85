"""A run folder ``runs/<name>/``: config, metrics.jsonl, TensorBoard events, checkpoints, pictures."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ninet.errors import ConfigError

if TYPE_CHECKING:
    import numpy as np

CONFIG = "config.json"
METRICS = "metrics.jsonl"
SAMPLES = "samples.jsonl"  # one line per step: the (epoch, index) draws of its batch (this rank's share)
LAST, BEST, STATE = "last.safetensors", "best.safetensors", "last.train.safetensors"


def check_writable(path: Path, label: str = "") -> None:
    """Refuse, before anything is computed or created, a folder that cannot be made or written.

    ``path`` need not exist: its nearest existing ancestor must be a folder this process can write.
    ``label`` prefixes the message (e.g. ``"--out "``).

    Raises:
        ConfigError: ``path`` (or an ancestor) is a file, or the folder is not writable.
    """
    path = Path(path)
    here = path
    while not here.exists() and here != here.parent:
        here = here.parent
    if not here.is_dir():
        which = "it" if here == path else str(here)
        raise ConfigError(f"{label}{path}: {which} is a file, not a folder")
    if not os.access(here, os.W_OK | os.X_OK):
        which = "" if here == path else f" ({here})"
        raise ConfigError(f"{label}{path}: not writable{which}: permission denied")


class RunDir:
    """Paths and writers of one run; only the main rank writes.

    Nothing is created until :meth:`open` (called once the run is set up and validated), so a start
    that fails leaves no folder behind.
    """

    def __init__(self, path: Path, writer: bool = True):
        self.path = path
        self.writer = writer
        self._tensorboard = None
        self.was_empty = False  # set by open(): the folder did not exist or held nothing (a fresh run's)

    def open(self) -> "RunDir":
        """Create the folder (the writing rank), drop temporary files of a killed write, start TensorBoard events."""
        if not self.writer:
            return self
        self.was_empty = not self.path.exists() or not any(self.path.iterdir())
        for stale in [*self.path.glob(".*.tmp"), *self.path.glob("checkpoints/.*.tmp")]:  # a process killed mid-write
            stale.unlink(missing_ok=True)
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as error:
            raise ConfigError(f"{self.path}: cannot create the run folder ({error.strerror or error})") from None
        try:  # optional: TensorBoard events when the package is installed
            from torch.utils.tensorboard import SummaryWriter

            self._tensorboard = SummaryWriter(str(self.path / "tensorboard"))
        except ImportError:
            self._tensorboard = None
        return self

    def discard(self) -> bool:
        """Remove the folder of a start that failed before it held anything of value (no checkpoint, no best
        weights) and that was empty before this run; True when removed."""
        if not (self.writer and self.was_empty and self.path.is_dir()):
            return False
        if (self.path / BEST).exists() or (self.path / "checkpoints").exists() or (self.path / LAST).exists():
            return False
        self.close()
        import shutil

        shutil.rmtree(self.path, ignore_errors=True)
        return True

    @staticmethod
    def resumable(path: Path) -> bool:
        """Whether ``path`` is a run with config.json and at least one checkpoint (manifest or training state)."""
        from ninet.train.manifest import MANIFEST

        return (path / CONFIG).is_file() and ((path / MANIFEST).is_file() or (path / STATE).is_file())

    @classmethod
    def existing(cls, path: Path, writer: bool = True) -> "RunDir":
        """An existing run (for --resume): must hold config.json and a checkpoint."""
        if not (path / CONFIG).is_file():
            raise ConfigError(f"{path}: not a ninet run folder (no {CONFIG}; start one with ninet train)")
        if not cls.resumable(path):
            raise ConfigError(f"{path}: nothing to resume: no checkpoint yet (the run stopped before its first);"
                              " start it again without --resume")  # fmt: skip
        return cls.existing_or_new(path, writer)

    @classmethod
    def for_job(cls, config, run_path: Path | None, resume: bool, dist) -> tuple["RunDir", bool]:
        """The run folder of a training job and whether it resumes.

        ``run_path`` with ``resume``; else a fresh folder chosen by rank 0 (``out/name``, or
        ``out/name-1`` … when that is taken). Under torchrun with a ``--name``, the folder is exactly
        ``out/name`` so that a restarted job (``TORCHELASTIC_RESTART_COUNT`` > 0) finds it: the first
        attempt refuses a folder that already holds files, and a restart continues the run from its
        newest checkpoint, or starts it over in the same folder if it had none.

        Raises:
            ConfigError: under torchrun, ``out/name`` already holds another run.
        """
        from ninet.train import distributed as dist_utils

        elastic = "TORCHELASTIC_RESTART_COUNT" in os.environ
        if resume or run_path is not None or not (elastic and config.name):
            if resume:
                if dist.is_main:
                    check_writable(run_path)
                return cls.existing(run_path, writer=dist.is_main), True
            if dist.is_main:
                check_writable(Path(config.out), "--out ")
            path = run_path or cls.fresh_path(config.out, config.name, config.model.name)
            if dist.is_main:
                check_writable(path)
            return cls(Path(dist_utils.broadcast_object(str(path), dist)), writer=dist.is_main), False
        path = Path(config.out) / config.name
        if dist.is_main:
            check_writable(Path(config.out), "--out ")
            check_writable(path)
        # rank 0 looks, every rank acts on its answer (nobody has written yet)
        taken, resumable = dist_utils.broadcast_object((path.is_dir() and any(path.iterdir()), cls.resumable(path)), dist)
        if dist_utils.restart_count() == 0:
            if taken:
                raise ConfigError(f"{path}: already holds a run; under torchrun --name names exactly this folder:"
                                  f" continue it with --resume {path} or choose another --name")  # fmt: skip
            return cls(path, writer=dist.is_main), False
        if resumable:
            return cls.existing(path, writer=dist.is_main), True
        run = cls.existing_or_new(path, writer=dist.is_main)
        run.truncate_after(0)  # killed before its first checkpoint: start over in the same folder
        return run, False

    @classmethod
    def existing_or_new(cls, path: Path, writer: bool = True) -> "RunDir":
        """``path`` as a run folder (temporary files of a killed write are removed when it is opened)."""
        return cls(path, writer)

    @staticmethod
    def fresh_path(out: str, name: str | None, variant: str) -> Path:
        """``out/name``, or ``out/<variant>-<time>`` (never an existing file's or non-empty folder's name;
        ``-1``, ``-2`` … are appended)."""
        base = Path(out) / (name or f"{variant}-{time.strftime('%Y%m%d-%H%M%S')}")
        path, n = base, 1
        while path.exists() and (not path.is_dir() or any(path.iterdir())):
            path, n = base.with_name(f"{base.name}-{n}"), n + 1
        return path

    def file(self, name: str) -> Path:
        return self.path / name

    def log(self, row: dict[str, Any]) -> None:
        """Append one JSON object to metrics.jsonl (and scalars to TensorBoard)."""
        if not self.writer:
            return
        with open(self.path / METRICS, "a") as handle:
            handle.write(json.dumps(row, default=float) + "\n")
        if self._tensorboard is not None:
            prefix = row.get("split", "train")
            for key, value in row.items():
                if isinstance(value, (int, float)) and key != "step":
                    self._tensorboard.add_scalar(f"{prefix}/{key}", value, row["step"])

    def log_samples(self, step: int, items: list) -> None:
        """Append ``{"step": step, "items": [[epoch, index], …]}`` to samples.jsonl (which draws a step trained on)."""
        if self.writer:
            with open(self.path / SAMPLES, "a") as handle:
                handle.write(json.dumps({"step": step, "items": [list(i) if i is not None else None for i in items]}) + "\n")

    def rows(self, name: str = METRICS) -> list[dict[str, Any]]:
        path = self.path / name
        if not path.exists():
            return []
        rows = []
        for line in path.read_text().splitlines():
            try:
                rows.append(json.loads(line))
            except json.JSONDecodeError:  # a line cut short by a kill
                continue
        return rows

    def truncate_after(self, step: int) -> None:
        """Drop metric and sample rows logged after ``step`` (a resumed run re-logs them)."""
        from ninet.io.files import write_bytes

        for name in (METRICS, SAMPLES):
            if self.writer and (self.path / name).exists():
                kept = [r for r in self.rows(name) if r.get("step", 0) <= step]
                write_bytes(self.path / name, "".join(json.dumps(r, default=float) + "\n" for r in kept).encode())

    def plot_curves(self) -> Path | None:
        """training_curves.png: train loss and EPE, validation EPE, bad-2 (mean and per val set) and bad-3, against step."""
        if not self.writer:
            return None
        from ninet import viz

        rows = self.rows()
        train = [r for r in rows if r.get("split", "train") == "train"]
        val = [r for r in rows if r.get("split") == "val"]
        series = lambda rs, key: ([r["step"] for r in rs if key in r], [r[key] for r in rs if key in r])  # noqa: E731
        loss = viz.plot_curves({"train loss": series(train, "loss")}, title="loss", log_y=True, size=(360, 640))
        epe = viz.plot_curves(
            {"train EPE": series(train, "epe"), "val EPE": series(val, "epe")}, title="EPE (px)", log_y=True, size=(360, 640)
        )
        labels = list(val[-1].get("sets", {})) if val else []
        per_set = {f"bad-2 {label}": ([r["step"] for r in val if label in r.get("sets", {})],
                                      [r["sets"][label]["bad2"] for r in val if label in r.get("sets", {})])
                   for label in labels}  # fmt: skip
        bad = viz.plot_curves({"val bad-2 %" + (" (mean)" if labels else ""): series(val, "bad2"), **per_set,
                               "val bad-3 %": series(val, "bad3")}, title="bad pixels (%)", size=(360, 640))  # fmt: skip
        return viz.save_png(self.path / "training_curves.png", viz.tile([loss, epe, bad], columns=3))

    def save_prediction(self, left: np.ndarray, disparity: np.ndarray, normals: np.ndarray | None,
                        error: np.ndarray, valid: np.ndarray, max_disp: float) -> Path | None:  # fmt: skip
        """val_prediction.png: left image, disparity, normals, error map."""
        if not self.writer:
            return None
        from ninet import viz

        panel = viz.prediction_panel(left, disparity, normals=normals, error=error, valid=valid, max_disp=max_disp)
        return viz.save_png(self.path / "val_prediction.png", panel)

    def close(self) -> None:
        if self._tensorboard is not None:
            self._tensorboard.close()
