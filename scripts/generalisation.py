"""The generalisation report: a model vs SGBM on every real fixture, as ``docs/generalisation.md``.

    python scripts/generalisation.py [--checkpoint CKPT] [--fixtures ../shared/data] [-o docs/generalisation.md]

Every number is ``ninet eval`` (``ninet.eval.evaluate``) with ``--method network`` (fp32) and
``--method sgbm`` on the same pairs, the same ground truth and the same regions. Nothing from these
fixtures is used for training or model selection.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

#: (label, spec relative to the fixtures folder, metrics shown: (json key, header, digits))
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
]  # fmt: skip


def metric(report: dict, key: str) -> float | None:
    if key.startswith("noc_"):
        return report["regions"].get("noc", {}).get(key[4:])
    return report.get(key)


def main() -> None:
    from ninet.eval import evaluate
    from ninet.predict import default_checkpoint

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--checkpoint", type=Path, default=None)
    parser.add_argument("--fixtures", type=Path, default=Path(__file__).resolve().parents[2] / "shared" / "data")
    parser.add_argument("-o", "--output", type=Path, default=Path("docs/generalisation.md"))
    args = parser.parse_args()
    checkpoint = args.checkpoint or default_checkpoint()
    lines = [
        "# Generalisation: the default model vs SGBM on the real fixtures",
        "",
        f"Model: `{checkpoint if args.checkpoint else 'the bundled default (ninet/weights/default.safetensors)'}`, "
        "fp32, trained on synthetic scenes only; checkpoints were selected on held-out synthetic scenes, never on these pairs. "
        "SGBM: OpenCV semi-global matching (3-way, holes filled), searching the scene's ndisp or 192 px. "
        "Same pairs, ground truth and regions for both (`ninet eval`). Lower is better everywhere; **bold** = better of the two. "
        "`FIXTURES` is the fixtures folder (`../shared/data` beside the checkout; research licences, not in this repository).",
        "",
    ]
    wins, total = 0, 0
    for label, spec_template, metrics in FIXTURES:
        spec = spec_template.format(f=args.fixtures)
        net = evaluate(spec, checkpoint, method="network", precision="fp32").to_json()
        sgbm = evaluate(spec, method="sgbm").to_json()
        lines += [f"## {label}", "", f"`ninet eval '{spec_template.format(f='FIXTURES')}' --method network|sgbm` — {net['images']} pair(s)", ""]
        lines += ["| method | " + " | ".join(h for _, h, _ in metrics) + " |", "|---|" + "---:|" * len(metrics)]
        values = {name: [metric(r, k) for k, _, _ in metrics] for name, r in (("default model", net), ("SGBM", sgbm))}
        for name, row in values.items():
            other = values["SGBM" if name == "default model" else "default model"]
            cells = []
            for (key, _, digits), v, o in zip(metrics, row, other):
                text = "–" if v is None else f"{v:.{digits}f}"
                cells.append(f"**{text}**" if v is not None and o is not None and v < o else text)
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        for v, o in zip(values["default model"], values["SGBM"]):
            if v is not None and o is not None:
                wins, total = wins + (v < o), total + 1
        lines.append("")
        print(f"{label}: network {values['default model']} sgbm {values['SGBM']}", file=sys.stderr)
    lines += [f"The default model is better than SGBM on {wins} of {total} numbers above.", "",
              f"Command: `python scripts/generalisation.py{' --checkpoint ' + str(args.checkpoint) if args.checkpoint else ''}`", ""]
    args.output.parent.mkdir(parents=True, exist_ok=True)
    args.output.write_text("\n".join(lines))
    print(f"wrote {args.output}", file=sys.stderr)


if __name__ == "__main__":
    main()
