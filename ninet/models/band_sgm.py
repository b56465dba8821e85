"""Semi-global matching in a band around the network's disparity: the pixels' own match, the network's prior [R].

The network finds the surface and misses the exact match: on the validation sets its full-resolution
disparity is within a few pixels of the truth on most pixels and within 2 px on about half
(``docs/diagnosis.md``), while a classical matcher on the images themselves is precise where it
matches and fails where the images are ambiguous. This step takes both: a zero-mean normalised
cross-correlation (ZNCC) of the grey images at the 2r + 1 integer disparities around the network's
rounded estimate c(p) (Eq. B1; each pixel of the w × w window is compared at its own c, so the
window follows the network's surface, slanted where it is), aggregated along four scanline paths as in
Hirschmüller's SGM (Eq. B2), with the band moving with c(p) from pixel to pixel, and the winner of the
summed costs refined by a parabola (Eq. B3):

    c(p)      = round(d_S(p)) where d_S(p) exists and |d_S(p) − d_0(p)| > g, else round(d_0(p))               (B0)
    C(p, k)   = 1 − ZNCC over q ∈ w(p) of (I_l(q), I_r(q − c(q) − k)),                  k = −r … r    (B1)
    L_r(p, k) = C(p, k) + min(L_r(q, k'), L_r(q, k' ± 1) + P1, min_j L_r(q, j) + P2) − min_j L_r(q, j),
                q = p − r, k' = k + c(p) − c(q)  (the same disparity c(p) + k at q)                   (B2)
    d(p)      = c(p) + k* + (S_{k*−1} − S_{k*+1}) / (2 (S_{k*−1} − 2 S_{k*} + S_{k*+1})),  S = Σ_r L_r  (B3)
    u(p)      = (min_{|k − k*| > 1} S_k − S_{k*}) / S_{k*},      confidence = u / (u + u_0)           (B4)
    d(p)      ← min(d(nearest kept pixel left of p), d(nearest kept pixel right of p)) where confidence < τ  (B5)
    d(p)      ← the same fill, confidence ← 0, where |d(p) − d_R(p − d(p))| > t                            (B6)

Eq. B4 is SGM's uniqueness: how much worse the best match away from the winner is. It replaces the network's
confidence c_0, which rated the network's d_0 and not this one; on the validation sets the pixels it puts above
0.5 have 0.14 (Middlebury 2005/2006) and 0.18 (DrivingStereo) times the bad-2 of the rest, where c_0's, rating
this disparity, had 0.85 and 1.03 (``docs/adaptation.md``, v14).

Eq. B5 (``fill`` = τ > 0) replaces the pixels whose match is not unique enough by the background fill of their
row from the pixels that are (:func:`ninet.models.fill.background_fill`, the KITTI devkit's interpolation, as
SGBM's holes are filled); they keep their low confidence. Eq. B6 (``lr_check`` = t > 0) is the left-right check:
the right view is matched by the same Eq. B1–B4 on the mirrored pair, around the left match forward-warped to it
(:mod:`ninet.models.left_right`), and a pixel whose right match does not point back within t px (occluded in
the right view, or a wrong match) takes the same fill, with confidence 0. It doubles the cost of the band.

Eq. B0 (``sgbm_gap`` = g > 0) centres the band on a classical full-range match where one exists and the network
disagrees with it: d_S is OpenCV SGBM's left disparity where SGBM on the mirrored pair confirms it
(:func:`ninet.models.sgbm.checked_sgbm`, within 1 px). The network's 1/8 estimate misses some surfaces by more
than r (a near, weakly textured wall, a thin object), and there no match in its band can be right; where SGBM has
checked a disparity there, the band starts from it. Elsewhere (SGBM's holes, and where the two agree within g) the
band stays on the network's estimate. On the validation sets g = 1 px moves the band on about 15 % of the pixels
(``docs/adaptation.md``, v16); two SGBM runs add about 0.2 s at 576×960.

Outside the band the network's estimate bounds the search: SGBM's gross errors (wrong repeats,
low texture) are mostly outside it. Candidates below disparity 0 cost :data:`IMPOSSIBLE`; those that
fall off the right image's left edge are compared with its first column repeated, as the warp gives it
(measured on the validation sets: a neutral cost of 1 there instead is 0.6 points of bad-2 worse).
Nothing is learnt; it runs at inference only (:class:`ninet.models.ninet.NINet`), on float32 whatever
the autocast, and changes no weight, so any checkpoint takes it (``--set band_sgm_radius=0`` gives the
network's own output).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from ninet.models import kernels
from ninet.models.fill import background_fill
from ninet.models.left_right import forward_warp, left_right_consistent
from ninet.models.sgbm import sgbm_prior

#: the cost of a candidate below disparity 0 (ZNCC costs are in [0, 2])
IMPOSSIBLE = 4.0
#: added to σ_l·σ_r in ZNCC's denominator: a flat patch (σ ≈ 0 on [0, 1] images) correlates as 0
ZNCC_EPS = 1e-4
#: candidates of Eq. B1 computed together (measured at 576×960: 4 at a time 1.5 s, all 33 at once 3.1 s)
COST_CHUNK = 4
#: u_0 of Eq. B4: the uniqueness at which the confidence is 0.5 (chosen on the validation sets)
UNIQUENESS_HALF = 0.25


def grey(image: torch.Tensor) -> torch.Tensor:
    """(B, 3, H, W) RGB → (B, 1, H, W) the channels' mean, float32."""
    return image.float().mean(1, keepdim=True)


