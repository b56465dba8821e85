"""Generator and augmentation trials at equal budget, decided on the real validation sets (issue 16, item 4).

Each trial is one ``ninet adapt`` run from the same checkpoint, on the same proxies and synthetic mix, for
the same number of steps, with one change. Its last checkpoint (equal budget: no selection among a
trial's own validations) is then measured on the whole validation sets (Middlebury 2005/2006 and
DrivingStereo, every pair), and the table compares each trial's mean bad-2 with the baseline's. One row
repeats the baseline with another seed: the spread between the two is the noise floor a change has to
clear. Runs that finished (and their scores) are read again, not rerun, so the script resumes across
sessions (``--out`` on a disk that survives, or run it in parts with ``--only``).

    python scripts/trials.py --from ninet/weights/default.safetensors --proxies PROXIES \\
        --fixtures ../shared/data --steps 50 --out /tmp/trials -o docs/trials.md

PROXIES: ``ninet proxies`` of the unlabelled folders (see the model card). Training needs the machine
alone: the trials run one after another.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import time
from pathlib import Path

#: name → (what changes, extra ``ninet adapt`` arguments, extra synthetic-mix options)
TRIALS: dict[str, tuple[str, list[str], str]] = {
    "baseline": ("the default recipe (proxies, 30 % synthetic, photometric + smoothness)", [], ""),
    "baseline-seed1": ("the baseline again with seed 1 (the noise floor)", ["--seed", "1"], ""),
    "ndp-floor": ("Eq. 5 with the floor max(1, Σ|a c|) instead of the checkpoint's literal max(ε, Σ|a c|)",
                  ["--set", "affinity_normalisation=nlspn"], ""),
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
    "freeze-bn": ("BatchNorm running statistics kept as the checkpoint brought them (batch-2 crops move them)",
                  ["--freeze-bn"], ""),
    "warmup-20": ("a linear lr warm-up over the first 20 of the 50 steps", ["--warmup", "20"], ""),
    "lr-5e-5": ("base learning rate 5e-5 instead of 2e-4 (same milestones)", ["--lr", "5e-5"], ""),
    "huber-0.25": ("SmoothL1 β 0.25 instead of 1: sub-pixel errors pulled on harder (for bad-2)",
                   ["--loss", "smooth_l1_beta=0.25"], ""),
    "photometric-3": ("photometric weight 3 instead of 1: more of the dense, sub-pixel warp signal",
                      ["--loss", "photometric=3"], ""),
    "mix-0.1": ("10 % synthetic pairs in each epoch instead of 30 %: more of the real proxies", [], ""),
    "mix-0.6": ("60 % synthetic pairs in each epoch instead of 30 %: more exact ground truth", [], ""),
    "mix-0.1-seed1": ("mix-0.1 again with seed 1 (is its gain past the noise floor?)", ["--seed", "1"], ""),
    "combined": ("lr 5e-5, blur on 30 % of the views and 10 % synthetic pairs: the three gains together",
                 ["--lr", "5e-5", "--augment", "blur=0.3"], ""),
}
#: the share of synthetic pairs in each epoch (``--mix synth…@FRACTION``): :data:`MIX_FRACTION` unless a trial changes it
MIX_FRACTION = 0.3
TRIAL_MIX = {"mix-0.1": 0.1, "mix-0.6": 0.6, "mix-0.1-seed1": 0.1, "combined": 0.1}

#: label → spec (under ``--fixtures``) of the validation sets every trial is scored on
VALIDATION = {"middlebury2005_2006": "middlebury:{}/middlebury2005_2006", "drivingstereo": "drivingstereo:{}/drivingstereo"}


def adapt_args(args: argparse.Namespace, name: str) -> list[str]:
    """The ``ninet adapt`` command line of trial ``name``."""
    _, extra, synth_options = TRIALS[name]
    fixtures = Path(args.fixtures)
    seed = [] if "--seed" in extra else ["--seed", str(args.seed)]
    return [
        "ninet", "adapt", "--from", str(args.from_), "--data", f"proxy:{args.proxies}",
        "--mix", f"synth@textures={fixtures / 'textures'}{synth_options}@{TRIAL_MIX.get(name, MIX_FRACTION)}",
        "--val", f"middlebury:{fixtures / 'middlebury2005_2006'}", "--val", f"drivingstereo:{fixtures / 'drivingstereo'}",
        "--steps", str(args.steps), "--val-every", str(args.val_every), "--checkpoint-every", str(args.steps),
        "--precision", args.precision, *seed, "--out", str(args.out), "--name", name, *extra,
    ]  # fmt: skip


def read_run(run: Path) -> dict | None:
    """A finished run's in-run validations (its best row by mean bad-2, its last) and median speed; None if unfinished."""
    metrics = run / "metrics.jsonl"
    if not metrics.is_file() or not (run / "last.safetensors").is_file():
        return None
    rows = [json.loads(line) for line in metrics.read_text().splitlines() if line.strip()]
    val = [r for r in rows if r.get("split") == "val" and r.get("bad2") is not None]
    config = json.loads((run / "config.json").read_text())["train"]
    if not val or val[-1]["step"] < config["steps"]:
        return None
    best = min(val, key=lambda r: r["bad2"])
    speeds = [r["samples_per_s"] for r in rows if r.get("samples_per_s")]
    return {"best": best, "last": val[-1], "speed": sorted(speeds)[len(speeds) // 2] if speeds else None}


def mean_of_sets(sets: dict[str, dict]) -> dict:
    """``{"bad2", "epe", "sets"}``: the unweighted mean over the validation sets (the selection metric of ``ninet train``)."""
    return {key: sum(v[key] for v in sets.values()) / len(sets) for key in ("bad2", "epe")} | {"sets": sets}


def score(checkpoint: Path, fixtures: Path, cached: Path, evaluate=None) -> dict:
    """``checkpoint`` on every pair of the validation sets, cached in ``cached`` (JSON) and read from it
    again while the checkpoint file is the one scored (same path, size and modification time)."""
    stat = Path(checkpoint).stat()
    stamp = {"checkpoint": str(checkpoint), "size": stat.st_size, "mtime_ns": stat.st_mtime_ns}
    if cached.is_file():
        result = json.loads(cached.read_text())
        if result.get("scored") == stamp:
            return result
    if evaluate is None:
        from ninet.eval import evaluate
    sets = {}
    for label, spec in VALIDATION.items():
        report = evaluate(spec.format(fixtures), checkpoint, method="network", precision="fp32").to_json()
        sets[label] = {"bad2": report["bad2"], "epe": report["epe"], "pairs": report["images"]}
    result = mean_of_sets(sets) | {"scored": stamp}
    cached.write_text(json.dumps(result, indent=1))
    return result


def table(scores: dict[str, dict], runs: dict[str, dict], steps: int, start: dict | None = None) -> str:
    """The markdown table: one row per trial, Δ against the baseline's mean bad-2 (every validation pair, last step)."""
    base = scores.get("baseline")
    pairs = " + ".join(str(v["pairs"]) for v in next(iter(scores.values()))["sets"].values()) if scores else "0"
    lines = [
        f"| trial | change | mean val bad-2 % ({pairs} pairs, step {steps}) | Δ vs baseline | mean val EPE px |"
        " Middlebury 2005/06 bad-2 / EPE | DrivingStereo bad-2 / EPE | in-run validation (8 + 8 pairs): step, bad-2 |",
        "|---|---|---:|---:|---:|---|---|---|",
    ]
    cell = lambda result, label: f"{result['sets'][label]['bad2']:.1f} / {result['sets'][label]['epe']:.2f}"  # noqa: E731
    if start is not None:
        sets = " | ".join(cell(start, label) for label in VALIDATION)
        lines.append(f"| (start) | the checkpoint every trial starts from | {start['bad2']:.2f} | | {start['epe']:.2f} | {sets} | |")
    for name, result in scores.items():
        delta = f"{result['bad2'] - base['bad2']:+.2f}" if base is not None and name != "baseline" else ""
        sets = " | ".join(cell(result, label) for label in VALIDATION)
        best = runs[name]["best"]
        change = TRIALS[name][0].replace("|", "\\|")  # a | of its own would split the row
        lines.append(
            f"| {name} | {change} | {result['bad2']:.2f} | {delta} | {result['epe']:.2f} | {sets} |"
            f" {best['step']}, {best['bad2']:.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--from", dest="from_", required=True, help="the checkpoint every trial starts from")
    parser.add_argument("--proxies", required=True, help="ninet proxies folder of the unlabelled pairs")
    parser.add_argument("--fixtures", default="../shared/data")
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--val-every", type=int, default=50)
    parser.add_argument("--precision", default="auto")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("runs/trials"))
    parser.add_argument("--only", nargs="*", choices=list(TRIALS), help="run only these trials (the table lists every finished one)")
    parser.add_argument("-o", "--output", type=Path, help="write the markdown table here")
    args = parser.parse_args(argv)
    fixtures = Path(args.fixtures)
    for name in args.only or list(TRIALS):
        if read_run(args.out / name) is not None:
            print(f"{name}: finished before, read again", flush=True)
            continue
        started = time.perf_counter()
        run = args.out / name
        command = ["ninet", "adapt", "--resume", str(run)] if (run / "config.json").is_file() else adapt_args(args, name)
        print(f"{name}: {' '.join(command)}", flush=True)
        # the ninet beside this interpreter when the environment is not activated
        ninet = shutil.which("ninet") or str(Path(sys.executable).parent / "ninet")
        done = subprocess.run([ninet, *command[1:]], stdout=subprocess.DEVNULL)
        if done.returncode != 0:
            print(f"{name}: ninet adapt exited {done.returncode}", file=sys.stderr)
            return done.returncode
        score(run / "last.safetensors", fixtures, run / "validation.json")
        print(f"{name}: {time.perf_counter() - started:.0f} s with its validation", flush=True)
    runs = {name: r for name in TRIALS if (r := read_run(args.out / name)) is not None}
    scores = {name: score(args.out / name / "last.safetensors", fixtures, args.out / name / "validation.json") for name in runs}
    start = score(Path(args.from_), fixtures, args.out / "start-validation.json")
    text = table(scores, runs, args.steps, start)
    print(text)
    if args.output is not None:
        args.output.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
