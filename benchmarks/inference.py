"""Inference latency, peak memory and % of measured peak for the zoo: one ``ninet bench --json`` process per row.

    python benchmarks/inference.py [--variants all] [--widths lite] [--precisions fp32,bf16]
                                   [--sizes 576x960] [--repeats 10] [--device cpu] [--json]

Each row runs in its own process, so its peak RSS is its own. Prints a markdown table per
(device, precision) and, with several sizes, the peak-memory ratio between consecutive sizes.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

from ninet.registry import list_variants


def bench_row(variant: str, width: str, precision: str, size: str, repeats: int, device: str) -> dict:
    cmd = [sys.executable, "-m", "ninet_cli.main", "bench", "--variant", variant, "--width", width, "--precision", precision,
           "--size", size, "--repeats", str(repeats), "--device", device, "--json"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        return {"variant": variant, "width": width, "precision": precision, "size": size, "error": done.stderr.strip()[-300:]}
    row = json.loads(done.stdout)
    row["command"] = "ninet " + " ".join(cmd[3:-1])
    return row


def table(rows: list[dict]) -> str:
    lines = ["| variant | width | size | weights | median ms | p25–p75 ms | pairs/s | peak RSS MB | added MB | GFLOP | GFLOP/s | % of peak |",
             "|---|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    for r in rows:
        if "error" in r:
            lines.append(f"| {r['variant']} | {r['width']} | {r['size']} | error: {r['error']} |||||||||")
            continue
        h, w = r["size"]
        lines.append(
            f"| {r['variant']} | {r['width']} | {h}×{w} | {r['weights']} | {r['median_s'] * 1e3:.0f} | "
            f"{r['p25_s'] * 1e3:.0f}–{r['p75_s'] * 1e3:.0f} | {r['pairs_per_s']:.2f} | {r['peak_mem_mb']:.0f} | "
            f"{r['activation_mem_mb']:.0f} | {r['model_gflops']:.1f} | {r['gflops']:.0f} | {r['percent_of_peak']:.1f} |"
        )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", default="all")
    parser.add_argument("--widths", default="lite")
    parser.add_argument("--precisions", default="fp32,bf16")
    parser.add_argument("--sizes", default="576x960")
    parser.add_argument("--repeats", type=int, default=10)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    variants = list_variants() if args.variants == "all" else args.variants.split(",")
    rows = [
        bench_row(v, w, p, s, args.repeats, args.device)
        for p in args.precisions.split(",") for w in args.widths.split(",") for s in args.sizes.split(",") for v in variants
    ]  # fmt: skip
    if args.json:
        print(json.dumps(rows, indent=2))
        return
    ok = [r for r in rows if "error" not in r]
    if ok:
        m = ok[0]["machine"]
        print(f"Machine: {m.get('gpu') or m.get('cpu')}, {m['cores']} cores, torch {m['torch']}; peak measured per row.\n")
    for precision in args.precisions.split(","):
        subset = [r for r in rows if r["precision"] == precision]
        peak = next((r["peak_gflops"] for r in subset if "peak_gflops" in r), float("nan"))
        print(f"### {args.device}, {precision} (measured peak ≈ {peak:.0f} GFLOP/s)\n\n{table(subset)}\n")
    sizes = args.sizes.split(",")
    for a, b in zip(sizes, sizes[1:]):
        for r1 in ok:
            for r2 in ok:
                same = all(r1[k] == r2[k] for k in ("variant", "width", "precision"))
                if same and r1["size"] == [int(x) for x in a.split("x")] and r2["size"] == [int(x) for x in b.split("x")]:
                    px = (r2["size"][0] * r2["size"][1]) / (r1["size"][0] * r1["size"][1])
                    print(f"{r1['variant']} {r1['width']} {r1['precision']}: {b} / {a} = {px:.2f}× pixels → peak RSS "
                          f"{r2['peak_mem_mb'] / r1['peak_mem_mb']:.2f}×, added {r2['activation_mem_mb'] / r1['activation_mem_mb']:.2f}×")


if __name__ == "__main__":
    main()
