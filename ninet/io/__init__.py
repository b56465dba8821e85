"""Stereo file formats: PFM, KITTI disparity PNGs, images, ``.npy`` maps, Middlebury/ETH3D and KITTI
calibration (→ :class:`ninet.geometry.Intrinsics`), and the prediction folder ``ninet infer`` writes.

Every reader raises :class:`ninet.errors.DataError` with a one-line message that starts with the
file's path (missing, empty, truncated, wrong format: an HTML page or a Git LFS pointer is named
as such), and checks sizes declared in a header against the real file before allocating.

>>> from ninet.io import read_disparity, read_image, read_calib
>>> disparity, valid = read_disparity("0006.pfm")   # float32 (H, W) px, bool (H, W)  # doctest: +SKIP
"""

from __future__ import annotations

import importlib

#: public name → the module that defines it; loaded on first use (PEP 562), so that importing one
#: module (``ninet.io.files`` for ``atomic_write``) does not load OpenCV and every reader
_EXPORTS = {
    "KittiCalib": "calib",
    "MiddleburyCalib": "calib",
    "read_calib": "calib",
    "read_intrinsics": "calib",
    "read_kitti_calib": "calib",
    "read_middlebury_calib": "calib",
    "read_disparity": "disparity",
    "read_kitti_disparity": "disparity_png",
    "write_kitti_disparity": "disparity_png",
    "read_image": "image",
    "read_scaled_disparity": "image",
    "write_image": "image",
    "read_pfm": "pfm",
    "write_pfm": "pfm",
    "Prediction": "prediction",
    "read_prediction": "prediction",
    "write_prediction": "prediction",
}


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'ninet.io' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"ninet.io.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])


__all__ = sorted(_EXPORTS)
