"""Synthetic stereo generator speed: pairs per second at 320×640 (median over N scenes).

Runs procedural textures, then photo textures from ``../shared/data/textures`` (or ``--photos``)
when that folder exists. Photo loading is not timed.

    python benchmarks/synth_speed.py [-n 30] [--threads 2] [--photos DIR]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("-n", "--scenes", type=int, default=30, help="scenes per setting (default 30)")
    parser.add_argument("--threads", type=int, default=2, help="OpenCV / torch threads (default 2)")
    default_photos = ROOT.parent / "shared" / "data" / "textures"
    parser.add_argument("--photos", type=Path, default=default_photos, help="photo folder")
    parser.add_argument("--height", type=int, default=320)
    parser.add_argument("--width", type=int, default=640)
    args = parser.parse_args()

    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    import cv2
    import torch

    from ninet.data.synth.scene import SynthConfig, load_photos, render_scene

    cv2.setNumThreads(args.threads)
    torch.set_num_threads(args.threads)
    config = SynthConfig(height=args.height, width=args.width)

    settings: list[tuple[str, list | None]] = [("procedural", None)]
    if args.photos.is_dir():
        photos = load_photos(args.photos)
        settings.append((f"photos ({len(photos)}, photo_fraction {config.photo_fraction})", photos))
    else:
        print(f"no photo folder at {args.photos}: procedural only")

    print(f"{args.height}×{args.width}, {args.scenes} scenes per setting, {args.threads} thread(s)")
    for name, photos in settings:
        render_scene(10_000, config, photos)  # warm-up
        times = []
        for seed in range(args.scenes):
            start = time.perf_counter()
            render_scene(seed, config, photos)
            times.append(time.perf_counter() - start)
        median = statistics.median(times)
        print(f"{name}: {1 / median:.1f} pairs/s (median {median * 1e3:.1f} ms, max {max(times) * 1e3:.1f} ms)")


if __name__ == "__main__":
    main()
