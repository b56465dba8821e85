"""The evaluation regions of one image, and the ground-truth discontinuities the ``border`` region comes from.

Regions (each a bool mask of evaluated ground-truth pixels, :data:`REGIONS`):

- ``all``: every evaluated ground-truth pixel (Middlebury v2: also inside ``all.png``).
- ``noc`` / ``occ``: visible / occluded in the right view, where the sample knows its occlusion
  (:attr:`ninet.data.sample.StereoSample.occlusion_source` says how).
- ``border``: within ``border_px`` pixels (Chebyshev distance, default :data:`BORDER_PX` = 2) of a
  ground-truth disparity discontinuity (:func:`disparity_discontinuities`), or Middlebury's
  ``disc.png`` where the scene has one.
- ``fg`` / ``bg`` and ``noc_fg`` / ``noc_bg``: KITTI 2015 foreground (``obj_map > 0``) and background.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ninet.errors import ShapeError

#: the regions, in report order
REGIONS: tuple[str, ...] = ("all", "noc", "occ", "border", "fg", "bg", "noc_fg", "noc_bg")
#: bordered pixels lie within this many pixels (Chebyshev) of a ground-truth discontinuity
BORDER_PX = 2
#: a discontinuity is a jump of more than this many pixels between 4-neighbours
JUMP_PX = 1.0


def as_plane(name: str, tensor: torch.Tensor) -> torch.Tensor:
    """A (H, W) or (1, H, W) map as (H, W); anything else → ShapeError naming ``name``."""
    if not isinstance(tensor, torch.Tensor) or not (tensor.dim() == 2 or (tensor.dim() == 3 and tensor.shape[0] == 1)):
        shape = tuple(tensor.shape) if isinstance(tensor, torch.Tensor) else type(tensor).__name__
        raise ShapeError(f"{name}: expected a (1, H, W) or (H, W) map, got {shape}")
    return tensor.reshape(tensor.shape[-2:])


def same_size(**planes: torch.Tensor) -> None:
    """ShapeError listing the sizes unless every (H, W) map has the same."""
    sizes = {name: tuple(p.shape) for name, p in planes.items()}
    if len(set(sizes.values())) > 1:
        raise ShapeError("maps of different sizes: " + ", ".join(f"{k} {v}" for k, v in sizes.items()))


def disparity_discontinuities(
    disparity: torch.Tensor, valid: torch.Tensor, border_px: int = BORDER_PX, jump_px: float = JUMP_PX
) -> torch.Tensor:
    """Pixels within ``border_px`` of a ground-truth disparity discontinuity.

    A discontinuity is a pair of valid 4-neighbours whose disparities differ by more than
    ``jump_px``; both pixels of the pair are marked, then the marks are dilated by a
    (2·border_px + 1)² square (Chebyshev distance ≤ ``border_px``).

    Args:
        disparity: (1, H, W) or (H, W) ground truth, pixels.
        valid: same shape, bool.
        border_px: dilation radius, pixels (0: only the marked pixels).
        jump_px: the jump threshold, pixels.

    Returns:
        Bool mask of the input's shape (not intersected with ``valid``).

    Example:
        >>> d = torch.tensor([[1.0, 1.0, 5.0, 5.0, 5.0, 5.0]])
        >>> disparity_discontinuities(d, torch.ones(1, 6, dtype=torch.bool), border_px=1).int().tolist()
        [[1, 1, 1, 1, 0, 0]]
    """
    if border_px < 0:
        raise ShapeError(f"border_px must be ≥ 0, got {border_px}")
    shape = disparity.shape
    d, ok = as_plane("disparity", disparity).double(), as_plane("valid", valid)
    same_size(disparity=d, valid=ok)
    edge = torch.zeros_like(ok)
    jump_x = ok[:, 1:] & ok[:, :-1] & ((d[:, 1:] - d[:, :-1]).abs() > jump_px)
    jump_y = ok[1:, :] & ok[:-1, :] & ((d[1:, :] - d[:-1, :]).abs() > jump_px)
    edge[:, 1:] |= jump_x
    edge[:, :-1] |= jump_x
    edge[1:, :] |= jump_y
    edge[:-1, :] |= jump_y
    if border_px > 0:
        k = 2 * border_px + 1
        edge = F.max_pool2d(edge[None, None].float(), kernel_size=k, stride=1, padding=border_px)[0, 0] > 0
    return edge.reshape(shape)


def region_masks(
    valid: torch.Tensor,
    occlusion: torch.Tensor | None = None,
    border: torch.Tensor | None = None,
    obj_map: torch.Tensor | None = None,
) -> dict[str, torch.Tensor]:
    """The evaluation regions of one image (see the module docstring), those its inputs allow.

    Args:
        valid: (1, H, W) or (H, W) bool, the evaluated ground-truth pixels (region ``all``).
        occlusion: same shape, bool, True = occluded; None when unknown (no ``noc``/``occ``).
        border: same shape, bool, near a discontinuity; None: no ``border``.
        obj_map: same shape, KITTI object ids (bool or int; > 0 = foreground); None: no ``fg``/``bg``.

    Returns:
        ``{region: mask}`` in :data:`REGIONS` order, each ⊆ ``valid``, of the input's shape.

    Example:
        >>> v = torch.tensor([[True, True, True, False]])
        >>> r = region_masks(v, occlusion=torch.tensor([[False, True, False, False]]))
        >>> {k: m.int().tolist() for k, m in r.items()}
        {'all': [[1, 1, 1, 0]], 'noc': [[1, 0, 1, 0]], 'occ': [[0, 1, 0, 0]]}
    """
    if valid.dtype != torch.bool:
        raise ShapeError(f"valid: expected a bool tensor, got {valid.dtype}")
    for name, mask in (("occlusion", occlusion), ("border", border), ("obj_map", obj_map)):
        if mask is not None and mask.shape != valid.shape:
            raise ShapeError(f"{name}: shape {tuple(mask.shape)} differs from valid {tuple(valid.shape)}")
    regions = {"all": valid}
    if occlusion is not None:
        regions["noc"] = valid & ~occlusion.bool()
        regions["occ"] = valid & occlusion.bool()
    if border is not None:
        regions["border"] = valid & border.bool()
    if obj_map is not None:
        fg = obj_map > 0
        regions["fg"], regions["bg"] = valid & fg, valid & ~fg
        if occlusion is not None:
            regions["noc_fg"], regions["noc_bg"] = regions["noc"] & fg, regions["noc"] & ~fg
    return {name: regions[name] for name in REGIONS if name in regions}