def shift_right_view(right: torch.Tensor, disparity: torch.Tensor) -> torch.Tensor:
    """I_r(x − d, y) (B, K, H, W) of the grey right view (B, 1, H, W) at K integer-valued disparity maps
    (B, K, H, W): x − d clamped to the image, so a candidate past its left edge reads the first column."""
    w = right.shape[-1]
    x = torch.arange(w, device=right.device).view(1, 1, 1, w)
    index = (x - disparity.long()).clamp(0, w - 1)
    return right.expand_as(disparity).gather(3, index)


def box_mean(x: torch.Tensor, window: int) -> torch.Tensor:
    """The mean over the window × window box around each pixel (the image's pixels only at its borders),
    as two 1-D means (exact: the box clipped to the image is a rectangle)."""
    half = window // 2
    rows = F.avg_pool2d(x, (1, window), stride=1, padding=(0, half), count_include_pad=False)
    return F.avg_pool2d(rows, (window, 1), stride=1, padding=(half, 0), count_include_pad=False)


def zncc_band_cost(
    left: torch.Tensor, right: torch.Tensor, centre: torch.Tensor, radius: int, window: int
) -> torch.Tensor:
    """Eq. B1: 1 − ZNCC of the grey views at disparity c + k, k = −r … r.

    Args:
        left, right: (B, 1, H, W) grey images.
        centre: (B, 1, H, W) integer-valued disparities c, full-resolution pixels.
        radius: r; window: the odd side of the ZNCC box, pixels.

    Returns:
        (B, 2r + 1, H, W) costs in [0, 2]; :data:`IMPOSSIBLE` below disparity 0.
    """
    mean_l = box_mean(left, window)
    sigma_l = (box_mean(left * left, window) - mean_l**2).clamp_min(0).sqrt()
    costs = []
    for first in range(-radius, radius + 1, COST_CHUNK):  # a few candidates at a time stay in the CPU's caches
        offsets = torch.arange(first, min(first + COST_CHUNK, radius + 1), dtype=centre.dtype, device=centre.device)
        disparity = centre + offsets.view(1, -1, 1, 1)
        shifted = shift_right_view(right, disparity)
        mean_r = box_mean(shifted, window)
        sigma_r = (box_mean(shifted * shifted, window) - mean_r**2).clamp_min(0).sqrt()
        zncc = (box_mean(left * shifted, window) - mean_l * mean_r) / (sigma_l * sigma_r + ZNCC_EPS)
        cost = 1 - zncc.clamp(-1, 1)
        costs.append(torch.where(disparity < 0, torch.full_like(cost, IMPOSSIBLE), cost))
    return torch.cat(costs, 1)


