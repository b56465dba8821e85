"""NINet: the assembled network (§4). Every Table 1 variant is this class with other config flags."""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import nn

from ninet.config import NINetConfig
from ninet.disparity_normals import surface_normals
from ninet.models.aggregation import AggregationUNet, DisparityHead
from ninet.models.band_sgm import band_sgm
from ninet.models.blocks import ResBlock, concat, downsample_image, scale_pixels, scaled, upsample2
from ninet.models.confidence import ConfidenceHead
from ninet.models.correlation import Correlation, domain_normalise
from ninet.models.dynamic_filter import DynamicLocalFilter
from ninet.models.encoder import FeatureEncoder, Features
from ninet.models.local_cost import LocalCost
from ninet.models.normal_net import NormalSubNet
from ninet.models.output import StereoOutput
from ninet.models.padding import InputPadder
from ninet.models.propagation import Propagation
from ninet.models.residual import ResidualStage, residual_update
from ninet.models.squeezed_volume import SqueezedVolume
from ninet.models.warp import full_precision, full_precision_forward, warped_error
from ninet.models.window_match import WindowMatch
from ninet.shapes import check_shapes

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
#: the modules with an ONNX-traceable path, chosen by their ``export`` attribute (see :meth:`NINet.for_export`)
EXPORTABLE = (Correlation, SqueezedVolume, DynamicLocalFilter)
#: ``entering(s, d)``: the disparity (B, 1, H_s, W_s), full-resolution pixels, that enters scale s
Entering = Callable[[int, torch.Tensor], torch.Tensor]


class CostVolume(nn.Module):
    """Siamese encoder → [correlation (Eq. 1), redirect features (, squeezed 3-D volume)] at 1/8 (§1–2)."""

    def __init__(self, config: NINetConfig):
        super().__init__()
        width = config.width_multiplier
        self.encoder = FeatureEncoder(width)
        c1, c2, c3 = self.encoder.channels
        levels = config.max_disp // 8
        self.correlation = Correlation(levels)
        self.domain_norm = config.correlation_norm == "domain"
        self.redirect = ResBlock(c3, scaled(32, width))
        self.squeezed = SqueezedVolume(c3, levels, width) if config.squeezed_volume else None
        self.out_channels = levels + scaled(32, width) + (levels if self.squeezed is not None else 0)
        self.skip_channels = (c2, c1)

    def forward(self, left: torch.Tensor, right: torch.Tensor) -> tuple[torch.Tensor, Features, Features]:
        """Normalised padded images (B, 3, H, W) → volume (B, ·, H/8, W/8) and both views' encoder features
        (the left's conv2 and conv1 are the U-Net's skips at 1/4 and 1/2)."""
        fl, fr = self.encoder(left), self.encoder(right)
        fl3, fr3 = fl.conv3, fr.conv3
        if self.domain_norm:
            fl3, fr3 = domain_normalise(fl3), domain_normalise(fr3)
        parts = [self.correlation(fl3, fr3), self.redirect(fl.conv3)]  # Eq. 1
        if self.squeezed is not None:
            parts.append(self.squeezed(fl.conv3, fr.conv3))
        return torch.cat(parts, 1), fl, fr


