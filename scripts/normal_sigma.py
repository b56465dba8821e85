"""Choose ``disparity_normal_sigma`` on the validation sets: how close the output disparity's own normals come to the
ground truth's, for each σ of the Gaussian before the gradient (issue 16).

The checkpoint runs once on every validation pair (Middlebury 2005/2006, DrivingStereo) with the normals
option off; each σ then turns the same disparities into normals (:func:`ninet.disparity_normals.surface_normals`).
They are compared with the ground truth's normals at the gain ``normals.png`` shows (32,
:data:`ninet.config.NORMAL_DISPLAY_GAIN`): the median angle, and the share of pixels within 11.25° and 22.5°,
mean over the images of a set. The reference is the ground truth smoothed by a Gaussian of ``--gt-sigma`` px
over its valid pixels (``0``: as shipped) before the same gradient: Middlebury's ground truth comes in thirds of a
pixel, and at gain 32 the steps of a slanted surface turn its own normals into stripes. ``const`` is (0, 0, 1)
everywhere, what a normal branch that collapsed to one value scores.

    python scripts/normal_sigma.py --fixtures ../shared/data --sigmas 0,3,4,5,6,8,10 --gt-sigma 1,2
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from ninet.config import NORMAL_DISPLAY_GAIN
from ninet.disparity_normals import gaussian_smooth, normals_from_disparity, surface_normals
from ninet.eval import evaluate
from ninet.eval.angles import normal_angles

SETS = {"middlebury2005_2006": "middlebury:{}/middlebury2005_2006", "drivingstereo": "drivingstereo:{}/drivingstereo"}


def display_angles(pred: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """Degrees between two (1, 3, H, W) true-derivative normal maps, measured at the display gain:
    :func:`ninet.eval.angles.normal_angles` of maps declared at gain 1/G, which it scales by G before the angle."""
    return normal_angles(pred[0], target[0], 1.0 / NORMAL_DISPLAY_GAIN, 1.0 / NORMAL_DISPLAY_GAIN)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=None, help="default: the bundled model")
    parser.add_argument("--fixtures", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    parser.add_argument("--sigmas", default="0,3,4,5,6,8,10")
    parser.add_argument("--gt-sigma", default="1,2", help="the ground truth's own smoothing, px (several: one table each)")
    args = parser.parse_args()
    sigmas = [float(s) for s in args.sigmas.split(",")]
    gt_sigmas = [float(s) for s in args.gt_sigma.split(",")]
    pairs: dict[str, list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]]] = {}
    for name, spec in SETS.items():
        kept: list[tuple[torch.Tensor, torch.Tensor, torch.Tensor]] = []
        evaluate(spec.format(args.fixtures), args.checkpoint, overrides={"disparity_normal_sigma": 0.0},
                 observe=lambda sample, pred, evaluated, kept=kept: kept.append((pred, sample.disparity, evaluated)))  # fmt: skip
        pairs[name] = kept
    rows = [("const", None), *((f"σ = {s:g}", s) for s in sigmas)]
    for gt_sigma in gt_sigmas:
        print(f"\nground truth smoothed by σ = {gt_sigma:g} px; per set: median angle ° / % within 11.25° / within 22.5°\n")
        print("| normals | " + " | ".join(SETS) + " |\n|---|" + "---:|" * len(SETS))
        for label, sigma in rows:
            cells = []
            for kept in pairs.values():
                scores = []
                for pred, gt, evaluated in kept:
                    valid = evaluated[None].bool()
                    reference = gaussian_smooth(torch.where(valid, gt[None], torch.nan).double(), gt_sigma)
                    target, target_valid = normals_from_disparity(reference.nan_to_num(0.0), valid)
                    if sigma is None:
                        normals = torch.zeros_like(target)
                        normals[:, 2] = 1.0
                    else:
                        normals = surface_normals(pred[None].double(), sigma)
                    a = display_angles(normals, target)[target_valid[0, 0]]
                    scores.append((float(a.median()), float((a < 11.25).double().mean()), float((a < 22.5).double().mean())))
                m = np.mean(scores, axis=0)
                cells.append(f"{m[0]:.1f} / {100 * m[1]:.1f} / {100 * m[2]:.1f}")
            print(f"| {label} | " + " | ".join(cells) + " |", flush=True)


if __name__ == "__main__":
    main()
