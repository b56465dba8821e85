"""KITTI fine-tuning as in the paper (§4.3): a mixed KITTI 2012+2015 stage, then one stage per dataset.

Each stage starts from the previous stage's best checkpoint, trains at a constant lr of 1e-5 on the
reproducible train split with sparse disparity and (where cached) pseudo normals, and validates on
the held-out split (D1-all, EPE). Stage folders: ``runs/<name>/<k>-<stage>/``.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from ninet.checkpoint import read_metadata
from ninet.errors import ConfigError
from ninet.train.config import TrainConfig
from ninet.train.events import Events
from ninet.train.run_dir import BEST, LAST
from ninet.train.trainer import TrainResult, train

#: model config fields that are not create_model overrides
_NOT_OVERRIDES = ("name", "paper_row", "description", "width", "max_disp")
FINETUNE_LR = 1e-5


@dataclass
class StageResult:
    stage: str
    result: TrainResult
    checkpoint: Path
    validation: dict[str, Any] | None


def stage_configs(checkpoint: str | Path, kitti2012: str | None, kitti2015: str | None, normals: str | None = None,
                  **train_values: Any) -> list[tuple[str, TrainConfig]]:  # fmt: skip
    """The stages for the given roots: mixed (when both are given), kitti2012, kitti2015."""
    if not kitti2012 and not kitti2015:
        raise ConfigError("finetune needs --kitti2012 PATH and/or --kitti2015 PATH")
    meta = read_metadata(checkpoint)
    model = meta["config"]
    suffix = f"@normals={normals}" if normals else ""
    specs = []
    if kitti2012 and kitti2015:
        specs.append(("mixed", f"kitti:{kitti2012},{kitti2015}{suffix}"))
    if kitti2012:
        specs.append(("kitti2012", f"kitti2012:{kitti2012}{suffix}"))
    if kitti2015:
        specs.append(("kitti2015", f"kitti2015:{kitti2015}{suffix}"))
    base = TrainConfig(
        variant=model["name"],
        width=model["width"],
        max_disp=model["max_disp"],
        model_overrides={k: v for k, v in model.items() if k not in _NOT_OVERRIDES},
        lr=FINETUNE_LR,
        milestones=(),
        lr_factors=(),
        **{"epochs": 200.0, "crop": (320, 768), "batch_size": 4, **{k: v for k, v in train_values.items() if v is not None}},
    )
    return [(stage, replace(base, data=spec, val=f"{spec}@val")) for stage, spec in specs]


def finetune(checkpoint: str | Path, kitti2012: str | None = None, kitti2015: str | None = None, out: str = "runs",
             name: str = "finetune", normals: str | None = None, events: Events | None = None,
             **train_values: Any) -> list[StageResult]:  # fmt: skip
    """Run every stage; each starts from the previous stage's best checkpoint (or its last, without validation)."""
    results: list[StageResult] = []
    start = str(checkpoint)
    for k, (stage, config) in enumerate(stage_configs(checkpoint, kitti2012, kitti2015, normals, **train_values), 1):
        config = replace(config, init_checkpoint=start, out=str(Path(out) / name), name=f"{k}-{stage}")
        result = train(config, events=events, handle_signals=True)
        best = result.run_dir / BEST
        chosen = best if best.exists() else result.run_dir / LAST
        results.append(StageResult(stage, result, chosen, result.last_validation))
        if result.status != "completed":
            break
        start = str(chosen)
    return results
