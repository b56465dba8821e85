"""Stereo file formats: PFM, KITTI disparity PNGs, images, Middlebury/ETH3D and KITTI calibration.

Every reader raises :class:`ninet.errors.DataError` with a one-line message that starts with the
file's path (missing, empty, truncated, wrong format: an HTML page or a Git LFS pointer is named
as such), and checks sizes declared in a header against the real file before allocating.

>>> from ninet.io import read_disparity, read_image, read_calib
>>> disparity, valid = read_disparity("0006.pfm")   # float32 (H, W) px, bool (H, W)  # doctest: +SKIP
"""

from ninet.io.calib import KittiCalib, MiddleburyCalib, read_calib, read_kitti_calib, read_middlebury_calib
from ninet.io.disparity import read_disparity
from ninet.io.disparity_png import read_kitti_disparity, write_kitti_disparity
from ninet.io.image import read_image, read_scaled_disparity, write_image
from ninet.io.pfm import read_pfm, write_pfm

__all__ = [
    "KittiCalib",
    "MiddleburyCalib",
    "read_calib",
    "read_disparity",
    "read_image",
    "read_kitti_calib",
    "read_kitti_disparity",
    "read_middlebury_calib",
    "read_pfm",
    "read_scaled_disparity",
    "write_image",
    "write_kitti_disparity",
    "write_pfm",
]
