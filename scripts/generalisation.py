"""The generalisation report: a model vs SGBM (and a previous model) on every real fixture, as ``docs/generalisation.md``.

    python scripts/generalisation.py [--checkpoint CKPT] [--previous CKPT] [--fixtures ../shared/data] [-o docs/generalisation.md]

Every number is ``ninet eval`` (``ninet.eval.evaluate``) with ``--method network`` (fp32) and
``--method sgbm`` on the same pairs, the same ground truth and the same regions. The validation sets
(``ninet.data.roles``) may have selected the checkpoint; the test sets never trained or selected anything.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

_BAD2_EPE = [("bad2", "bad-2 %", 2), ("epe", "EPE px", 3), ("d1", "D1 %", 2)]
#: the validation sets: (label, spec relative to the fixtures folder, metrics shown: (json key, header, digits))
VALIDATION = [
    ("Middlebury 2005/2006 (third size)", "middlebury:{f}/middlebury2005_2006", _BAD2_EPE),
    ("DrivingStereo", "drivingstereo:{f}/drivingstereo", _BAD2_EPE),
]
#: the test sets, report only
FIXTURES = [
    ("KITTI 2015 (frames with disp_occ)", "kitti2015:{f}/kitti2015@training",
     [("d1", "D1-all %", 2), ("epe", "EPE px", 3), ("bad2", "bad-2 %", 2)]),
    ("KITTI 2012", "kitti2012:{f}/kitti2012@training", [("d1", "D1-all %", 2), ("epe", "EPE px", 3), ("bad2", "bad-2 %", 2)]),
    ("FlyingThings3D TEST", "sceneflow:{f}/flyingthings3d", [("epe", "EPE px", 3), ("bad2", "bad-2 %", 2)]),
    ("Scene Flow flattened frame (occlusion mask)", "folder:{f}/sceneflow_flat",
     [("epe", "EPE px", 3), ("occ_epe", "occluded EPE px", 3), ("bad2", "bad-2 %", 2)]),
    ("Middlebury 2001/2003 (12 scenes)", "middlebury:{f}/middlebury2001_2003",
     [("bad1", "bad-1 %", 2), ("bad2", "bad-2 %", 2), ("epe", "EPE px", 3),
      ("noc_bad1", "noc bad-1 %", 2), ("noc_bad2", "noc bad-2 %", 2), ("noc_epe", "noc EPE px", 3)]),
    ("Middlebury 2014 trainingQ", "middlebury:{f}/middlebury2014/MiddEval3/trainingQ", _BAD2_EPE),
]  # fmt: skip


def metric(report: dict, key: str) -> float | None:
    if key.startswith("noc_"):
        return report["regions"].get("noc", {}).get(key[4:])
    return report.get(key)


def _section(lines: list[str], label: str, spec_template: str, metrics, models: dict, fixtures: Path) -> tuple[int, int]:
    """One table: each model and SGBM; **bold** = better than SGBM. Returns (model wins, comparisons)."""
    from ninet.eval import evaluate

    spec = spec_template.format(f=fixtures)
    rows = {name: evaluate(spec, path, method="network", precision="fp32").to_json() for name, path in models.items()}
    rows["SGBM"] = evaluate(spec, method="sgbm").to_json()
    images = rows["SGBM"]["images"]
    lines += [f"### {label}", "", f"`ninet eval '{spec_template.format(f='FIXTURES')}' --method network|sgbm` — {images} pair(s)", ""]
    lines += ["| method | " + " | ".join(h for _, h, _ in metrics) + " |", "|---|" + "---:|" * len(metrics)]
    sgbm = [metric(rows["SGBM"], k) for k, _, _ in metrics]
    wins = total = 0
    for name, report in rows.items():
        cells = []
        for (key, _, digits), o in zip(metrics, sgbm):
            v = metric(report, key)
            text = "–" if v is None else f"{v:.{digits}f}"
            better = name != "SGBM" and v is not None and o is not None and v < o
            cells.append(f"**{text}**" if better else text)
            if name == next(iter(models)) and v is not None and o is not None:
                wins, total = wins + better, total + 1
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
        print(f"{label}: {name} {[metric(report, k) for k, _, _ in metrics]}", file=sys.stderr)
    lines += ["", *_heads_table(rows), ""]
    return wins, total


def _heads_table(rows: dict) -> list[str]:
    """Does each method's confidence rank its errors, and do its normals vary (``ninet.eval.confidence``, ``normal_spread``)?"""
    f = lambda v, d=1: "–" if v is None else f"{v:.{d}f}"  # noqa: E731
    out = ["| method | confidence > 0.5: share % | bad-2 % above / below (ratio) | sparsification AUC % (oracle, none) | normal spread ° (GT) |",
           "|---|---:|---:|---:|---:|"]  # fmt: skip
    for name, report in rows.items():
        c, n = report.get("confidence"), report.get("normal_spread") or {}
        conf = ("–", "–", "–") if c is None else (
            f(c["high_share"]), f"{f(c['high_bad'])} / {f(c['low_bad'])} ({f(c['ratio'], 2)})",
            f"{f(c['auc'])} ({f(c['oracle_auc'])}, {f(c['bad'])})")  # fmt: skip
        out.append(f"| {name} | {conf[0]} | {conf[1]} | {conf[2]} | {f(n.get('pred'), 2)} ({f(n.get('gt'), 2)}) |")
    return out


