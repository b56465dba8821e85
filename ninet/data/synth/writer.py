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

#: the largest scene ``ninet synth`` renders: the renderer holds ≈ 60 bytes per pixel of float planes
MAX_PIXELS = 16_000_000
BYTES_PER_PIXEL = 60

#: the folders a run writes, each with a ``TRAIN``/``TEST`` subtree
LAYERS = ("frames_cleanpass", "disparity", "normals", "occlusion")


def frame_path(index: int, split: str = "TRAIN") -> Path:
    """Relative ``TRAIN/A/SSSS`` folder and ``FFFF`` stem of scene ``index``."""
    return Path(split) / "A" / f"{index // FRAMES_PER_SEQUENCE:04d}", f"{index % FRAMES_PER_SEQUENCE:04d}"


def check_output(out: Path, height: int, width: int, split: str = "TRAIN", overwrite: bool = False) -> None:
    """Refuse, before anything is rendered, an output that cannot be written or would mix two runs.

    Raises:
        DataError: ``out`` is a file, lies under a file or an unwritable folder, already holds scenes
            (``synth.json`` or frames of ``split``) and ``overwrite`` is false, or the size is too large.
    """
    import os

    from ninet.errors import DataError

    if height * width > MAX_PIXELS:
        need = height * width * BYTES_PER_PIXEL / 2**30
        raise DataError(
            f"size {height}x{width}: {height * width / 1e6:.0f} Mpx per scene (≈ {need:.0f} GiB to render); "
            f"at most {MAX_PIXELS / 1e6:.0f} Mpx, e.g. 2160x3840"
        )
    if out.exists() and not out.is_dir():
        raise DataError(f"{out}: exists and is not a folder")
    existing = out / "synth.json"
    frames = out / "frames_cleanpass" / split
    if not overwrite and (existing.exists() or (frames.is_dir() and any(frames.iterdir()))):
        raise DataError(f"{out}: already holds synthetic scenes ({existing.name if existing.exists() else frames}); "
                        "choose another folder or pass --overwrite")  # fmt: skip
    parent = out
    while not parent.exists():
        parent = parent.parent
    if not parent.is_dir():
        raise DataError(f"{out}: {parent} is a file, not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise DataError(f"{out}: {parent} is not writable")


def write_synthetic(
    out: str | Path,
    count: int,
    height: int = 320,
    width: int = 640,
    seed: int = 0,
    textures: str | Path | None = None,
    split: str = "TRAIN",
    progress: Callable[[], None] | None = None,
    overwrite: bool = False,
) -> Path:
    """Render ``count`` scenes (seeds ``seed … seed + count − 1``) into ``out``. Returns ``out``.

    Raises:
        DataError: from :func:`check_output`, before anything is rendered.
    """
    from ninet import io
    from ninet.data.synth.scene import SynthConfig, load_photos, render_scene

    out = Path(out)
    check_output(out, height, width, split, overwrite)
    if overwrite:  # the run replaces the old one whole: no stale scenes of a larger earlier count
        import shutil

        for layer in LAYERS:
            shutil.rmtree(out / layer / split, ignore_errors=True)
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