def aggregate_path(cost: torch.Tensor, centre: torch.Tensor, p1: float, p2: float) -> torch.Tensor:
    """Eq. B2 along one direction: L (N, K, T) of the costs (N, K, T) of N lines of T pixels, in order.

    ``centre`` (N, T) long: each pixel's c, so that band index k at step t is the disparity c_t + k − r,
    the same as index k + c_t − c_{t−1} at step t − 1; indices outside the previous band reach it only
    through P2.
    """
    n, k, t = cost.shape
    out = torch.empty_like(cost)
    previous = cost[:, :, 0]
    out[:, :, 0] = previous
    band = torch.arange(k, device=cost.device).view(1, k)
    unreachable = torch.full((n, 1), float("inf"), dtype=cost.dtype, device=cost.device)
    for step in range(1, t):
        index = band + (centre[:, step] - centre[:, step - 1]).view(n, 1)
        padded = torch.cat([unreachable, previous, unreachable], 1)  # index −1 … K → 0 … K + 1

        def at(offset: int) -> torch.Tensor:
            return padded.gather(1, (index + offset + 1).clamp(0, k + 1))

        floor = previous.min(1, keepdim=True).values
        best = torch.minimum(torch.minimum(at(0), torch.minimum(at(-1), at(1)) + p1), floor + p2)
        previous = cost[:, :, step] + best - floor
        out[:, :, step] = previous
    return out


def semi_global_cost(cost: torch.Tensor, centre: torch.Tensor, p1: float, p2: float) -> torch.Tensor:
    """S = Σ_r L_r over the four scanline paths (left → right, right → left, down, up): (B, K, H, W).

    The fused C++ paths (:mod:`ninet.models.kernels.band`) where they are built, this reference otherwise."""
    if cost.dtype == torch.float32 and kernels.use_fused(cost):
        return kernels.band_aggregate(cost, centre, p1, p2)
    b, k, h, w = cost.shape
    c = centre[:, 0].long()
    rows = cost.permute(0, 2, 1, 3).reshape(b * h, k, w)  # lines along x
    row_centre = c.reshape(b * h, w)
    total = aggregate_path(rows, row_centre, p1, p2)
    total += aggregate_path(rows.flip(2), row_centre.flip(1), p1, p2).flip(2)
    summed = total.reshape(b, h, k, w).permute(0, 2, 1, 3)
    columns = cost.permute(0, 3, 1, 2).reshape(b * w, k, h)  # lines along y
    column_centre = c.permute(0, 2, 1).reshape(b * w, h)
    total = aggregate_path(columns, column_centre, p1, p2)
    total += aggregate_path(columns.flip(2), column_centre.flip(1), p1, p2).flip(2)
    return summed + total.reshape(b, w, k, h).permute(0, 2, 3, 1)


def subpixel_winner(
    summed: torch.Tensor, centre: torch.Tensor, radius: int, best: torch.Tensor | None = None
) -> torch.Tensor:
    """Eq. B3: c + k* − r + the parabola's offset through the winner and its neighbours (±0.5 px at most;
    0 at the band's ends), (B, 1, H, W) pixels. ``best``: k* (B, 1, H, W) where already known."""
    k = summed.shape[1]
    best = summed.argmin(1, keepdim=True) if best is None else best
    low = summed.gather(1, (best - 1).clamp(0, k - 1))
    high = summed.gather(1, (best + 1).clamp(0, k - 1))
    peak = summed.gather(1, best)
    curvature = low - 2 * peak + high
    inside = (best > 0) & (best < k - 1) & (curvature > 0)
    offset = torch.where(inside, 0.5 * (low - high) / curvature.clamp_min(1e-12), torch.zeros_like(peak))
    return centre + (best - radius).to(centre.dtype) + offset.clamp(-0.5, 0.5)


def uniqueness_confidence(summed: torch.Tensor, best: torch.Tensor | None = None) -> torch.Tensor:
    """Eq. B4: u / (u + u_0) in [0, 1), u the relative margin of the best summed cost (B, K, H, W) over the best
    one more than 1 px from it (0 where there is none) → (B, 1, H, W). ``best``: as :func:`subpixel_winner`'s."""
    k = summed.shape[1]
    best = summed.argmin(1, keepdim=True) if best is None else best
    peak = summed.gather(1, best)
    band = torch.arange(k, device=summed.device).view(1, k, 1, 1)
    rival = torch.where((band - best).abs() > 1, summed, torch.full_like(summed, float("inf"))).amin(1, keepdim=True)
    margin = torch.where(torch.isfinite(rival), (rival - peak) / peak.clamp_min(1e-6), torch.zeros_like(peak))
    return margin / (margin + UNIQUENESS_HALF)


