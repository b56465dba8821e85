"""Teacher forcing of the refinement chain: some samples enter a residual scale at the target plus noise.

Found by injecting the ground truth into the bundled model (``docs/diagnosis.md``, "Can the refinement
hold a correct disparity?"): the disparity entering scale 1 set to the ground truth leaves the 1/2
residual stage at 45 % bad-2 on DrivingStereo (0.7 % before it). Trained only on the errors the
coarser scale makes, a stage learns a correction for that error, read from its decoder features,
instead of a local match read from its cost window (:mod:`ninet.models.local_cost`), and it moves a
correct disparity as far as a wrong one. Refinement networks are trained from perturbed targets for
this reason (StereoNet's refinement, DeepPruner's): the stage must see inputs near the answer to learn
to keep and sharpen them.

For a share ``probability`` of the batch, one scale s ∈ {2, 1, 0} is drawn per sample, and the disparity
entering s (before its propagation, :meth:`ninet.models.ninet.NINet.pipeline`) is replaced, where the
target is known at that scale, by

    d_s = T_s + σ_iid · ε + σ_smooth · up(η),   ε, η ~ N(0, 1),

T_s the target averaged over each 2^s × 2^s block (known where the whole block is), η drawn at 1/8 of
the scale's size and upsampled bilinearly (errors that are smooth in space, as a coarser scale's are),
and σ_iid, σ_smooth drawn per sample from U(0, ``noise`` · 2^s): ``noise`` is in pixels of scale s, so
every stage sees offsets of the same size in its own cost window. The forced disparity carries no
gradient to the scales above; their own losses still train them.
"""

from __future__ import annotations

import torch
from torch import nn

#: the scales with a residual stage, the ones a sample can be forced at
FORCED_SCALES = (2, 1, 0)


def block_target(target: torch.Tensor, valid: torch.Tensor, scale: int, size: tuple[int, int]) -> tuple[torch.Tensor, torch.Tensor]:
    """T_s and where it is known: the mean of each 2^s × 2^s block of ``target`` whose pixels are all valid.

    Args:
        target: (B, 1, H, W) disparity, full-resolution pixels.
        valid: (B, 1, H, W) bool.
        scale: s.
        size: (H_s, W_s) of the model's disparity at s; the padded input is 2^s times that, so the
            target is padded (right and bottom, unknown) to it first.

    Returns:
        (B, 1, H_s, W_s) T_s in full-resolution pixels (0 where unknown) and (B, 1, H_s, W_s) bool.
    """
    block = 2**scale
    height, width = size[0] * block, size[1] * block
    pad = (0, width - target.shape[-1], 0, height - target.shape[-2])
    target = nn.functional.pad(torch.where(valid, target, 0).float(), pad)
    known = nn.functional.pad(valid.float(), pad)
    if block == 1:
        return target, known > 0
    known_share = nn.functional.avg_pool2d(known, block)
    mean = nn.functional.avg_pool2d(target, block) / known_share.clamp_min(1e-6)
    whole = known_share > 1 - 1e-6
    return torch.where(whole, mean, 0), whole


class TeacherForcing:
    """The ``entering`` hook of :meth:`ninet.models.ninet.NINet.forward` for one training batch.

    Args:
        target: (B, 1, H, W) the batch's disparity targets, full-resolution pixels.
        valid: (B, 1, H, W) bool, where the target holds.
        probability: share of the samples forced (each at one scale drawn from :data:`FORCED_SCALES`).
        noise: the largest σ of each noise part, pixels of the forced scale.
        generator: the random source (a seeded ``torch.Generator`` makes it repeatable).
    """

    def __init__(self, target: torch.Tensor, valid: torch.Tensor, probability: float, noise: float,
                 generator: torch.Generator | None = None):  # fmt: skip
        batch = target.shape[0]
        self.target, self.valid, self.noise, self.generator = target, valid, noise, generator
        forced = torch.rand(batch, generator=generator) < probability
        scales = torch.tensor(FORCED_SCALES)[torch.randint(len(FORCED_SCALES), (batch,), generator=generator)]
        #: (B,) the scale each sample is forced at, −1 where it is not
        self.scales = torch.where(forced, scales, -1)

    def _noise(self, shape: torch.Size, scale: int) -> torch.Tensor:
        """σ_iid · ε + σ_smooth · up(η) (the module docstring), (B, 1, H_s, W_s), full-resolution pixels."""
        b, _, h, w = shape
        sigma = lambda: torch.rand(b, 1, 1, 1, generator=self.generator) * self.noise * 2**scale  # noqa: E731
        iid = torch.randn(shape, generator=self.generator)
        coarse = torch.randn(b, 1, max(1, h // 8), max(1, w // 8), generator=self.generator)
        smooth = nn.functional.interpolate(coarse, size=(h, w), mode="bilinear", align_corners=False)
        return sigma() * iid + sigma() * smooth

    def __call__(self, scale: int, disparity: torch.Tensor) -> torch.Tensor:
        """The disparity entering scale ``scale``: (B, 1, H_s, W_s), full-resolution pixels, ≥ 0."""
        chosen = (self.scales == scale).to(disparity.device)
        if not bool(chosen.any()):
            return disparity
        target, known = block_target(self.target, self.valid, scale, tuple(disparity.shape[-2:]))
        noisy = (target + self._noise(target.shape, scale).to(target.device)).clamp_min(0)
        replace = known & chosen.view(-1, 1, 1, 1)
        return torch.where(replace, noisy.to(disparity.dtype), disparity)


def forcing_for_step(batch, config, step: int) -> TeacherForcing | None:
    """Step ``step``'s forcing of a training batch (``.disparity``, ``.valid``) under a
    :class:`~ninet.train.config.TrainConfig`, or None when ``teacher_forcing`` is 0. Drawn from a
    generator seeded by the run's seed and the step, so a resumed run forces the same samples."""
    if not config.teacher_forcing:
        return None
    generator = torch.Generator().manual_seed(config.seed * 1_000_003 + step)
    valid = batch.valid & (batch.disparity < config.model.max_disp)
    return TeacherForcing(batch.disparity, valid, config.teacher_forcing, config.teacher_noise, generator)
