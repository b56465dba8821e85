"""A run folder ``runs/<name>/``: config, metrics.jsonl, TensorBoard events, checkpoints, pictures."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from ninet.errors import ConfigError

CONFIG = "config.json"
METRICS = "metrics.jsonl"
LAST, BEST, STATE = "last.safetensors", "best.safetensors", "last.train.safetensors"


class RunDir:
    """Paths and writers of one run; only the main rank writes."""

    def __init__(self, path: Path, writer: bool = True):
        self.path = path
        self.writer = writer
        self._tensorboard = None
        if writer:
            path.mkdir(parents=True, exist_ok=True)
            try:  # optional: TensorBoard events when the package is installed
                from torch.utils.tensorboard import SummaryWriter

                self._tensorboard = SummaryWriter(str(path / "tensorboard"))
            except ImportError:
                self._tensorboard = None

    @classmethod
    def existing(cls, path: Path, writer: bool = True) -> "RunDir":
        """An existing run (for --resume): must hold config.json and a training state."""
        if not (path / CONFIG).is_file() or not (path / STATE).is_file():
            raise ConfigError(f"{path}: not a ninet run folder (no {CONFIG} and {STATE}; start one with ninet train)")
        if writer:
            for stale in path.glob(".*.tmp"):  # left by a process killed while writing a checkpoint
                stale.unlink(missing_ok=True)
        return cls(path, writer)

    @staticmethod
    def fresh_path(out: str, name: str | None, variant: str) -> Path:
        """``out/name``, or ``out/<variant>-<time>`` (never an existing folder's name)."""
        base = Path(out) / (name or f"{variant}-{time.strftime('%Y%m%d-%H%M%S')}")
        path, n = base, 1
        while path.exists() and any(path.iterdir()):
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

    def rows(self) -> list[dict[str, Any]]:
        path = self.path / METRICS
        if not path.exists():
            return []
        return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]

    def truncate_after(self, step: int) -> None:
        """Drop metric rows logged after ``step`` (a resumed run re-logs them)."""
        if self.writer and (self.path / METRICS).exists():
            from ninet.io._files import write_bytes

            kept = [r for r in self.rows() if r.get("step", 0) <= step]
            write_bytes(self.path / METRICS, "".join(json.dumps(r, default=float) + "\n" for r in kept).encode())

    def plot_curves(self) -> Path | None:
        """training_curves.png: train loss and EPE, validation EPE and bad-3, against step."""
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
        bad = viz.plot_curves({"val bad-1 %": series(val, "bad1"), "val bad-3 %": series(val, "bad3")}, title="bad pixels (%)", size=(360, 640))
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