class NINet(nn.Module):
    """Normal Incorporated stereo network, configured by a :class:`NINetConfig`.

    Use :func:`ninet.create_model` rather than building this directly.
    """

    #: the padded input must be divisible by this (the U-Net reaches 1/64)
    multiple = 64

    def __init__(self, config: NINetConfig):
        super().__init__()
        self.config = config
        width = config.width_multiplier
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)

        self.cost_volume = CostVolume(config)
        self.aggregation = AggregationUNet(self.cost_volume.out_channels, self.cost_volume.skip_channels, width)
        self.head = DisparityHead(self.aggregation.feature_channels[0])
        feature_ch = dict(zip((3, 2, 1, 0), self.aggregation.feature_channels))

        self.normal_volume: CostVolume | None = None
        self.normal_net: NormalSubNet | None = None
        if config.normal_branch:
            if config.separate_normal_encoder:
                self.normal_volume = CostVolume(config)
            volume = self.normal_volume or self.cost_volume
            self.normal_net = NormalSubNet(volume.out_channels, volume.skip_channels, width)
            if config.freeze_normal:
                for module in (self.normal_net, self.normal_volume):
                    if module is not None:
                        module.requires_grad_(False)

        normal_ch = 3 if config.normal_branch else 0
        self.confidence: nn.ModuleDict | None = None
        self.propagation: nn.ModuleDict | None = None
        if config.has_confidence:
            self.confidence = nn.ModuleDict({f"s{s}": ConfidenceHead(feature_ch[s], width) for s in range(4)})
            self.propagation = nn.ModuleDict(
                {
                    f"s{s}": Propagation(
                        guidance_ch=normal_ch + 9,
                        width=width,
                        learn_offsets=config.propagation == "nonlocal",
                        iterations=config.propagation_iterations,
                        fusion=config.propagation_fusion,
                        normalisation=config.affinity_normalisation,
                        eps=config.affinity_eps,
                        gamma=config.affinity_gamma,
                        per_neighbour=config.affinity_per_neighbour,
                    )
                    for s in range(4)
                }
            )
        query_ch = 10 + normal_ch  # [I_l, I_r, d/2^s, E_s (, n_s)]
        self.local_cost = LocalCost(config.local_cost_radius) if config.local_cost_radius else None
        cost_ch = self.local_cost.channels if self.local_cost is not None else 0
        self.residual = nn.ModuleDict(
            {
                f"s{s}": ResidualStage(
                    query_ch,
                    feature_ch[s],
                    width,
                    config.attention,
                    config.dynamic_filtering,
                    config.dynamic_kernel,
                    spatial_attention=config.attention_map == "spatial",
                    deformable=config.deformable_hourglass,
                    cost_ch=cost_ch,
                )
                for s in (2, 1, 0)
            }
        )
        match_scales = (3,) * config.coarse_window_match + (2, 1, 0) * config.window_match
        self.match_steps = config.window_match_step_counts  # n_s, parsed once
        self.window_match: nn.ModuleDict | None = None
        if match_scales:
            self.window_match = nn.ModuleDict(
                {f"s{s}": WindowMatch(config.local_cost_radius, feature_ch[s], width) for s in match_scales}
            )

    def for_export(self, export: bool = True) -> NINet:
        """Put the correlation, squeezed volume and dynamic filters on their ONNX-traceable paths; returns self.

        The same values up to summation order (Eq. 1, Eq. 8); ``export=False`` switches back.
        """
        for module in self.modules():
            if isinstance(module, EXPORTABLE):
                module.export = export
        return self

    def matches(self, scale: int) -> bool:
        """Whether scale ``scale`` has a window match (:mod:`ninet.models.window_match`)."""
        return self.window_match is not None and f"s{scale}" in self.window_match

    def match(self, s: int, d: torch.Tensor, views: tuple[torch.Tensor, torch.Tensor], image: torch.Tensor,
              features: torch.Tensor) -> torch.Tensor:  # fmt: skip
        """d (B, 1, H_s, W_s, full-resolution pixels) moved by scale s's window match, read at d in
        ``views`` (:meth:`LocalCost.views`), n_s times (``window_match_steps``), each read at the moved d."""
        for _ in range(self.match_steps[s]):
            d = residual_update(d, self.window_match[f"s{s}"](self.local_cost.window(views, d, s), image, features), s)
        return d

    def normalise(self, image: torch.Tensor) -> torch.Tensor:
        """ImageNet mean/std normalisation (§0) of (B, 3, H, W) RGB in [0, 1]."""
        return (image - self.mean) / self.std

    def forward(self, left: torch.Tensor, right: torch.Tensor, entering: Entering | None = None) -> StereoOutput:
        """Disparity, normals and confidence of a rectified pair.

        Args:
            left: (B, 3, H, W) float RGB in [0, 1], any H and W.
            right: (B, 3, H, W) float RGB in [0, 1].
            entering: training only: ``entering(s, d)`` replaces the disparity d (B, 1, H_s, W_s) entering
                scale s, padded as the pipeline pads (:class:`ninet.train.teacher_forcing.TeacherForcing`).

        Returns:
            :class:`StereoOutput` at the input's size; disparity in full-resolution pixels.
        """
        dims = check_shapes(left=(left, "B 3 H W"), right=(right, "B 3 H W"))
        padder = InputPadder(dims["H"], dims["W"], self.multiple)
        left_n, right_n = padder.pad(self.normalise(left), self.normalise(right))
        disparities, normals, confidences, rated = self.pipeline(left_n, right_n, entering)
        crop = lambda maps: [padder.unpad(m, s) for s, m in enumerate(maps)] if maps else None
        disparities, normals, confidences, rated = crop(disparities), crop(normals), crop(confidences), crop(rated)
        confidence = confidences[0] if confidences else None
        if self.config.band_sgm_radius and not self.training:  # the images' own match in the band around d_0
            disparities[0], confidence = self.band_match(left, right, disparities[0])
        normal = normals[0] if normals else None
        if self.config.disparity_normal_sigma and not self.training:  # the output disparity's own normals
            normal = self.disparity_normals(disparities[0])
        return StereoOutput(
            disparity=disparities[0],
            disparities=disparities,
            normals=normal,
            normal_pyramid=normals,
            normal_gain=self.config.normal_gain,
            confidence=confidence,
            confidence_pyramid=confidences,
            rated_disparities=rated,
        )

    def band_match(self, left: torch.Tensor, right: torch.Tensor, disparity: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """d_0 (B, 1, H, W) re-matched on the images (B, 3, H, W) in [0, 1] in the band round(d_0) ± r, and
        the match's confidence (B, 1, H, W), which replaces c_0 (Eq. B0–B6)."""
        c = self.config
        return band_sgm(left, right, disparity, c.band_sgm_radius, c.band_sgm_window, c.band_sgm_p1, c.band_sgm_p2,
                        c.band_sgm_fill, c.band_sgm_lr_check, c.band_sgm_sgbm_gap, c.max_disp)

    def disparity_normals(self, disparity: torch.Tensor) -> torch.Tensor:
        """The normals (B, 3, H, W) of a disparity (B, 1, H, W, px) after a Gaussian of ``disparity_normal_sigma``,
        at :attr:`NINetConfig.normal_gain` like the sub-net's; float32 under any autocast (a bf16 disparity of
        150 px has 1 px steps)."""
        c = self.config
        with torch.autocast(disparity.device.type, enabled=False):
            return surface_normals(disparity.float(), c.disparity_normal_sigma, normalised=c.normal_gt_normalised_kernel)

    # Disparities, confidences and every sampling grid stay float32 under bf16/fp16 autocast: a bf16
    # disparity of 150 px has a 1 px step, and a bf16 grid coordinate is off by ~W/256 pixels.
    def forward_padded(
        self, left: torch.Tensor, right: torch.Tensor
    ) -> tuple[list[torch.Tensor], list[torch.Tensor] | None, list[torch.Tensor] | None]:
        """The per-scale pipeline of §4 on normalised images padded to ``multiple``.

        Returns ``[d_0 … d_3]``, ``[n_0 … n_3]`` or None, ``[c_0 … c_3]`` or None.
        """
        return self.pipeline(left, right)[:3]

    def pipeline(
        self, left: torch.Tensor, right: torch.Tensor, entering: Entering | None = None
    ) -> tuple[list[torch.Tensor], list[torch.Tensor] | None, list[torch.Tensor] | None, list[torch.Tensor] | None]:
        """:meth:`forward_padded` and the disparities the confidences rate: ``[d_0 … d_3]``, normals,
        confidences, and ``[d̂_0 … d̂_3]`` or None, d̂_s the disparity entering scale s's propagation
        (after the coarse window match at s = 3; the confidence head's input, so the one whose error c_s
        is trained on). ``entering``: as :meth:`forward`'s.
        """
        left_pyr = [downsample_image(left, s) for s in range(4)]
        right_pyr = [downsample_image(right, s) for s in range(4)]
        volume, fl, fr = self.cost_volume(left, right)
        features = dict(zip((3, 2, 1, 0), self.aggregation(volume, fl.conv2, fl.conv1, left)))

        normals = None
        if self.normal_net is not None:
            n_volume, n_fl = (volume, fl) if self.normal_volume is None else self.normal_volume(left, right)[:2]
            normals = self.normal_net(n_volume, n_fl.conv2, n_fl.conv1, left_pyr, right_pyr)

        disparity: dict[int, torch.Tensor] = {}
        confidence: dict[int, torch.Tensor] = {}
        rated: dict[int, torch.Tensor] = {}
        for s in (3, 2, 1, 0):
            d = full_precision_forward(self.head, features[3]) if s == 3 else upsample2(disparity[s + 1])
            if entering is not None:
                d = entering(s, d)  # teacher forcing (training): some samples enter at the target plus noise
            il, ir = left_pyr[s], right_pyr[s]
            normal = [normals[s]] if normals is not None else []
            if s == 3 and self.matches(3):  # the head's regression read against the 1/8 features' match
                d = self.match(3, d, self.local_cost.views(fl, fr, 3), il, features[3])
            if self.propagation is not None:
                error = warped_error(il, ir, d, s)
                rated[s] = d
                confidence[s] = full_precision(self.confidence[f"s{s}"](d, error, features[s], s))
                d = self.propagation[f"s{s}"](d, confidence[s], concat([*normal, il, ir, error]))  # Eq. 4–6
                if self.config.propagation_clamp:
                    d = d.clamp_min(0.0)  # a negative ã can push d̃ below 0
            if s <= 2:
                error = warped_error(il, ir, d, s)
                query = concat([il, ir, scale_pixels(d, s), error, *normal])
                views = self.local_cost.views(fl, fr, s) if self.local_cost is not None else None
                cost = self.local_cost.window(views, d, s) if views is not None else None
                d = residual_update(d, self.residual[f"s{s}"](query, features[s], cost), s)
                if self.matches(s):  # the window read again at d_s, as a match
                    d = self.match(s, d, views, il, features[s])
            disparity[s] = d
        return (
            [disparity[s] for s in range(4)],
            normals,
            [confidence[s] for s in range(4)] if confidence else None,
            [rated[s] for s in range(4)] if rated else None,
        )
