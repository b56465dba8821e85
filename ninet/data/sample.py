"""The one sample type every dataset yields, and its batch collation."""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np
import torch


@dataclass
class StereoSample:
    """One rectified pair with whatever ground truth its dataset has.

    Attributes:
        left, right: (3, H, W) float32 RGB in [0, 1].
        disparity: (1, H, W) float32 left-view disparity in pixels; 0 where unknown.
        valid: (1, H, W) bool, where ``disparity`` is ground truth.
        normals: (3, H, W) float32 unit disparity-space normals (spec §5); 0 where unknown.
        normal_valid: (1, H, W) bool.
        normal_weight: (1, H, W) float32 per-pixel normal-loss weight (1 where valid; KITTI pseudo
            normals use 1.5 / 1.0 / 0.5, spec §5); 0 where unknown.
        occlusion: (1, H, W) bool, True where the left pixel is not visible in the right view.
        occlusion_source: where ``occlusion`` came from (:data:`ninet.data.occlusion.SOURCES`): "dataset"
            (the dataset's own mask), "kitti-noc", "lr-right-gt", "lr-left-gt" (derived), or "none"
            (unknown: all False). :attr:`has_occlusion` is whether it is known.
        masks: extra named (1, H, W) bool masks (e.g. Middlebury v2 ``nonocc``/``all``/``disc``).
        meta: dataset name, split, index, source paths, …
    """

    left: torch.Tensor
    right: torch.Tensor
    disparity: torch.Tensor
    valid: torch.Tensor
    normals: torch.Tensor
    normal_valid: torch.Tensor
    normal_weight: torch.Tensor
    occlusion: torch.Tensor
    occlusion_source: str = "none"
    masks: dict[str, torch.Tensor] = field(default_factory=dict)
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def has_occlusion(self) -> bool:
        """Whether :attr:`occlusion` is known (its :attr:`occlusion_source` is not "none")."""
        return self.occlusion_source != "none"

    @property
    def has_disparity(self) -> bool:
        return bool(self.valid.any())

    @property
    def size(self) -> tuple[int, int]:
        return tuple(self.left.shape[-2:])

    @classmethod
    def from_numpy(
        cls,
        left: np.ndarray,
        right: np.ndarray,
        disparity: np.ndarray | None = None,
        valid: np.ndarray | None = None,
        normals: np.ndarray | None = None,
        normal_valid: np.ndarray | None = None,
        normal_weight: np.ndarray | None = None,
        occlusion: np.ndarray | None = None,
        masks: dict[str, np.ndarray] | None = None,
        meta: dict[str, Any] | None = None,
        occlusion_source: str | None = None,
    ) -> "StereoSample":
        """Build from numpy arrays: images (H, W, 3) uint8, maps (H, W), normals (H, W, 3).

        ``occlusion_source`` names where ``occlusion`` came from (default "dataset"; "none" without one).
        """
        h, w = left.shape[:2]
        image = lambda a: torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1))).float().div_(255.0)  # noqa: E731
        plane = lambda a, dtype: torch.from_numpy(np.ascontiguousarray(a)).to(dtype).view(1, h, w)  # noqa: E731
        if disparity is None:
            disparity = np.zeros((h, w), np.float32)
            valid = np.zeros((h, w), bool)
        elif valid is None:
            valid = np.isfinite(disparity) & (disparity > 0)
        disparity = np.where(valid, disparity, 0).astype(np.float32)
        if normals is None:
            normals, normal_valid = np.zeros((h, w, 3), np.float32), np.zeros((h, w), bool)
        elif normal_valid is None:
            normal_valid = np.ones((h, w), bool)
        if normal_weight is None:
            normal_weight = normal_valid.astype(np.float32)
        occlusion_source = "none" if occlusion is None else occlusion_source or "dataset"
        if occlusion is None:
            occlusion = np.zeros((h, w), bool)
        return cls(
            left=image(left),
            right=image(right),
            disparity=plane(disparity, torch.float32),
            valid=plane(valid, torch.bool),
            normals=torch.from_numpy(np.ascontiguousarray(np.where(normal_valid[..., None], normals, 0).transpose(2, 0, 1))).float(),
            normal_valid=plane(normal_valid, torch.bool),
            normal_weight=plane(np.where(normal_valid, normal_weight, 0), torch.float32),
            occlusion=plane(occlusion, torch.bool),
            occlusion_source=occlusion_source,
            masks={k: plane(v, torch.bool) for k, v in (masks or {}).items()},
            meta=dict(meta or {}),
        )


@dataclass
class StereoBatch:
    """A collated batch: every tensor field of :class:`StereoSample` stacked on a new dim 0."""

    left: torch.Tensor
    right: torch.Tensor
    disparity: torch.Tensor
    valid: torch.Tensor
    normals: torch.Tensor
    normal_valid: torch.Tensor
    normal_weight: torch.Tensor
    occlusion: torch.Tensor
    has_occlusion: torch.Tensor
    masks: dict[str, torch.Tensor]
    meta: list[dict[str, Any]]

    def to(self, device: torch.device | str, non_blocking: bool = False) -> "StereoBatch":
        move = lambda t: t.to(device, non_blocking=non_blocking)  # noqa: E731
        return StereoBatch(
            **{f.name: move(getattr(self, f.name)) for f in fields(self) if isinstance(getattr(self, f.name), torch.Tensor)},
            masks={k: move(v) for k, v in self.masks.items()},
            meta=self.meta,
        )


def collate(samples: list[StereoSample]) -> StereoBatch:
    """Stack samples of one size into a :class:`StereoBatch` (``masks``: only keys every sample has)."""
    sizes = {s.size for s in samples}
    if len(sizes) != 1:
        raise ValueError(f"cannot batch samples of different sizes {sorted(sizes)}: crop them first")
    stack = lambda name: torch.stack([getattr(s, name) for s in samples])  # noqa: E731
    common = set.intersection(*(set(s.masks) for s in samples)) if samples else set()
    return StereoBatch(
        left=stack("left"),
        right=stack("right"),
        disparity=stack("disparity"),
        valid=stack("valid"),
        normals=stack("normals"),
        normal_valid=stack("normal_valid"),
        normal_weight=stack("normal_weight"),
        occlusion=stack("occlusion"),
        has_occlusion=torch.tensor([s.has_occlusion for s in samples]),
        masks={k: torch.stack([s.masks[k] for s in samples]) for k in sorted(common)},
        meta=[s.meta for s in samples],
    )
