"""The training losses of §10 (paper §3.5): disparity, normal and HITNet confidence terms over 4 scales.

    L = Σ_s λ_s (λ_d L_d^s + λ_n L_n^s + λ_c L_c^s),   s = 0 (full) … 3 (1/8)

Ground truth at scale s comes from :func:`ninet.data.pyramid.targets_at_scale`: the disparity is
pooled 2^s×2^s without dividing its values (§0: every scale is in full-resolution pixels), the
normals are pooled and renormalised. The functional terms (:func:`disparity_loss`, :func:`normal_loss`,
:func:`confidence_loss`) work on one scale; :class:`NINetLoss` sums them over a
:class:`~ninet.models.output.StereoOutput`, and :func:`normal_only_loss` is the normal
pre-training phase of §11.

Every mean is over the valid pixels of the whole batch (not a mean of per-image means), and a term
with no valid pixel is exactly 0 with a zero gradient (no NaN, no host synchronisation).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch
import torch.nn.functional as F

from ninet.data.pyramid import NUM_SCALES, batch_targets, check_mask, reduction_dtype
from ninet.errors import ConfigError, ShapeError
from ninet.models.output import StereoOutput
from ninet.shapes import check_shapes
from ninet.train.self_supervised import self_supervised_terms


@dataclass(frozen=True)
class LossWeights:
    """The loss weights of §10 (paper §3.5) and the thresholds of its terms.

    Attributes:
        scales: λ_s for s = 0 (full resolution) … 3 (1/8).
        disparity: λ_d, weight of the disparity term.
        normal: λ_n, weight of the normal term.
        confidence: λ_c, weight of the confidence term (the paper's third "λ_n").
        c1: HITNet C1, pixels: below it an error counts as "right" (confidence pushed to 1).
        c2: HITNet C2, pixels: above it an error counts as "wrong" (confidence pushed to 0).
        confidence_balanced: weigh the "right" and "wrong" pixels of the confidence term half each
            (:func:`confidence_loss`); False: HITNet's plain mean, under which a model whose errors are
            mostly above C2 (any model early in training) drives every confidence to 0.
        confidence_log: the confidence term's cross-entropy form, −log c / −log(1 − c) [R, default];
            False: HITNet's linear 1 − c / c (the paper), whose gradient through the sigmoid vanishes
            once c saturates, so a head pushed to c ≈ 0 never comes back (:func:`confidence_loss`).
        max_disp: ground truth outside (0, max_disp) full-resolution pixels is ignored.
        smooth_l1_beta: β of the SmoothL1 (Huber) terms: quadratic below β, linear above.
        photometric: λ_ph, weight of the photometric reconstruction term on the full-resolution
            disparity (:mod:`ninet.train.self_supervised`); 0, the paper's loss: off. For pairs whose
            ground truth is sparse (SGBM proxies).
        smoothness: λ_sm, weight of the edge-aware smoothness term on the full-resolution disparity; 0: off.
    """

    scales: tuple[float, ...] = (1.0, 0.8, 0.8, 0.6)
    disparity: float = 5.0
    normal: float = 50.0
    confidence: float = 1.0
    c1: float = 0.5
    c2: float = 1.5
    confidence_balanced: bool = True
    confidence_log: bool = True
    max_disp: float = 192.0
    smooth_l1_beta: float = 1.0
    photometric: float = 0.0
    smoothness: float = 0.0


@dataclass
class LossTerms:
    """What :class:`NINetLoss` returns.

    Attributes:
        total: the scalar loss L to back-propagate.
        terms: detached floats for logging: ``"disparity/s0"`` … ``"confidence/s3"`` are the
            unweighted per-scale terms L_d^s, L_n^s, L_c^s; ``"disparity"``, ``"normal"``,
            ``"confidence"`` their weighted sums Σ_s λ_s λ_x L_x^s (so they add up to ``"total"``,
            also a key). A term the model has no output for is absent, and so are ``"photometric"`` and
            ``"smoothness"`` (λ_ph L_ph, λ_sm L_sm) while their weights are 0.
    """

    total: torch.Tensor
    terms: dict[str, float] = field(default_factory=dict)


# ---------------------------------------------------------------------------------------------
# one scale


def _masked_mean(values: torch.Tensor, weight: torch.Tensor) -> torch.Tensor:
    """Σ w·v / Σ w, exactly 0 (zero gradient) where Σ w = 0; ``weight`` ≥ 0."""
    total = weight.sum()
    # Σ w = 0 → 0 / 1: a huge 1/tiny here would overflow in the backward pass, and inf · 0 is NaN
    return (values * weight).sum() / torch.where(total > 0, total, torch.ones_like(total))


def disparity_loss(pred: torch.Tensor, target: torch.Tensor, valid: torch.Tensor, beta: float = 1.0) -> torch.Tensor:
    """L_d^s: SmoothL1 between predicted and ground-truth disparity, mean over valid pixels (§10).

    Args:
        pred: (B, 1, h, w) predicted disparity, pixels.
        target: (B, 1, h, w) ground truth, same units; any value (NaN included) where not valid.
        valid: (B, 1, h, w) bool.
        beta: SmoothL1 β: ½x²/β for |x| < β, |x| − ½β above.

    Returns:
        Scalar, in the units of the SmoothL1 of pixels; exactly 0 (gradient 0 to ``pred``) when
        nothing is valid.

    Raises:
        ShapeError: for mismatched shapes or a non-bool ``valid``.

    Example:
        >>> pred, target = torch.tensor([0.5, 2.0]).view(1, 1, 1, 2), torch.zeros(1, 1, 1, 2)
        >>> disparity_loss(pred, target, torch.ones(1, 1, 1, 2, dtype=torch.bool)).item()  # (0.125 + 1.5) / 2
        0.8125
    """
    check_shapes(pred=(pred, "B 1 H W"), target=(target, "B 1 H W"), valid=(valid, "B 1 H W"))
    check_mask(valid)
    dtype = reduction_dtype(pred, target)
    pred = pred.to(dtype)
    target = torch.where(valid, target.to(dtype), pred.detach())  # invalid targets never reach the loss
    loss = F.smooth_l1_loss(pred, target, reduction="none", beta=beta)
    return _masked_mean(loss, valid.to(dtype))


def normal_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    valid: torch.Tensor,
    weight: torch.Tensor | None = None,
    beta: float = 1.0,
) -> torch.Tensor:
    """L_n^s: SmoothL1 between predicted and ground-truth normals, weighted mean over valid pixels (§10).

    Per pixel ℓ = mean over the 3 channels of SmoothL1(n − n_gt); L = Σ w·ℓ / Σ w over the valid
    pixels. With KITTI pseudo normals ``weight`` carries the paper's 1.5 (sparse GT normal) /
    1.0 (pseudo, teacher disagrees with GT) / 0.5 (pseudo elsewhere) weights (§5).

    Args:
        pred: (B, 3, h, w) predicted unit disparity-space normals.
        target: (B, 3, h, w) ground-truth normals; any value where not valid.
        valid: (B, 1, h, w) bool.
        weight: (B, 1, h, w) float ≥ 0, or None for 1 everywhere.
        beta: SmoothL1 β.

    Returns:
        Scalar; exactly 0 (gradient 0 to ``pred``) when no valid pixel has a positive weight.

    Raises:
        ShapeError: for mismatched shapes or a non-bool ``valid``.
    """
    dims = check_shapes(pred=(pred, "B 3 H W"), target=(target, "B 3 H W"), valid=(valid, "B 1 H W"))
    check_mask(valid)
    if weight is not None:
        check_shapes(dims, weight=(weight, "B 1 H W"))
    dtype = reduction_dtype(pred, target)
    pred = pred.to(dtype)
    target = torch.where(valid, target.to(dtype), pred.detach())
    per_pixel = F.smooth_l1_loss(pred, target, reduction="none", beta=beta).mean(dim=1, keepdim=True)
    w = (
        valid.to(dtype)
        if weight is None
        else torch.where(valid, weight.to(dtype), torch.zeros((), dtype=dtype, device=pred.device))
    )
    return _masked_mean(per_pixel, w)


def confidence_loss(
    confidence: torch.Tensor,
    pred: torch.Tensor,
    target: torch.Tensor,
    valid: torch.Tensor,
    c1: float = 0.5,
    c2: float = 1.5,
    balanced: bool = False,
    log: bool = False,
) -> torch.Tensor:
    """L_c^s, the HITNet confidence loss (§10), mean over valid pixels.

        L_c = mean_valid( max(1 − c, 0)·[|Δ| < C1] + max(c, 0)·[|Δ| > C2] ),  Δ = d − d_gt

    or, ``log``, its cross-entropy form mean_valid( −log c·[|Δ| < C1] − log(1 − c)·[|Δ| > C2] ). With
    c = sigmoid(z) the linear form's gradient on z is ∓c(1 − c): it vanishes as c saturates, and a
    head once at c ≈ 0 (z ≈ −48 in the bundled v5 model: c ≈ 1e-21) stays there for good. The log
    form's is −(1 − c) for a right pixel and c for a wrong one: a right pixel at c ≈ 0 pulls with
    full strength. Both are minimal at the same ranking of right above wrong; c is clamped to
    [1e-30, 1 − 1e-7] inside the logarithms only (where fp32 would give ±inf).

    or, ``balanced``, each class half: ½ mean_{|Δ| < C1} max(1 − c, 0) + ½ mean_{|Δ| > C2} max(c, 0),
    the classes counted over the whole batch. Per image instead, an image without a right pixel
    would only push its c down, and early in training most low-resolution images have none (a tiny
    NINet's c collapsed towards 0 again at 1/4 resolution in 30 steps). The class counts are a batch
    statistic, like BatchNorm's: data-parallel ranks each balance their own share of the batch.
    The loss is linear in c, so its minimum is c = 0 wherever wrong pixels outnumber right ones in
    what the head can tell apart; with most errors above C2 the plain mean sends every c to 0 and
    the sigmoid saturates there. Balanced, c > ½ marks the pixels likelier than average to be right.
    Δ is detached: the term trains the confidence only, never the disparity. Errors in
    [C1, C2] contribute nothing.

    Args:
        confidence: (B, 1, h, w) c in (0, 1).
        pred: (B, 1, h, w) predicted disparity, pixels (no gradient flows into it).
        target: (B, 1, h, w) ground-truth disparity, pixels.
        valid: (B, 1, h, w) bool.
        c1, c2: the thresholds C1 < C2, pixels.
        balanced: the class-balanced mean.

    Returns:
        Scalar; exactly 0 (gradient 0 to ``confidence``) when nothing is valid (balanced: a class
        with no pixel contributes 0).

    Raises:
        ShapeError: for mismatched shapes or a non-bool ``valid``.
    """
    check_shapes(
        confidence=(confidence, "B 1 H W"), pred=(pred, "B 1 H W"), target=(target, "B 1 H W"), valid=(valid, "B 1 H W")
    )
    check_mask(valid)
    dtype = reduction_dtype(confidence, pred, target)
    c = confidence.to(dtype)
    delta = (pred.detach().to(dtype) - target.to(dtype)).abs()
    right = (delta < c1) & valid
    wrong = (delta > c2) & valid
    zero = torch.zeros((), dtype=dtype, device=c.device)
    if log:
        low = torch.where(right, -torch.log(c.clamp(1e-30, 1.0)), zero)
        high = torch.where(wrong, -torch.log1p(-c.clamp(0.0, 1.0 - 1e-7)), zero)
    else:
        low = torch.where(right, (1.0 - c).clamp_min(0.0), zero)  # NaN-safe masking
        high = torch.where(wrong, c.clamp_min(0.0), zero)
    if balanced:
        return 0.5 * (_masked_mean(low, right.to(dtype)) + _masked_mean(high, wrong.to(dtype)))
    return _masked_mean(low + high, valid.to(dtype))


# ---------------------------------------------------------------------------------------------
# the pyramid


def _fit(pred: torch.Tensor, target: torch.Tensor, name: str) -> torch.Tensor:
    """Crop a (B, C, ⌈H/2^s⌉, ⌈W/2^s⌉) output to its (B, ·, H // 2^s, W // 2^s) target."""
    (ph, pw), (th, tw) = pred.shape[-2:], target.shape[-2:]
    if pred.shape[0] != target.shape[0] or not (0 <= ph - th <= 1 and 0 <= pw - tw <= 1):
        raise ShapeError(
            f"{name}: shape {tuple(pred.shape)} does not fit its ground truth {tuple(target.shape)} "
            "(expected the same batch size and at most 1 px more per side)"
        )
    return pred[..., :th, :tw]


def _check_pyramid(name: str, pyramid: list[torch.Tensor], weights: LossWeights) -> None:
    if len(pyramid) != len(weights.scales):
        raise ConfigError(f"{name}: {len(pyramid)} scales, but the loss has {len(weights.scales)} scale weights λ_s")


def _finish(total: torch.Tensor, named: dict[str, torch.Tensor]) -> LossTerms:
    """Detach every term to floats with one host synchronisation."""
    keys = list(named) + ["total"]
    values = torch.stack([v.detach().float() for v in named.values()] + [total.detach().float()]).tolist()
    return LossTerms(total=total, terms=dict(zip(keys, values)))


def _pyramid_loss(output: StereoOutput, batch: Any, weights: LossWeights, parts: tuple[str, ...]) -> LossTerms:
    """Σ_s λ_s Σ_{x ∈ parts} λ_x L_x^s (§10) over the parts named in ``parts``."""
    device = output.disparities[0].device
    _check_pyramid("disparities", output.disparities, weights)
    lam = {"disparity": weights.disparity, "normal": weights.normal, "confidence": weights.confidence}
    per_scale: dict[str, torch.Tensor] = {}
    weighted: dict[str, torch.Tensor | float] = {p: 0.0 for p in parts}
    for s, lam_s in enumerate(weights.scales):
        with_normals = "normal" in parts
        t = batch_targets(batch, device, s, weights.max_disp, with_normals, normal_gain=output.normal_gain)
        d = _fit(output.disparities[s], t["disparity"], f"disparities[{s}]")
        if "disparity" in parts:
            per_scale[f"disparity/s{s}"] = disparity_loss(d, t["disparity"], t["valid"], weights.smooth_l1_beta)
        if "normal" in parts:
            n = _fit(output.normal_pyramid[s], t["normals"], f"normal_pyramid[{s}]")
            per_scale[f"normal/s{s}"] = normal_loss(
                n, t["normals"], t["normal_valid"], t["normal_weight"], weights.smooth_l1_beta
            )
        if "confidence" in parts:
            c = _fit(output.confidence_pyramid[s], t["disparity"], f"confidence_pyramid[{s}]")
            # c_s rates the disparity it saw, before the propagation and residual at s (a hand-built output
            # without rated_disparities rates its final ones)
            rated = d if output.rated_disparities is None else output.rated_disparities[s]
            rated = _fit(rated, t["disparity"], f"rated_disparities[{s}]")
            per_scale[f"confidence/s{s}"] = confidence_loss(
                c, rated, t["disparity"], t["valid"], weights.c1, weights.c2, weights.confidence_balanced,
                weights.confidence_log,
            )
        for p in parts:
            weighted[p] = weighted[p] + lam_s * lam[p] * per_scale[f"{p}/s{s}"]
    if "disparity" in parts:
        weighted.update(_unsupervised_terms(output, batch, weights))
    total = sum(weighted.values())  # L = Σ_s λ_s (λ_d L_d^s + λ_n L_n^s + λ_c L_c^s) [+ λ_ph L_ph + λ_sm L_sm]
    return _finish(total, {**per_scale, **weighted})


def _unsupervised_terms(output: StereoOutput, batch: Any, weights: LossWeights) -> dict[str, torch.Tensor]:
    """λ_ph L_ph and λ_sm L_sm on the full-resolution disparity, those whose weight is not 0."""
    if weights.photometric == 0 and weights.smoothness == 0:
        return {}
    device = output.disparities[0].device
    left, right = batch.left.to(device), batch.right.to(device)
    d = _fit(output.disparities[0], left[:, :1], "disparities[0]")
    return self_supervised_terms(left, right, d, weights.photometric, weights.smoothness)


class NINetLoss(torch.nn.Module):
    """The NINet training loss (§10): L = Σ_s λ_s (λ_d L_d^s + λ_n L_n^s + λ_c L_c^s).

    The normal term is there only when the model has the normal branch (``normal_pyramid`` not
    None), the confidence term only when it has propagation (``confidence_pyramid`` not None,
    §12). Outputs at scale s, (⌈H/2^s⌉, ⌈W/2^s⌉), are cropped to their ground truth
    (H // 2^s, W // 2^s).

    Args:
        weights: λ_s, λ_d, λ_n, λ_c, the HITNet thresholds, max disparity and SmoothL1 β.

    Example:
        >>> from types import SimpleNamespace
        >>> gt = torch.full((1, 1, 8, 8), 10.0)
        >>> batch = SimpleNamespace(disparity=gt, valid=torch.ones(1, 1, 8, 8, dtype=torch.bool))
        >>> pyramid = [torch.full((1, 1, 8 >> s, 8 >> s), 10.5) for s in range(4)]  # 0.5 px error
        >>> NINetLoss()(StereoOutput(disparity=pyramid[0], disparities=pyramid), batch).terms["disparity"]  # 3.2·5·0.125
        2.0
    """

    def __init__(self, weights: LossWeights = LossWeights()):
        super().__init__()
        if len(weights.scales) != NUM_SCALES:
            raise ConfigError(
                f"LossWeights.scales: expected {NUM_SCALES} weights (s = 0 … 3), got {len(weights.scales)}"
            )
        self.weights = weights

    def forward(self, output: StereoOutput, batch: Any) -> LossTerms:
        """Loss of one batch.

        Args:
            output: the model's :class:`StereoOutput` (its pyramids are used).
            batch: anything with the :class:`~ninet.data.sample.StereoBatch` attributes
                ``disparity`` (B, 1, H, W) full-res pixels, ``valid`` (B, 1, H, W) bool and, for a
                model with normals, ``normals`` (B, 3, H, W), ``normal_valid`` (B, 1, H, W) bool,
                ``normal_weight`` (B, 1, H, W).

        Returns:
            :class:`LossTerms`: the differentiable total and the detached terms.

        Raises:
            ShapeError: where an output does not fit its ground truth.
            ConfigError: for a pyramid with other than 4 scales.
        """
        parts = ["disparity"]
        if output.normal_pyramid is not None:
            _check_pyramid("normal_pyramid", output.normal_pyramid, self.weights)
            parts.append("normal")
        if output.confidence_pyramid is not None:
            _check_pyramid("confidence_pyramid", output.confidence_pyramid, self.weights)
            parts.append("confidence")
        return _pyramid_loss(output, batch, self.weights, tuple(parts))


def normal_only_loss(output: StereoOutput, batch: Any, weights: LossWeights = LossWeights()) -> LossTerms:
    """The normal pre-training loss (§11: the normal branch alone first): Σ_s λ_s λ_n L_n^s.

    Args:
        output: a :class:`StereoOutput` with a ``normal_pyramid``.
        batch: as in :meth:`NINetLoss.forward` (``disparity`` and ``valid`` are still read: the
            disparity pyramid is only used to check sizes).
        weights: λ_s, λ_n and SmoothL1 β are used.

    Returns:
        :class:`LossTerms` with ``"normal/s0"`` … ``"normal/s3"``, ``"normal"`` and ``"total"``.

    Raises:
        ConfigError: for a model without the normal branch.
    """
    if output.normal_pyramid is None:
        raise ConfigError("normal pre-training needs a variant with the normal branch (normal_pyramid is None)")
    _check_pyramid("normal_pyramid", output.normal_pyramid, weights)
    return _pyramid_loss(output, batch, weights, ("normal",))
