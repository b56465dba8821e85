"""Generator and augmentation trials at equal budget, decided on the real validation sets (issue 16, item 4).

Each trial is one ``ninet adapt`` run from the same checkpoint, on the same proxies and synthetic mix, for
the same number of steps, with one change; the table compares each run's best mean validation bad-2
(the selection metric) with the baseline's. Runs that finished are read again, not rerun, so the script
resumes across sessions (``--out`` on a disk that survives, or run it in parts with ``--only``).

    python scripts/trials.py --from ninet/weights/default.safetensors --proxies PROXIES \\
        --fixtures ../shared/data --steps 100 --out /tmp/trials -o docs/trials.md

PROXIES: ``ninet proxies`` of the unlabelled folders (see the model card). Training needs the machine
alone: the trials run one after another.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

#: name → (what changes, extra ``ninet adapt`` arguments, extra synthetic-mix options)
TRIALS: dict[str, tuple[str, list[str], str]] = {
    "baseline": ("the default recipe (proxies, 30 % synthetic, photometric + smoothness)", [], ""),
    "objects": ("10–30 objects per synthetic scene (default 4–14)", [], "@objects=10:30"),
    "photos": ("photo textures on 90 % of the surfaces (default 60 %)", [], "@photo_fraction=0.9"),
    "range": ("a deeper disparity distribution: scenes reach 30–100 % of max_disp (default 12.5–100 %)", [], "@scene_disp=0.3:1.0"),
    "shading": ("more shading difference between the views (gain 0.15, bias 10, gamma 0.15)", [],
                "@gain_jitter=0.15@bias_jitter=10@gamma_jitter=0.15"),
    "colour": ("asymmetric colour jitter on every pair (default 20 %)", ["--augment", "asymmetric=1"], ""),
    "greyscale": ("random greyscale, 20 % of the pairs", ["--augment", "greyscale=0.2"], ""),
    "blur": ("Gaussian blur, 30 % of the views, sigma 0.3–1.0 px", ["--augment", "blur=0.3"], ""),
    "noise": ("sensor noise, std up to 4 grey levels", ["--augment", "noise=4"], ""),
    "jpeg": ("JPEG round trip, 30 % of the views, quality 40–95", ["--augment", "jpeg=0.3"], ""),
    "vertical": ("vertical misalignment of the right view, up to ±1 px", ["--augment", "vertical_shift=1"], ""),
    "domain-norm": ("domain-normalised correlation features (DSMNet)", ["--set", "correlation_norm=domain"], ""),
}


def adapt_args(args: argparse.Namespace, name: str) -> list[str]:
    """The ``ninet adapt`` command line of trial ``name``."""
    _, extra, synth_options = TRIALS[name]
    fixtures = Path(args.fixtures)
    return [
        "ninet", "adapt", "--from", str(args.from_), "--data", f"proxy:{args.proxies}",
        "--mix", f"synth@textures={fixtures / 'textures'}{synth_options}@0.3",
        "--val", f"middlebury:{fixtures / 'middlebury2005_2006'}", "--val", f"drivingstereo:{fixtures / 'drivingstereo'}",
        "--steps", str(args.steps), "--val-every", str(args.val_every), "--checkpoint-every", str(args.steps),
        "--precision", args.precision, "--seed", str(args.seed), "--out", str(args.out), "--name", name, *extra,
    ]  # fmt: skip


def read_run(run: Path) -> dict | None:
    """The best validation row (by mean bad-2) of a finished run, with its per-set numbers and speed; None if unfinished."""
    metrics = run / "metrics.jsonl"
    if not metrics.is_file() or not (run / "best.safetensors").is_file():
        return None
    rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    val = [r for r in rows if r.get("split") == "val" and r.get("bad2") is not None]
    config = json.loads((run / "config.json").read_text())["train"]
    if not val or val[-1]["step"] < config["steps"]:
        return None
    best = min(val, key=lambda r: r["bad2"])
    speeds = [r["samples_per_s"] for r in rows if r.get("samples_per_s")]
    return {"best": best, "last": val[-1], "speed": sorted(speeds)[len(speeds) // 2] if speeds else None}


def table(results: dict[str, dict], steps: int) -> str:
    """The markdown table: one row per trial, Δ against the baseline's best mean bad-2."""
    base = results.get("baseline")
    lines = [
        f"| trial | change | best step (of {steps}) | mean val bad-2 % | Δ vs baseline | mean val EPE px | Middlebury 2005/06 bad-2 / EPE | DrivingStereo bad-2 / EPE |",
        "|---|---|---:|---:|---:|---:|---|---|",
    ]
    for name, result in results.items():
        best = result["best"]
        sets = best.get("sets", {})
        cell = lambda label: (f"{sets[label]['bad2']:.1f} / {sets[label]['epe']:.2f}" if label in sets else "–")  # noqa: E731
        delta = f"{best['bad2'] - base['best']['bad2']:+.2f}" if base is not None and name != "baseline" else ""
        lines.append(
            f"| {name} | {TRIALS[name][0]} | {best['step']} | {best['bad2']:.2f} | {delta} | {best['epe']:.2f} |"
            f" {cell('middlebury2005_2006')} | {cell('drivingstereo')} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--from", dest="from_", required=True, help="the checkpoint every trial starts from")
    parser.add_argument("--proxies", required=True, help="ninet proxies folder of the unlabelled pairs")
    parser.add_argument("--fixtures", default="../shared/data")
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--val-every", type=int, default=50)
    parser.add_argument("--precision", default="auto")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/trials"))
    parser.add_argument("--only", nargs="*", choices=list(TRIALS), help="run only these trials (the table lists every finished one)")
    parser.add_argument("-o", "--output", type=Path, help="write the markdown table here")
    args = parser.parse_args(argv)
    for name in args.only or list(TRIALS):
        if read_run(args.out / name) is not None:
            print(f"{name}: finished before, read again", flush=True)
            continue
        started = time.perf_counter()
        run = args.out / name
        command = ["ninet", "adapt", "--resume", str(run)] if (run / "config.json").is_file() else adapt_args(args, name)
        print(f"{name}: {' '.join(command)}", flush=True)
        done = subprocess.run(command, stdout=subprocess.DEVNULL)
        if done.returncode != 0:
            print(f"{name}: ninet adapt exited {done.returncode}", file=sys.stderr)
            return done.returncode
        print(f"{name}: {time.perf_counter() - started:.0f} s", flush=True)
    results = {name: r for name in TRIALS if (r := read_run(args.out / name)) is not None}
    text = table(results, args.steps)
    print(text)
    if args.output is not None:
        args.output.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
