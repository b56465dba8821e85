"""KITTI fine-tuning as in the paper (§4.3): a mixed KITTI 2012+2015 stage, then one stage per dataset.

Each stage starts from the previous stage's best checkpoint, trains at a constant lr of 1e-5 on the
reproducible train split with sparse disparity and (where cached) pseudo normals, and validates on
the held-out split (D1-all, EPE). Stage folders: ``runs/<name>/<k>-<stage>/``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ninet.errors import ConfigError
from ninet.train.config import TrainConfig
from ninet.train.events import Events
from ninet.train.run_dir import BEST, LAST, check_writable

if TYPE_CHECKING:
    from ninet.train.trainer import TrainResult

FINETUNE_LR = 1e-5
#: each stage's length, crop and batch unless given (the paper's 200 epochs)
FINETUNE_DEFAULTS: dict[str, Any] = {"epochs": 200.0, "crop": (320, 768), "batch_size": 4}


@dataclass
class StageResult:
    stage: str
    result: TrainResult
    checkpoint: Path
    validation: dict[str, Any] | None


def stage_configs(checkpoint: str | Path, kitti2012: str | None, kitti2015: str | None, normals: str | None = None,
                  **train_values: Any) -> list[tuple[str, TrainConfig]]:  # fmt: skip
    """The stages for the given roots: mixed (when both are given), kitti2012, kitti2015; each trains the
    network ``checkpoint`` describes (its config whole)."""
    from ninet.checkpoint import read_config

    if not kitti2012 and not kitti2015:
        raise ConfigError("finetune needs --kitti2012 PATH and/or --kitti2015 PATH")
    model = read_config(checkpoint)
    suffix = f"@normals={normals}" if normals else ""
    specs = []
    if kitti2012 and kitti2015:
        specs.append(("mixed", f"kitti:{kitti2012},{kitti2015}{suffix}"))
    if kitti2012:
        specs.append(("kitti2012", f"kitti2012:{kitti2012}{suffix}"))
    if kitti2015:
        specs.append(("kitti2015", f"kitti2015:{kitti2015}{suffix}"))
    base = TrainConfig(
        model=model,
        lr=FINETUNE_LR,
        milestones=(),
        lr_factors=(),
        **{**FINETUNE_DEFAULTS, **{k: v for k, v in train_values.items() if v is not None}},
    )
    return [(stage, replace(base, data=spec, val=f"{spec}@val")) for stage, spec in specs]


def finetune(checkpoint: str | Path, kitti2012: str | None = None, kitti2015: str | None = None, out: str = "runs",
             name: str = "finetune", normals: str | None = None, events: Events | None = None,
             **train_values: Any) -> list[StageResult]:  # fmt: skip
    """Run every stage; each starts from the previous stage's best checkpoint (or its last, without validation).

    Every stage's config and the output folder are checked before the first stage starts.
    """
    from ninet.train.job import run

    results: list[StageResult] = []
    start = str(checkpoint)
    stages = stage_configs(checkpoint, kitti2012, kitti2015, normals, **train_values)
    check_writable(Path(out), "--out ")
    check_writable(Path(out) / name, "--name ")
    for k, (stage, config) in enumerate(stages, 1):
        config = replace(config, init_checkpoint=start, out=str(Path(out) / name), name=f"{k}-{stage}")
        result = run(config, events=events, handle_signals=True)
        best = result.run_dir / BEST
        chosen = best if best.exists() else result.run_dir / LAST
        results.append(StageResult(stage, result, chosen, result.last_validation))
        if result.status != "completed":
            break
        start = str(chosen)
    return results
