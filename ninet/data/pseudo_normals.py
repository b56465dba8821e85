"""KITTI pseudo normals (spec §5, paper §4.2): dense teacher disparity fused with sparse ground truth; the cache.

The fusion and the cache's reader and writer live here; the job that runs a teacher over a dataset
is :func:`ninet.pseudo_labels.compute_pseudo_normals`.

N_pseudo: normals of a dense teacher disparity (SGBM with holes filled, or a ninet checkpoint).
N_sparse: normals of the sparse ground truth where all 8 neighbours have ground truth (mask M).
N_gt = N_pseudo · (1 − M) + N_sparse · M; E_index = pixels where |pseudo − GT| > 1 px.
Loss weights: 1.5 on M, 1.0 off M on E_index, 0.5 elsewhere.
"""

from __future__ import annotations

import zipfile
import zlib
from pathlib import Path
from tokenize import TokenError
from typing import Any

import numpy as np

from ninet.errors import DataError

WEIGHT_SPARSE, WEIGHT_ERROR, WEIGHT_REST = 1.5, 1.0, 0.5
CACHE_VERSION = 1


def fuse_pseudo_normals(pseudo: np.ndarray, sparse: np.ndarray, sparse_valid: np.ndarray, threshold: float = 1.0) -> dict[str, np.ndarray]:
    """Fuse a dense teacher disparity with sparse ground truth into normal ground truth and weights.

    Args:
        pseudo: (H, W) float32 dense teacher disparity, pixels.
        sparse: (H, W) float32 ground-truth disparity, 0 where unknown.
        sparse_valid: (H, W) bool.
        threshold: |pseudo − GT| above which a pixel joins E_index (px).

    Returns:
        ``normals`` (H, W, 3) float32 unit, ``normal_valid`` (H, W) bool, ``normal_weight`` (H, W) float32,
        ``sparse_mask`` M and ``error_index`` E_index (H, W) bool.
    """
    from ninet.data.normals import normals_from_disparity_np

    n_pseudo, pseudo_ok = normals_from_disparity_np(pseudo.astype(np.float32), np.isfinite(pseudo) & (pseudo > 0))
    n_sparse, sparse_mask = normals_from_disparity_np(sparse.astype(np.float32), sparse_valid)
    normals = np.where(sparse_mask[..., None], n_sparse, n_pseudo)
    error_index = sparse_valid & (np.abs(pseudo - sparse) > threshold)
    weight = np.where(sparse_mask, WEIGHT_SPARSE, np.where(error_index, WEIGHT_ERROR, WEIGHT_REST)).astype(np.float32)
    valid = sparse_mask | pseudo_ok
    return {
        "normals": normals.astype(np.float32),
        "normal_valid": valid,
        "normal_weight": np.where(valid, weight, 0).astype(np.float32),
        "sparse_mask": sparse_mask,
        "error_index": error_index,
    }


def write_pseudo_normals(path: Path, fused: dict[str, np.ndarray], teacher: str) -> None:
    """Cache one frame's fused normals (float16) and weights as a compressed .npz, atomically."""
    import io as stdio

    from ninet.io.files import write_bytes

    buffer = stdio.BytesIO()
    np.savez_compressed(
        buffer,
        normals=fused["normals"].astype(np.float16),
        normal_weight=fused["normal_weight"].astype(np.float16),
        teacher=np.array(teacher),
        version=np.array(CACHE_VERSION),
    )
    write_bytes(path, buffer.getvalue())


def read_pseudo_normals(path: Path, size: tuple[int, int]) -> dict[str, Any]:
    """Read a cached frame: ``normals`` (H, W, 3), ``normal_valid`` (H, W), ``normal_weight`` (H, W)."""
    expected = {"normals": (*size, 3), "normal_weight": tuple(size)}
    try:
        with zipfile.ZipFile(path) as archive:
            for name, shape in expected.items():  # the .npy headers first: shapes are checked before allocating
                with archive.open(f"{name}.npy") as member:
                    version = np.lib.format.read_magic(member)
                    if version == (1, 0):
                        declared, _, dtype = np.lib.format.read_array_header_1_0(member)
                    else:
                        declared, _, dtype = np.lib.format.read_array_header_2_0(member)
                if declared != shape or dtype.kind != "f":
                    raise DataError(
                        f"{path}: pseudo normals are {dtype} {declared}, the images need {shape}; "
                        "recompute with ninet pseudo-normals"
                    )
        with np.load(path, allow_pickle=False) as data:
            normals = data["normals"].astype(np.float32)
            weight = data["normal_weight"].astype(np.float32)
    except (OSError, ValueError, KeyError, EOFError, SyntaxError, RecursionError, TokenError, zipfile.BadZipFile,
            zlib.error) as exc:  # fmt: skip
        raise DataError(f"{path}: unreadable pseudo-normal cache ({exc}); recompute with ninet pseudo-normals") from None
    return {"normals": normals, "normal_valid": weight > 0, "normal_weight": weight}
