"""The prediction folder: what ``ninet infer`` writes and ``pointcloud`` / ``eval`` read back.

========================  ===================================================  ===========
``disp.npy``              (H, W) float32 disparity, pixels (left view)         always
``disp_kitti.png``        the same as a KITTI 16-bit PNG (value / 256, 0 =     always
                          invalid: d ≤ 0 or not finite)
``normals.npy``           (H, W, 3) float32 disparity-space unit normals       with normals
``confidence.npy``        (H, W) float32 confidence in (0, 1)                  with confidence
``disp.png``, ``…png``    pictures for people (:func:`ninet.viz.prediction_    as given
                          pictures`), passed in: io draws nothing
========================  ===================================================  ===========

>>> from ninet import viz
>>> write_prediction("out", prediction, pictures=viz.prediction_pictures(prediction))  # doctest: +SKIP
>>> read_prediction("out").disparity.shape                                           # doctest: +SKIP
(375, 1242)
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ninet.errors import ConfigError, DataError
from ninet.io.disparity_png import write_kitti_disparity
from ninet.io.image import write_image
from ninet.io.npy import map_problem, read_npy, write_npy
from ninet.io.pfm import read_pfm

#: the arrays of a prediction folder: file name → (Prediction field, channels: None for (H, W))
ARRAYS = {"disp.npy": ("disparity", None), "normals.npy": ("normals", 3), "confidence.npy": ("confidence", None)}


@dataclass
class Prediction:
    """One pair's outputs at the input's size.

    Attributes:
        disparity: (H, W) float32, pixels (left view).
        normals: (H, W, 3) float32 unit disparity-space normals of a true derivative (kernel gain 1,
            :func:`ninet.geometry.rescale_normals`), or None.
        confidence: (H, W) float32 in (0, 1), or None.
        seconds: wall time of the network call (pre/post-processing excluded); NaN when read from a folder.
    """

    disparity: np.ndarray
    normals: np.ndarray | None
    confidence: np.ndarray | None
    seconds: float


def write_prediction(
    out_dir: str | os.PathLike, prediction: Prediction, *, pictures: Mapping[str, np.ndarray] | None = None
) -> dict[str, Path]:
    """Write a prediction folder: ``disp.npy``, ``disp_kitti.png`` (uint16 ×256), ``normals.npy``,
    ``confidence.npy`` (those the prediction has) and each of ``pictures`` as PNG.

    Every file is replaced atomically; nothing else in ``out_dir`` is touched (it is created if needed).

    Args:
        out_dir: the folder.
        prediction: the arrays, shapes as :class:`Prediction` documents.
        pictures: file name (``"disp.png"``, ``"normals.png"``) → (H, W, 3) uint8 RGB, e.g.
            :func:`ninet.viz.prediction_pictures`; None writes none.

    Returns:
        File name → path written, in the order above (each picture after the array it shows).

    Raises:
        ConfigError: a picture name that is not a plain ``*.png`` file name.
        ShapeError: a picture that is not uint8 RGB.
        DataError: a file that cannot be written.
    """
    out = Path(out_dir)
    pictures = dict(pictures or {})
    for name in pictures:
        if Path(name).name != name or not name.lower().endswith(".png"):
            raise ConfigError(f"pictures: expected a plain '*.png' file name, got {name!r}")
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}

    def picture(name: str) -> None:
        if name in pictures:
            written[name] = write_image(out / name, pictures.pop(name))

    written["disp.npy"] = write_npy(out / "disp.npy", prediction.disparity)
    picture("disp.png")
    disparity = prediction.disparity
    written["disp_kitti.png"] = write_kitti_disparity(out / "disp_kitti.png", disparity, disparity > 0)
    if prediction.normals is not None:
        written["normals.npy"] = write_npy(out / "normals.npy", prediction.normals)
        picture("normals.png")
    if prediction.confidence is not None:
        written["confidence.npy"] = write_npy(out / "confidence.npy", prediction.confidence)
    for name in list(pictures):
        picture(name)
    return written


def _read_map(path: str | os.PathLike, what: str, channels: int | None) -> np.ndarray:
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        return read_npy(path, what, channels)
    if suffix == ".pfm":
        array = read_pfm(path)
        problem = map_problem(what, array.dtype, array.shape, channels)
        if problem:
            raise DataError(f"{path}: {problem}")
        return array
    raise DataError(f"{path}: unsupported {what} file extension {path.suffix or '(none)'!r}; supported: .npy, .pfm")


def read_normals(path: str | os.PathLike) -> np.ndarray:
    """Disparity-space normals from a ``.npy`` (header checked, :func:`~ninet.io.npy.read_npy`) or 3-channel ``.pfm``.

    Returns:
        (H, W, 3) float32, as stored.

    Raises:
        DataError: one line starting with the path: another extension, a shape other than (H, W, 3),
        a dtype other than float, or whatever the format's reader rejects.
    """
    return _read_map(path, "normals", 3)


def read_confidence(path: str | os.PathLike) -> np.ndarray:
    """A confidence map from a ``.npy`` (header checked) or 1-channel ``.pfm``.

    Returns:
        (H, W) float32, as stored.

    Raises:
        DataError: as :func:`read_normals`, for an (H, W) map.
    """
    return _read_map(path, "confidence", None)


def read_prediction(folder: str | os.PathLike) -> Prediction:
    """Read the folder :func:`write_prediction` wrote: ``disp.npy``, and ``normals.npy``, ``confidence.npy`` if there.

    Args:
        folder: a prediction folder (``ninet infer -o OUT``).

    Returns:
        The :class:`Prediction`: float32 arrays as stored (NaN kept), None for a missing optional
        file, ``seconds`` NaN (not stored).

    Raises:
        DataError: one line naming the file: no such folder, no ``disp.npy``, a ``.npy`` whose header
        declares another dtype or shape (disparity (H, W), normals (H, W, 3), confidence (H, W), float;
        object/pickled arrays refused), a truncated file, or maps whose H × W differ.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise DataError(f"{folder}: no such prediction folder" if not folder.exists() else f"{folder}: not a folder")
    if not (folder / "disp.npy").is_file():
        raise DataError(f"{folder}: not a prediction folder (no disp.npy; `ninet infer -o {folder}` writes one)")
    arrays: dict[str, np.ndarray | None] = {}
    for name, (field, channels) in ARRAYS.items():
        path = folder / name
        arrays[field] = read_npy(path, field, channels) if name == "disp.npy" or path.exists() else None
        if arrays[field] is not None and arrays[field].shape[:2] != arrays["disparity"].shape:
            h, w = arrays[field].shape[:2]
            height, width = arrays["disparity"].shape
            raise DataError(
                f"{path}: {w}×{h} but disp.npy beside it is {width}×{height} (W×H; they must be one size)"
            )
    return Prediction(arrays["disparity"], arrays["normals"], arrays["confidence"], float("nan"))
