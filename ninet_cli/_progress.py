"""How a training job shows its progress: a rich bar on a terminal, a plain line per log interval otherwise."""

from __future__ import annotations

import datetime
import time
from typing import TYPE_CHECKING, Any

from rich.markup import escape

from ninet_cli._util import console, err_console, plural

if TYPE_CHECKING:
    from rich.progress import Progress


def _fmt(value: float | None) -> str:
    return "–" if value is None else f"{value:.3f}"


def _rate(samples_per_s: float) -> str:
    """``12.3`` / ``0.047``: a slow CPU run's rate stays readable."""
    return f"{samples_per_s:.1f}" if samples_per_s >= 1 else f"{samples_per_s:.3f}"


class TrainingProgress:
    """The training loop's events (:class:`ninet.train.events.Events`) drawn for a person.

    On a terminal: a rich bar (steps, loss, EPE, lr, samples/s, elapsed, ETA) that advances every
    step, with validation lines above it; it appears when training starts, so an error while the
    run is set up stays one line. Otherwise (piped, redirected, CI): one plain line per log interval,
    ``step 20/200  loss 3.210  epe 5.40 px  lr 1.0e-03  1.2 samples/s  eta 0:12:00``.
    One object can show several runs in turn (fine-tuning stages, ablation variants).

    Args:
        label: the bar's label ("training", "fine-tuning", "ablation").
        plain: force plain lines (True) or the bar (False); None: the bar only when both stdout and
            stderr are terminals.
    """

    def __init__(self, label: str = "training", plain: bool | None = None):
        self.plain = not (console.is_terminal and err_console.is_terminal) if plain is None else plain
        self.progress: Progress | None = None
        if not self.plain:  # rich.progress is imported here: ``ninet --help`` does not pay for it
            from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn, TimeRemainingColumn

            columns = (TextColumn(label), BarColumn(), MofNCompleteColumn(), TextColumn("{task.fields[stats]}"),
                       TimeElapsedColumn(), TimeRemainingColumn())  # fmt: skip
            self.progress = Progress(*columns, console=err_console)
        self.task = None
        self.total, self.start_step, self.start_time = 0, 0, 0.0

    def __enter__(self) -> "TrainingProgress":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def print(self, text: str) -> None:
        """A line of rich markup above the bar (or on stdout)."""
        (self.progress.console if self.progress is not None else console).print(text)

    # -- events ----------------------------------------------------------------------------
    def started(self, info: dict[str, Any]) -> None:
        console.print(
            f"run {escape(info['run_dir'])}: {plural(info['total_steps'], 'step')} from {info['start_step']}"
            f" ({info['normal_steps']} normal pre-training), {plural(info['train_pairs'], 'training pair')},"
            f" effective batch {info['effective_batch']} on {plural(info['world_size'], 'process', 'processes')},"
            f" {info['device']} {info['precision']}"
        )
        self.total, self.start_step, self.start_time = info["total_steps"], info["start_step"], time.perf_counter()
        if self.progress is not None:
            self.progress.start()  # a no-op when already started (the next stage or variant)
            self.task = self.progress.add_task("train", total=self.total, completed=self.start_step, stats="")

    def advanced(self, step: int) -> None:
        if self.progress is not None and self.task is not None:
            self.progress.update(self.task, completed=step)

    def stepped(self, row: dict[str, Any]) -> None:
        if self.progress is not None:
            stats = f"loss {row['loss']:.3f}  EPE {row['epe']:.2f}  lr {row['lr']:.1e}  {_rate(row['samples_per_s'])} samples/s"
            self.progress.update(self.task, completed=row["step"], stats=stats)
            return
        console.print(
            f"step {row['step']}/{self.total}  loss {row['loss']:.3f}  epe {row['epe']:.2f} px  lr {row['lr']:.1e}"
            f"  {_rate(row['samples_per_s'])} samples/s  eta {self._eta(row['step'])}",
            highlight=False,
        )

    def validated(self, row: dict[str, Any]) -> None:
        sets = "".join(f"\n  {label}: EPE {_fmt(m['epe'])}  bad-2 {_fmt(m['bad2'])} %" for label, m in row.get("sets", {}).items())
        mean = "mean " if sets else ""
        self.print(f"step {row['step']}: val {mean}EPE {_fmt(row['epe'])}  bad-2 {_fmt(row.get('bad2'))} %"
                   f"  bad-3 {_fmt(row['bad3'])} %{sets}")  # fmt: skip

    def note(self, text: str) -> None:
        (self.progress.console if self.progress is not None else err_console).print(f"[yellow]{escape(text)}[/]")

    def close(self) -> None:
        if self.progress is not None and self.progress.live.is_started:
            self.progress.stop()

    def _eta(self, step: int) -> str:
        """The time left at the pace of the steps this process ran so far, H:MM:SS."""
        done = step - self.start_step
        if done <= 0:
            return "–"
        left = (self.total - step) * (time.perf_counter() - self.start_time) / done
        return str(datetime.timedelta(seconds=round(left)))
