"""Bundle a training run's best checkpoint as the package's default model, with its model card.

    python scripts/bundle_default.py RUN_DIR --command CMD [--evaluation FILE] [--checkpoint CKPT --score JSON]

Writes ``ninet/weights/default.safetensors`` (fp16 storage, loads into float32) and
``ninet/weights/MODEL_CARD.md`` from the run's own ``config.json`` and ``metrics.jsonl``. ``--checkpoint``
bundles another checkpoint of the run's model instead of its ``best.safetensors`` (an ``ninet average`` of
it with other checkpoints), with ``--score`` its validation score (``scripts/trials.py``'s JSON: every pair).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

from ninet.checkpoint import export_checkpoint, read_metadata

WEIGHTS = Path(__file__).resolve().parents[1] / "ninet" / "weights"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path)
    parser.add_argument("--command", required=True, help="the exact ninet train command that produced the run")
    parser.add_argument("--evaluation", type=Path, help="a markdown file of fixture evaluations to include")
    parser.add_argument("--data-note", default=None, help="what the training data is, in words (default: the synthetic scenes)")
    parser.add_argument("--lineage", default="", help="what the run started from, in words")
    parser.add_argument("--checkpoint", type=Path, help="bundle this checkpoint (e.g. an average) instead of RUN/best.safetensors")
    parser.add_argument("--score", type=Path, help="with --checkpoint: its validation score (scripts/trials.py JSON)")
    parser.add_argument("--machine", default="the 2-core development VM (Intel Xeon, AVX-512, no AMX)", help="what the run ran on, in words")
    args = parser.parse_args()
    if (args.checkpoint is None) != (args.score is None):
        parser.error("--checkpoint and --score go together")
    source = args.checkpoint or args.run / "best.safetensors"
    config = json.loads((args.run / "config.json").read_text())
    rows = [json.loads(line) for line in (args.run / "metrics.jsonl").read_text().splitlines()]
    val = [r for r in rows if r.get("split") == "val"]
    select = config["train"].get("select", "epe")
    meta = read_metadata(source)
    if args.score is not None:  # the average's own score, on every validation pair
        score = json.loads(args.score.read_text())
        best = {"step": meta["step"], "epe": score["epe"], "bad2": score["bad2"], "sets": score["sets"]}
    else:
        best = next(r for r in val if r["step"] == meta["step"])
    wall = os.path.getmtime(args.run / "last.safetensors") - os.path.getmtime(args.run / "config.json")
    target = export_checkpoint(
        source,
        WEIGHTS / "default.safetensors",
        card={"command": args.command, "steps": meta["step"], "wall_time_s": round(wall), "held_out": best},
    )
    train = config["train"]
    lines = [
        "# ninet default model: lite arl-ndp (NINet, ¼ width)",
        "",
        f"- **Weights**: `ninet/weights/default.safetensors`, {target.stat().st_size / 1e6:.1f} MB (fp16 storage, runs in fp32/bf16).",
        f"- **Variant**: `{meta['variant']}`, width `{meta['config']['width']}`, max disparity {meta['config']['max_disp']} px,"
        " full config in the checkpoint header (`ninet info`).",
        f"- **Command**: `{args.command}`",
        f"- **Data**: `{train['data']}` — " + (args.data_note or "synthetic scenes rendered on the fly (exact disparity and normals), random"
        f" {train['crop'][0]}×{train['crop'][1]} crops; about 60 % of the surfaces textured with the photographs in"
        " `../shared/data/textures` (Kodak, scikit-image, Wikimedia Commons, Brodatz/USC-SIPI, DTD, BSD68, Set5/14,"
        " Urban100, Sun-Hays80; licences per file in its `mapping.csv`, several research-use only), the rest procedural."),
        *([f"- **Started from**: {args.lineage}"] if args.lineage else []),
        f"- **Schedule**: step {meta['step']} of {config['total_steps']}, chosen by the lowest mean validation {select}, batch"
        f" {train['batch_size']}, crop {train['crop'][0]}×{train['crop'][1]}, Adam lr {train['lr']:g}, ×{', ×'.join(f'{f:g}' for f in train['lr_factors'])}"
        f" from {', '.join(f'{m:g}' for m in train['milestones'])} of the run, {config['precision']} on {config['device']}.",
        f"- **Wall time**: {wall / 60:.0f} min on {args.machine}, {time.strftime('%Y-%m-%d')}.",
        f"- **Validation during training** ({', '.join(train['val']) or 'held-out synthetic scenes'}; at most"
        f" {train['val_count']} pairs each): mean EPE {best['epe']:.2f} px, bad-2 {best['bad2']:.1f} %"
        + (f", bad-3 {best['bad3']:.1f} %" if "bad3" in best else "")
        + (f" (step {best['step']})" if args.score is None else f" (the average of {_sources(meta)})") + "".join(f"; {label}: EPE {m['epe']:.2f} px, bad-2 {m['bad2']:.1f} %" for label, m in best.get("sets", {}).items()) + ".",
        "",
        "A short CPU run: far from the paper's accuracy; see the evaluation below for where it stands against SGBM.",
    ]
    if args.evaluation:
        lines += ["", args.evaluation.read_text().strip()]
    (WEIGHTS / "MODEL_CARD.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {target} and {WEIGHTS / 'MODEL_CARD.md'}")


def _sources(meta: dict) -> str:
    """``averaged_from`` in words: 'a.safetensors (step 0), best.safetensors (step 495)'."""
    return ", ".join(f"{Path(m['path']).name} (step {m['step']})" for m in meta.get("averaged_from", []))


if __name__ == "__main__":
    main()
