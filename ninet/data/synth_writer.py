"""Write synthetic scenes to disk in the FlyingThings3D layout, so any stereo tool can read them.

``OUT/frames_cleanpass/TRAIN/A/SSSS/{left,right}/FFFF.png``, ``OUT/disparity/…/{left,right}/FFFF.pfm``,
plus ``OUT/normals/…/left/FFFF.pfm`` (3-channel unit normals) and ``OUT/occlusion/…/left/FFFF.png``
(255 = occluded), ten frames per sequence folder, and ``OUT/synth.json`` describing the run.
``sceneflow:OUT`` reads them back.
"""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path
from typing import Callable

import numpy as np

FRAMES_PER_SEQUENCE = 10


def frame_path(index: int, split: str = "TRAIN") -> Path:
    """Relative ``TRAIN/A/SSSS`` folder and ``FFFF`` stem of scene ``index``."""
    return Path(split) / "A" / f"{index // FRAMES_PER_SEQUENCE:04d}", f"{index % FRAMES_PER_SEQUENCE:04d}"


def write_synthetic(
    out: str | Path,
    count: int,
    height: int = 320,
    width: int = 640,
    seed: int = 0,
    textures: str | Path | None = None,
    split: str = "TRAIN",
    progress: Callable[[], None] | None = None,
) -> Path:
    """Render ``count`` scenes (seeds ``seed … seed + count − 1``) into ``out``. Returns ``out``."""
    from ninet import io
    from ninet.data.synthetic import SynthConfig, load_photos, render_scene

    out = Path(out)
    config = SynthConfig.for_size(height, width)
    photos = load_photos(textures) if textures else None
    for i in range(count):
        scene = render_scene(seed + i, config, photos)
        folder, stem = frame_path(i, split)
        for view, image, disparity in (("left", scene["left"], scene["disparity"]), ("right", scene["right"], scene["disparity_right"])):
            io.write_image(out / "frames_cleanpass" / folder / view / f"{stem}.png", image)
            io.write_pfm(out / "disparity" / folder / view / f"{stem}.pfm", disparity.astype(np.float32))
        io.write_pfm(out / "normals" / folder / "left" / f"{stem}.pfm", scene["normals"].astype(np.float32))
        io.write_image(out / "occlusion" / folder / "left" / f"{stem}.png", scene["occlusion"].astype(np.uint8) * 255)
        if progress:
            progress()
    manifest = {"generator": "ninet synth", "count": count, "seeds": [seed, seed + count - 1], "split": split,
                "textures": str(textures) if textures else None, "config": asdict(config)}  # fmt: skip
    (out / "synth.json").write_text(json.dumps(manifest, indent=2, default=str))
    return out
