"""Can the refinement hold a correct disparity? The ground truth forced into one scale, every scale after it scored.

    python scripts/refinement_oracle.py [--checkpoint CKPT] [--fixtures ../shared/data] [--limit N] [-o FILE.md]

For each validation set and each forced scale k (none, 2, 1, 0), the disparity entering scale k is the
ground truth: its block means where a whole 2^k × 2^k block is known, the model's own estimate elsewhere
(:class:`ninet.train.teacher_forcing.TeacherForcing` at noise 0, the hook training uses). Each scale's
output d_s (bilinearly upsampled to full resolution) is then scored against the ground truth on the
evaluated pixels (valid, Middlebury's evaluated area, below the model's ``max_disp``). A refinement that
keeps and sharpens a correct input leaves the rows under a forced scale near 0 % bad-2; one that has
learnt a correction of the coarser scale's errors moves a correct input as far as a wrong one.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
#: the validation sets, (label, spec relative to the fixtures folder)
VALIDATION = [("Middlebury 2005/2006", "middlebury:{f}/middlebury2005_2006"), ("DrivingStereo", "drivingstereo:{f}/drivingstereo")]
#: the forced scales, None: the model as it runs
FORCED = (None, 2, 1, 0)


def forcing_at(scale: int | None, target: torch.Tensor, valid: torch.Tensor):
    """The ``entering`` hook forcing the exact ground truth into ``scale`` (None: no hook)."""
    from ninet.train.teacher_forcing import TeacherForcing

    if scale is None:
        return None
    forcing = TeacherForcing(target, valid, probability=1.0, noise=0.0)
    forcing.scales[:] = scale
    return forcing


def oracle(model, dataset, limit: int | None = None) -> dict[tuple[int | None, int], tuple[float, float]]:
    """``{(forced scale, s): (bad-2 %, EPE px) of d_s}`` over the dataset's evaluated pixels (pooled)."""
    from ninet.eval import MetricAccumulator
    from ninet.eval.run import evaluated_pixels

    sums = {(k, s): MetricAccumulator() for k in FORCED for s in range(4)}
    count = len(dataset) if limit is None else min(limit, len(dataset))
    with torch.inference_mode():
        for index in range(count):
            sample = dataset[index]
            target, valid = sample.disparity[None], evaluated_pixels(sample, model.config.max_disp)[None]
            for k in FORCED:
                out = model(sample.left[None], sample.right[None], forcing_at(k, target, valid))
                for s, d in enumerate(out.disparities):
                    full = torch.nn.functional.interpolate(d.float(), size=target.shape[-2:], mode="bilinear", align_corners=False)
                    sums[k, s].update(full, target, valid)
    totals = {key: acc.compute() for key, acc in sums.items()}
    return {key: (total["bad2"], total["epe"]) for key, total in totals.items()}


def table(results: dict[str, dict], label_pairs: dict[str, int]) -> str:
    """The markdown table: one row per (set, forced scale), bad-2 % / EPE px of d_3 … d_0."""
    lines = ["| set | ground truth enters | d_3 | d_2 | d_1 | d_0 |", "|---|---|---:|---:|---:|---:|"]
    for label, rows in results.items():
        for k in FORCED:
            where = "nowhere (the model as it runs)" if k is None else f"scale {k} (1/{2**k})"
            cells = " | ".join(f"{rows[k, s][0]:.1f} / {rows[k, s][1]:.2f}" for s in (3, 2, 1, 0))
            lines.append(f"| {label} ({label_pairs[label]} pairs) | {where} | {cells} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--checkpoint", help="a ninet checkpoint (default: the bundled model)")
    parser.add_argument("--fixtures", default=str(ROOT.parent / "shared" / "data"))
    parser.add_argument("--limit", type=int, help="at most this many pairs of each set")
    parser.add_argument("-o", "--output", type=Path, help="write the markdown table here")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import ninet
    from ninet.data.spec import NATURAL_SPLITS, open_dataset
    from ninet.predict import default_checkpoint

    model, _ = ninet.load_checkpoint(args.checkpoint or default_checkpoint())
    model.eval()
    results, pairs = {}, {}
    for label, template in VALIDATION:
        spec = template.format(f=args.fixtures)
        dataset = open_dataset(spec, NATURAL_SPLITS.get(spec.split(":")[0], "train"))
        results[label] = oracle(model, dataset, args.limit)
        pairs[label] = len(dataset) if args.limit is None else min(args.limit, len(dataset))
        print(label, "done", flush=True)
    text = table(results, pairs)
    if args.output:
        args.output.write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