def classical_centre(estimate: torch.Tensor, classical: torch.Tensor, gap: float) -> torch.Tensor:
    """Eq. B0 before rounding: the classical disparity (B, 1, H, W, NaN where it has none) where it differs from
    the estimate (B, 1, H, W) by more than ``gap`` px, else the estimate."""
    use = torch.isfinite(classical) & ((classical - estimate).abs() > gap)
    return torch.where(use, classical, estimate)


def match_band(left: torch.Tensor, right: torch.Tensor, centre: torch.Tensor, radius: int, window: int,
               p1: float, p2: float) -> tuple[torch.Tensor, torch.Tensor]:  # fmt: skip
    """Eq. B1–B4 on (B, 1, H, W) grey views around the integer band centres: the matched disparity and its confidence."""
    summed = semi_global_cost(zncc_band_cost(left, right, centre, radius, window), centre, p1, p2)
    best = summed.argmin(1, keepdim=True)  # k*, shared by Eq. B3 and B4
    return subpixel_winner(summed, centre, radius, best), uniqueness_confidence(summed, best)


@torch.compiler.disable  # a Python loop over every row and column: compiled, it would unroll thousands of steps
def band_sgm(
    left: torch.Tensor, right: torch.Tensor, disparity: torch.Tensor, radius: int, window: int, p1: float, p2: float,
    fill: float = 0.0, lr_check: float = 0.0, sgbm_gap: float = 0.0, max_disp: float = 192,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. B0–B6: the disparity re-matched in the band c ± r, c = round(disparity) (or SGBM's, Eq. B0), and
    its confidence.

    Args:
        left, right: (B, 3, H, W) RGB in [0, 1].
        disparity: (B, 1, H, W) the network's estimate, full-resolution pixels (non-finite: kept as it is).
        radius: r, pixels; window: the odd ZNCC box side, pixels; p1, p2: Eq. B2's penalties, in cost units.
        fill: τ of Eq. B5, the confidence below which a pixel takes its row's background fill; 0: none.
        lr_check: Eq. B6's threshold, pixels: the right view is matched too and a pixel whose two matches
            disagree by more takes the background fill, with confidence 0; 0: no check.
        sgbm_gap: g of Eq. B0, pixels: the band is centred on SGBM's left-right-checked disparity where it
            differs from ``disparity`` by more; 0: always on ``disparity``.
        max_disp: SGBM's search range for Eq. B0, pixels.

    Returns:
        (B, 1, H, W) float32 disparity, pixels, and (B, 1, H, W) confidence in [0, 1) (0 where the estimate
        was not finite).
    """
    with torch.autocast(left.device.type, enabled=False), torch.no_grad():
        estimate = disparity.float()
        finite = torch.isfinite(estimate)
        centre = torch.where(finite, estimate, torch.zeros_like(estimate))
        if sgbm_gap > 0:  # Eq. B0
            centre = classical_centre(centre, sgbm_prior(left, right, max_disp), sgbm_gap)
        centre = centre.round()
        grey_left, grey_right = grey(left), grey(right)
        matched, confidence = match_band(grey_left, grey_right, centre, radius, window, p1, p2)
        keep = finite
        if fill > 0:  # Eq. B5
            keep = keep & (confidence >= fill)
        if lr_check > 0:  # Eq. B6: the right view's match, on the mirrored pair, around the left match moved there
            prior = forward_warp(torch.where(finite, matched, torch.zeros_like(matched)).clamp_min(0), finite)
            mirrored, _ = match_band(grey_right.flip(-1), grey_left.flip(-1), prior.round().flip(-1), radius, window, p1, p2)
            consistent = left_right_consistent(matched, mirrored.flip(-1), lr_check)
            confidence = torch.where(consistent, confidence, torch.zeros_like(confidence))
            keep = keep & consistent
        if fill > 0 or lr_check > 0:
            matched = background_fill(matched, keep, finite & ~keep)
        return torch.where(finite, matched, estimate), torch.where(finite, confidence, torch.zeros_like(confidence))