def main() -> None:
    from ninet.predict import default_checkpoint

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--previous", type=Path, default=None, help="a previous model to show beside it")
    parser.add_argument("--fixtures", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    parser.add_argument("-o", "--output", type=Path, default=Path("docs/generalisation.md"))
    args = parser.parse_args()
    checkpoint = args.checkpoint or default_checkpoint()
    models = {"default model": checkpoint, **({"previous model": args.previous} if args.previous else {})}
    lines = [
        "# Generalisation: the default model vs SGBM on the real fixtures",
        "",
        f"Model: `{checkpoint if args.checkpoint else 'the bundled default (ninet/weights/default.safetensors)'}`, fp32"
        + (f"; previous model: `{args.previous}`" if args.previous else "") + ". "
        "SGBM: OpenCV semi-global matching (3-way, holes filled), searching the scene's ndisp or 192 px. "
        "Same pairs, ground truth and regions for every method (`ninet eval`). Lower is better everywhere; **bold** = better than SGBM. "
        "`FIXTURES` is the fixtures folder (`../shared/data` beside the checkout; research licences, not in this repository). "
        "The validation sets may select checkpoints; the test sets are report only (`ninet.data.roles`). "
        "Under each table, the other two outputs: whether the confidence ranks the errors (share of pixels above 0.5, "
        "bad-2 above and below, the sparsification AUC with the oracle's and that of no ranking; SGBM's confidence is 1 "
        "where it matched, 0 where a hole was filled; `ninet.eval.confidence`) and the normal spread (median angle to "
        "the image's mean normal, mean over images, at the gain normals.png shows (32, the authors' kernel); the ground "
        "truth's in brackets where the set has it; a constant normal map spreads 0°).",
        "",
    ]
    wins, total = 0, 0
    for heading, sets in (("Validation sets", VALIDATION), ("Test sets (report only)", FIXTURES)):
        lines += [f"## {heading}", ""]
        for label, spec_template, metrics in sets:
            w, t = _section(lines, label, spec_template, metrics, models, args.fixtures)
            if heading.startswith("Test"):
                wins, total = wins + w, total + t
    lines += [f"The default model is better than SGBM on {wins} of {total} test-set numbers above.", "",
              f"Command: `python scripts/generalisation.py{' --checkpoint ' + str(args.checkpoint) if args.checkpoint else ''}"
              f"{' --previous ' + str(args.previous) if args.previous else ''}`", ""]
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text("\n".join(lines))
    print(f"wrote {args.output}", file=sys.stderr)


if __name__ == "__main__":
    main()
