"""The paper's ablation (Table 1, with Table 3's bordered / occluded EPE) on equal budgets, as one resumable job.

Every variant is trained with the same data, steps, seed, width, crop and batch, then evaluated on
the same held-out set; each variant has its own run folder under ``out``, so an interrupted
ablation resumes the unfinished variants and a longer budget continues the finished ones.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

from ninet.errors import ConfigError

#: Table 1 of the paper, Scene Flow (EPE px, P1 %, P3 %), for the rows the specification quotes
PAPER_TABLE1: dict[str, tuple[float, float, float]] = {"baseline": (0.96, 12.65, 5.94), "arl-ndp": (0.51, 6.17, 3.53)}
RESULTS = "ablation.json"


@dataclass
class AblationPlan:
    """What every variant shares. ``val``: the held-out evaluation spec (default: held-out synthetic scenes)."""

    variants: tuple[str, ...]
    budget: int
    data: str = "synth"
    val: str | None = None
    val_count: int = 16
    seed: int = 0
    width: str = "lite"
    crop: tuple[int, int] = (192, 384)
    batch_size: int = 4
    precision: str = "auto"
    workers: int = 0
    out: str = "runs/ablation"
    #: lr milestones as fractions of the run (None: the paper's, scaled to the budget)
    milestones: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.budget, int) or self.budget < 1:
            raise ConfigError(f"--budget must be at least 1 step, got {self.budget}")
        if not self.variants:
            raise ConfigError("--variants: name at least one variant")
        if not isinstance(self.val_count, int) or self.val_count < 1:
            raise ConfigError(f"--val-count must be at least 1, got {self.val_count}")
        self.variants, self.crop = tuple(self.variants), tuple(self.crop)
        if self.milestones is not None:
            self.milestones = tuple(self.milestones)
        for name in self.variants:
            self.train_config(name)  # unknown names → the known ones; a bad crop, batch or schedule → its option

    def train_config(self, name: str):
        """The :class:`~ninet.train.config.TrainConfig` of variant ``name``'s run (``out/name``)."""
        from ninet.registry import get_config
        from ninet.train.config import TrainConfig

        return TrainConfig(
            model=get_config(name, width=self.width), data=self.data, steps=self.budget, batch_size=self.batch_size,
            crop=self.crop, seed=self.seed, precision=self.precision, workers=self.workers,
            val_every=max(1, self.budget // 4), checkpoint_every=max(1, min(100, self.budget // 4)),
            out=self.out, name=name, **({"milestones": self.milestones} if self.milestones else {}),
        )  # fmt: skip

    def check_runs(self) -> None:
        """Refuse, before anything is trained, an ``out`` that cannot be written, and a variant run folder
        that this plan cannot continue (another lr schedule, or already past ``budget``)."""
        from ninet.errors import CheckpointError
        from ninet.train.config import TrainConfig
        from ninet.train.manifest import CheckpointStore
        from ninet.train.run_dir import CONFIG, check_writable

        check_writable(Path(self.out), "--out ")
        for name in self.variants:
            folder = Path(self.out) / name
            if not (folder / CONFIG).is_file():
                check_writable(folder)
                continue
            saved = TrainConfig.load(folder / CONFIG)
            if self.milestones is not None and tuple(self.milestones) != tuple(saved.milestones):
                raise ConfigError(f"{folder}: trained with --milestones {','.join(map(str, saved.milestones))}; "
                                  "an ablation keeps one schedule (use a new --out)")  # fmt: skip
            try:
                newest = CheckpointStore(folder).newest()
            except CheckpointError:  # damaged: the resume itself says so
                newest = None
            if newest is not None and newest.step > self.budget:
                raise ConfigError(f"--budget {self.budget}: {folder} is already at step {newest.step}; the budget is each"
                                  f" variant's total length (give at least {newest.step}, or a new --out)")  # fmt: skip

    def schedule_text(self) -> str:
        """The lr schedule in words, as the table header states it."""
        from ninet.train.config import TrainConfig

        milestones = self.milestones or TrainConfig.milestones
        steps = "/".join(f"{m * 100:.0f}" for m in milestones)
        whose = "" if self.milestones else "the paper's milestones scaled to the budget: "
        return f"lr 1e-3, {whose}×0.4 / ×0.1 / ×0.04 from {steps} % of the steps"

    def eval_spec(self) -> str:
        """The held-out set: ``val`` or ``val_count`` synthetic scenes of the validation seed range at 2× the crop."""
        if self.val is not None:
            return self.val
        textures = next((p.split("=", 1)[1] for p in self.data.split("@") if p.startswith("textures=")), None)
        h, w = self.crop
        spec = f"synth:{self.val_count}@{max(h, 256)}x{max(w, 512)}@val"
        return spec + (f"@textures={textures}" if textures else "")


@dataclass
class AblationRow:
    """One variant's line of the table. Errors in px, P1/P3 in % of valid pixels."""

    variant: str
    paper_row: str
    normal_branch: bool
    attention: bool
    dynamic_filtering: bool
    propagation: str
    steps: int
    train_seconds: float
    epe: float | None
    p1: float | None
    p3: float | None
    border_epe: float | None
    occ_epe: float | None


def _train_variant(plan: AblationPlan, name: str, events: Any) -> tuple[Path, int, float]:
    """Train (or resume, or extend) ``name`` to ``plan.budget`` steps; returns (run folder, steps, seconds this call)."""
    from ninet.train import run
    from ninet.train.run_dir import CONFIG

    folder = Path(plan.out) / name
    start = time.perf_counter()
    job = folder if (folder / CONFIG).is_file() else plan.train_config(name)
    result = run(job, plan.budget, events=events, handle_signals=True)
    if result.status != "completed":
        raise InterruptedError(f"{name}: training {result.status} at step {result.step} ({result.message})")
    return result.run_dir, result.step, time.perf_counter() - start


def run_ablation(plan: AblationPlan, events: Any = None, on_variant: Callable[[str, int, int], None] | None = None) -> list[AblationRow]:
    """Train and evaluate every variant of ``plan``; rows in ``plan.variants`` order, also saved as ``out/ablation.json``.

    Every variant's run folder is checked first (:meth:`AblationPlan.check_runs`): nothing is
    trained when one of them cannot be continued.

    Evaluation uses each run's ``last.safetensors`` (the budget's end: equal steps for all) in fp32.
    """
    from ninet.eval import evaluate
    from ninet.registry import get_config

    plan.check_runs()
    out = Path(plan.out)
    out.mkdir(parents=True, exist_ok=True)
    previous = _load(out / RESULTS)
    rows: list[AblationRow] = []
    for i, name in enumerate(plan.variants):
        if on_variant is not None:
            on_variant(name, i, len(plan.variants))
        run, steps, seconds = _train_variant(plan, name, events)
        seconds += previous.get(name, {}).get("train_seconds", 0.0) if previous.get(name, {}).get("steps", 0) < steps else 0.0
        report = evaluate(plan.eval_spec(), run / "last.safetensors", precision="fp32").to_json()
        config = get_config(name, width=plan.width)
        rows.append(AblationRow(
            variant=name, paper_row=config.paper_row, normal_branch=config.normal_branch, attention=config.attention,
            dynamic_filtering=config.dynamic_filtering, propagation=config.propagation, steps=steps,
            train_seconds=round(seconds, 1), epe=report.get("epe"), p1=report.get("bad1"), p3=report.get("bad3"),
            border_epe=report.get("border_epe"), occ_epe=report.get("occ_epe"),
        ))  # fmt: skip
        _save(out / RESULTS, plan, rows, previous)
    return rows


def _load(path: Path) -> dict[str, dict[str, Any]]:
    if not path.is_file():
        return {}
    return {row["variant"]: row for row in json.loads(path.read_text()).get("rows", [])}


def _save(path: Path, plan: AblationPlan, rows: list[AblationRow], previous: dict[str, dict[str, Any]]) -> None:
    from ninet.io.files import write_bytes

    merged = {**previous, **{row.variant: asdict(row) for row in rows}}
    body = {"plan": asdict(plan), "eval_spec": plan.eval_spec(), "rows": list(merged.values())}
    write_bytes(path, json.dumps(body, indent=2).encode())


def _fmt(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def markdown_table(rows: list[AblationRow], plan: AblationPlan, command: str | None = None) -> str:
    """Table 1 (variant, modules, EPE, P1, P3) with Table 3's bordered and occluded EPE, next to the paper."""
    mark = lambda on: "✓" if on else "–"  # noqa: E731
    lines = [
        f"Budget: {plan.budget} steps per variant, batch {plan.batch_size}, crop {plan.crop[0]}×{plan.crop[1]}, "
        f"width {plan.width}, seed {plan.seed}, {plan.schedule_text()}, data `{plan.data}`; evaluated on `{plan.eval_spec()}` (fp32, each run's last checkpoint).",
        "",
        "| variant | paper row | normals | attention | dyn. filter | propagation | EPE px | P1 % | P3 % | border EPE | occ. EPE | train min | paper EPE / P1 / P3 (Scene Flow) |",
        "|---|---|:-:|:-:|:-:|:-:|---:|---:|---:|---:|---:|---:|---|",
    ]  # fmt: skip
    for r in rows:
        paper = PAPER_TABLE1.get(r.variant)
        paper_text = f"{paper[0]:.2f} / {paper[1]:.2f} / {paper[2]:.2f}" if paper else "not quoted in the spec"
        lines.append(
            f"| {r.variant} | {r.paper_row} | {mark(r.normal_branch)} | {mark(r.attention)} | {mark(r.dynamic_filtering)} | "
            f"{r.propagation if r.propagation != 'none' else '–'} | {_fmt(r.epe)} | {_fmt(r.p1, 2)} | {_fmt(r.p3, 2)} | "
            f"{_fmt(r.border_epe)} | {_fmt(r.occ_epe)} | {r.train_seconds / 60:.1f} | {paper_text} |"
        )
    lines += ["", *orderings(rows)]
    if command:
        lines += ["", f"Command: `{command}`"]
    return "\n".join(lines) + "\n"


def orderings(rows: list[AblationRow]) -> list[str]:
    """The paper's claims checked on these rows (EPE), stated whether or not they hold."""
    epe = {r.variant: r.epe for r in rows if r.epe is not None}
    claims = [
        ("R helps: r < baseline", "r", "baseline"),
        ("ARL helps: arl < r", "arl", "r"),
        ("NDP ≥ LDP: ndp ≤ ldp", "ndp", "ldp"),
        ("NDP ≥ LDP with ARL: arl-ndp ≤ arl-ldp", "arl-ndp", "arl-ldp"),
        ("the full network beats the baseline: arl-ndp < baseline", "arl-ndp", "baseline"),
    ]
    out = []
    for text, a, b in claims:
        if a in epe and b in epe:
            holds = epe[a] <= epe[b]
            out.append(f"- {text}: {'holds' if holds else 'does not hold'} ({epe[a]:.3f} vs {epe[b]:.3f} px)")
    return out
