"""The resolved configuration of one NINet variant: module flags, width and the spec's options.

A variant file (``variants/NAME.toml``) sets the flags of one row of the paper's Table 1;
everything else keeps the defaults below, which follow the paper except where the spec says the
literal paper is a trap (Eq. 5's normalisation, the normal ground truth's kernel: §5, §7). Every
option the spec lists as "paper vs authors' code" is a field here, so a variant is an override,
never a fork.

A stored config (a checkpoint's header, a run folder) written before a field existed was trained
with that field's old behaviour: :meth:`NINetConfig.from_stored` fills absent fields from
:data:`LEGACY_DEFAULTS`, never from today's defaults.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from ninet.errors import ConfigError

#: Named widths: channel multipliers applied to every channel count of the spec.
#: ``full`` is the paper's network (≈146 M parameters for arl-ndp). ``lite`` (¼ width,
#: ≈1/16 of the parameters and FLOPs) is the width a CPU can train: on a 2-core CPU a batch-4
#: step at 256×512 takes ≈ 22 s (measured, approximately:
#: :data:`ninet.train.config.DEFAULT_STEPS`), so an hour is ≈ 150 steps.
WIDTHS: dict[str, float] = {"full": 1.0, "lite": 0.25}
DEFAULT_WIDTH = "lite"
PROPAGATIONS = ("none", "local", "nonlocal")
#: sanity bounds: a config (from a variant file or a checkpoint's metadata) past them would build a
#: network of absurd size or run for ever, so it is refused before anything is allocated
MAX_DISP_LIMIT = 2048
MAX_PROPAGATION_ITERATIONS = 64
MAX_DYNAMIC_KERNEL = 31
MAX_LOCAL_COST_RADIUS = 16
MAX_WINDOW_MATCH_STEPS = 16
MAX_BAND_SGM_RADIUS = 64
MAX_BAND_SGM_WINDOW = 31
MAX_BAND_SGM_LR_CHECK = 8.0
MAX_DISPARITY_NORMAL_SIGMA = 32.0
AFFINITY_NORMALISATIONS = ("paper", "nlspn")
ATTENTION_MAPS = ("spatial", "channel")
#: what the 1/8 correlation reads: the encoder's features as they are, or domain-normalised (DSMNet)
CORRELATION_NORMS = ("none", "domain")
#: the gain of the authors' unnormalised Scharr kernel over a true derivative (Σ|w|/2 of
#: [[-3,0,3],[-10,0,10],[-3,0,3]]; ``ninet.disparity_normals.gradient_kernels``)
AUTHORS_KERNEL_GAIN = 32.0
#: the gain normal maps are shown (``normals.png``) and their spread is measured at: the authors' kernel,
#: n ∝ (−32 ∂d/∂x, −32 ∂d/∂y, 1), which stands in for the camera frame's f / d without a calibration. At
#: gain 1 every real surface tilts by a few degrees (∂d/∂x ≈ d/f · tan θ) and a scene's ground truth is flat
NORMAL_DISPLAY_GAIN = AUTHORS_KERNEL_GAIN


@dataclass(frozen=True)
class NINetConfig:
    """Everything that defines one network. Field docs give the spec section and tag."""

    name: str = "custom"
    #: the row of Table 1 this variant reproduces
    paper_row: str = ""
    description: str = ""
    # --- Table 1 module flags -------------------------------------------------------------
    #: surface-normal sub-net whose normals feed the residual and propagation stages (§5)
    normal_branch: bool = True
    #: error attention in the residual stage, Eq. 7 (§9a)
    attention: bool = True
    #: Eq. 7's map: "spatial" = one map broadcast over X's channels (the paper's and the authors'
    #: SA module [P, C]); "channel" = one map per channel of X
    attention_map: str = "spatial"
    #: k×k dynamic local-affinity filtering, Eq. 8 (§9b)
    dynamic_filtering: bool = True
    #: "none", "local" (LDP, Eq. 2–3) or "nonlocal" (NDP, Eq. 4–6)
    propagation: str = "nonlocal"
    #: DCNv2 layers in the residual hourglass (§9c, part of ARL) [P, C]; false: plain 3×3 convs,
    #: the authors' ``res_submodule`` (the rows of Table 1 without ARL)
    deformable_hourglass: bool = True
    # --- sizes ----------------------------------------------------------------------------
    #: maximum disparity in full-resolution pixels; the 1/8 correlation has max_disp/8 levels
    max_disp: int = 192
    #: "lite", "full", or a positive float channel multiplier
    width: str | float = DEFAULT_WIDTH
    # --- options (paper default, authors' code alternative) --------------------------------
    #: Eq. 5 denominator: "nlspn" = max(1, Σ|a c|), the authors' and NLSPN's floor [C, N, revised
    #: default]; "paper" = max(eps, Σ|a c|), literal Eq. 5: Σ|ã| = 1 whenever any a ≠ 0, so the
    #: confidence cannot gate, and its step-0 gradient is ≈ 1/eps (§7)
    affinity_normalisation: str = "nlspn"
    affinity_eps: float = 1e-6
    #: initial γ of a = tanh(â)/γ [N]
    affinity_gamma: float = 0.5
    #: a = tanh(â)/(γ·K), K = 8 neighbours, as NLSPN's and the authors' code [N, C]; false: tanh(â)/γ.
    #: Only the nlspn floor sees the difference (the paper's quotient is scale-free)
    affinity_per_neighbour: bool = True
    #: propagation iterations per scale (1 in the authors' code [C])
    propagation_iterations: int = 1
    #: weight of the propagated disparity: d ← (1−w)·d + w·d̃; 1.0 paper, 0.3 authors' code [C]
    propagation_fusion: float = 1.0
    #: clamp the propagated disparity at 0 (a negative ã can push d̃ below 0) [R]
    propagation_clamp: bool = True
    #: normal sub-net on its own feature encoder and correlation, as the authors' code does [C]
    separate_normal_encoder: bool = False
    #: freeze the normal sub-net's weights (the authors' code trains it separately) [C]
    freeze_normal: bool = False
    #: the features Eq. 1 correlates: "none" = the encoder's conv3 as it is (the paper); "domain" =
    #: DSMNet's domain normalisation (instance norm per channel, then unit length over the channels
    #: per pixel), so the volume holds cosine similarities, free of image contrast and colour [R]
    correlation_norm: str = "none"
    #: EDNet squeezed 3-D concatenation volume beside the correlation, +24 channels [C]
    squeezed_volume: bool = False
    #: k of the k×k dynamic filter (Eq. 8)
    dynamic_kernel: int = 3
    #: the kernel of the normal ground truth the network learns (§5): False = the authors'
    #: unnormalised Scharr (≈ 32·∂d/∂x, what λ_n = 50 was set for) [C, revised default]; True =
    #: Scharr ÷ 32, a true derivative [R]. Every conversion of the network's normals divides by
    #: :attr:`normal_gain`
    normal_gt_normalised_kernel: bool = False
    #: r of the local cost window the residual stages read: the cosine match of the encoder features at
    #: d/2^s + k, k = −r … r (:mod:`ninet.models.local_cost`), 2r + 1 channels appended to X; 0 = none,
    #: the paper [R]. A checkpoint without the window (r = 0) grows into the model (:func:`ninet.checkpoint.load_weights`)
    local_cost_radius: int = 0
    #: a learnt soft-argmin over that window after each residual stage (:mod:`ninet.models.window_match`):
    #: d ← d + 2^s · g · Σ_k p_k k, zero-initialised, so a checkpoint without it grows into the model [R]
    window_match: bool = False
    #: the same match at 1/8 on the head's d_3, over a window of the encoder's 1/8 features (conv3, which the
    #: correlation reads), before NDP: reaches ±8r full-resolution pixels, the finer windows ±4r at most [R]
    coarse_window_match: bool = False
    #: how often each scale's window match is applied, shared weights, as "n_0,n_1,n_2,n_3" (scales 0…3):
    #: each step re-reads the window at the moved disparity, a fixed-point iteration towards the match
    #: the step points at (RAFT-Stereo's repeated lookup). Changes no weight shape [R]
    window_match_steps: str = "1,1,1,1"
    #: r of the semi-global match of the images in the band round(d_0) ± r after the network, at inference
    #: (:mod:`ninet.models.band_sgm`, Eq. B1–B4); 0 = none, the network's own disparity. No weights [R]
    band_sgm_radius: int = 0
    #: the odd side of its ZNCC box, pixels
    band_sgm_window: int = 9
    #: its SGM penalties for a change of 1 px (P1) and of more (P2), in 1 − ZNCC cost units
    band_sgm_p1: float = 0.5
    band_sgm_p2: float = 4.0
    #: the band match's confidence below which a pixel takes its row's background fill (Eq. B5); 0 = none
    band_sgm_fill: float = 0.0
    #: the left-right check of the band match (Eq. B6): the largest disagreement kept, pixels; 0 = no check
    band_sgm_lr_check: float = 0.0
    #: the band's classical centre (Eq. B0): where OpenCV SGBM's left-right-checked disparity differs from d_0
    #: by more than this (px), the band is centred on SGBM's; 0 = always on d_0
    band_sgm_sgbm_gap: float = 0.0
    #: σ (px) of the Gaussian after which, at inference, the output normals are those of the output disparity
    #: itself (:func:`ninet.disparity_normals.surface_normals`, §5's kernel at :attr:`normal_gain`); 0 = the
    #: normal sub-net's. The sub-net's stay in ``normal_pyramid[0]`` and still feed NDP and ARL. No weights [R]
    disparity_normal_sigma: float = 0.0

    def __post_init__(self) -> None:
        if self.propagation not in PROPAGATIONS:
            raise ConfigError(f"propagation must be one of {', '.join(PROPAGATIONS)}, got '{self.propagation}'")
        if self.attention_map not in ATTENTION_MAPS:
            raise ConfigError(f"attention_map must be one of {', '.join(ATTENTION_MAPS)}, got '{self.attention_map}'")
        if self.correlation_norm not in CORRELATION_NORMS:
            raise ConfigError(f"correlation_norm must be one of {', '.join(CORRELATION_NORMS)}, got '{self.correlation_norm}'")
        if self.affinity_normalisation not in AFFINITY_NORMALISATIONS:
            raise ConfigError(
                f"affinity_normalisation must be one of {', '.join(AFFINITY_NORMALISATIONS)},"
                f" got '{self.affinity_normalisation}'"
            )
        if self.max_disp <= 0 or self.max_disp % 8 or self.max_disp > MAX_DISP_LIMIT:
            raise ConfigError(f"max_disp must be a positive multiple of 8 up to {MAX_DISP_LIMIT}, got {self.max_disp}")
        if not 1 <= self.propagation_iterations <= MAX_PROPAGATION_ITERATIONS:
            raise ConfigError(
                f"propagation_iterations must be in 1…{MAX_PROPAGATION_ITERATIONS}, got {self.propagation_iterations}"
            )
        if not 0.0 < self.propagation_fusion <= 1.0:
            raise ConfigError(f"propagation_fusion must be in (0, 1], got {self.propagation_fusion}")
        if self.dynamic_kernel < 1 or self.dynamic_kernel % 2 == 0 or self.dynamic_kernel > MAX_DYNAMIC_KERNEL:
            raise ConfigError(
                f"dynamic_kernel must be an odd positive integer up to {MAX_DYNAMIC_KERNEL}, got {self.dynamic_kernel}"
            )
        if not 0 <= self.local_cost_radius <= MAX_LOCAL_COST_RADIUS:
            raise ConfigError(f"local_cost_radius must be in 0…{MAX_LOCAL_COST_RADIUS}, got {self.local_cost_radius}")
        for key in ("window_match", "coarse_window_match"):
            if getattr(self, key) and not self.local_cost_radius:
                raise ConfigError(f"{key} reads the local cost window: it needs local_cost_radius > 0")
        for s, n in enumerate(self.window_match_step_counts):
            if n > 1 and not (self.coarse_window_match if s == 3 else self.window_match):
                needs = "coarse_window_match" if s == 3 else "window_match"
                raise ConfigError(f"window_match_steps repeats scale {s}'s window match: it needs {needs} = true")
        if not 0.0 <= self.disparity_normal_sigma <= MAX_DISPARITY_NORMAL_SIGMA:
            raise ConfigError(
                f"disparity_normal_sigma must be in 0…{MAX_DISPARITY_NORMAL_SIGMA} px, got {self.disparity_normal_sigma}"
            )
        if not 0 <= self.band_sgm_radius <= MAX_BAND_SGM_RADIUS:
            raise ConfigError(f"band_sgm_radius must be in 0…{MAX_BAND_SGM_RADIUS}, got {self.band_sgm_radius}")
        if not 3 <= self.band_sgm_window <= MAX_BAND_SGM_WINDOW or self.band_sgm_window % 2 == 0:
            raise ConfigError(
                f"band_sgm_window must be an odd integer in 3…{MAX_BAND_SGM_WINDOW}, got {self.band_sgm_window}"
            )
        if not 0.0 <= self.band_sgm_lr_check <= MAX_BAND_SGM_LR_CHECK:
            raise ConfigError(f"band_sgm_lr_check must be in 0…{MAX_BAND_SGM_LR_CHECK} px, got {self.band_sgm_lr_check}")
        if not 0.0 <= self.band_sgm_sgbm_gap < math.inf:
            raise ConfigError(f"band_sgm_sgbm_gap must be finite and ≥ 0 px, got {self.band_sgm_sgbm_gap}")
        if not 0.0 <= self.band_sgm_fill < 1.0:
            raise ConfigError(f"band_sgm_fill must be in [0, 1), got {self.band_sgm_fill}")
        if not 0.0 <= self.band_sgm_p1 <= self.band_sgm_p2 < math.inf:
            raise ConfigError(
                "band_sgm_p1 and band_sgm_p2 must be finite with 0 ≤ p1 ≤ p2,"
                f" got {self.band_sgm_p1} and {self.band_sgm_p2}"
            )
        for key in ("affinity_eps", "affinity_gamma"):
            if not 0.0 < getattr(self, key) < math.inf:
                raise ConfigError(f"{key} must be a positive finite number, got {getattr(self, key)}")
        if self.separate_normal_encoder and not self.normal_branch:
            raise ConfigError("separate_normal_encoder needs normal_branch = true")
        width_multiplier(self.width)  # validates

    @property
    def width_multiplier(self) -> float:
        return width_multiplier(self.width)

    @property
    def window_match_step_counts(self) -> tuple[int, int, int, int]:
        """:attr:`window_match_steps` as (n_0, n_1, n_2, n_3); ConfigError unless four integers in 1…16."""
        try:
            counts = tuple(int(part) for part in self.window_match_steps.split(","))
        except ValueError:
            counts = ()
        if len(counts) != 4 or not all(1 <= n <= MAX_WINDOW_MATCH_STEPS for n in counts):
            raise ConfigError(
                f"window_match_steps must be four integers in 1…{MAX_WINDOW_MATCH_STEPS}, one per scale 0…3"
                f" (e.g. '8,1,2,1'), got '{self.window_match_steps}'"
            )
        return counts  # type: ignore[return-value]

    @property
    def normal_gain(self) -> float:
        """The gain of the kernel the network's normals follow over a true derivative: 1 or 32 (§5).

        The network's normal is ∝ (−g·∂d/∂x, −g·∂d/∂y, 1) with g this gain
        (:func:`ninet.geometry.rescale_normals` converts between gains).
        """
        return 1.0 if self.normal_gt_normalised_kernel else AUTHORS_KERNEL_GAIN

    @property
    def has_confidence(self) -> bool:
        """Confidence head and loss exist only where propagation is on (§12)."""
        return self.propagation != "none"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def replace(self, **overrides: Any) -> "NINetConfig":
        """A copy with ``overrides`` applied; unknown keys raise ConfigError listing the valid ones."""
        return NINetConfig.from_dict({**self.to_dict(), **overrides})

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> "NINetConfig":
        known = {f.name: f for f in dataclasses.fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise ConfigError(f"unknown option(s) {', '.join(unknown)}; valid options: {', '.join(known)}")
        for key, value in values.items():
            _check_type(key, value, known[key].type)
        return cls(**values)

    @classmethod
    def from_stored(cls, values: dict[str, Any]) -> "NINetConfig":
        """A config read back from a checkpoint or a run folder: :meth:`from_dict`, with every field
        the stored dict lacks taken from :data:`LEGACY_DEFAULTS` (the behaviour it was trained with)."""
        return cls.from_dict({**LEGACY_DEFAULTS, **values})


#: the behaviour of a stored config that predates a field, for every field whose default changed or
#: that was added since the first checkpoints (before these fields every config stored
#: affinity_normalisation and normal_gt_normalised_kernel, but that was their old default)
LEGACY_DEFAULTS: dict[str, Any] = {
    "affinity_normalisation": "paper",
    "affinity_per_neighbour": False,
    "attention_map": "channel",
    "deformable_hourglass": True,
    "propagation_clamp": False,
    "normal_gt_normalised_kernel": True,
}


def width_multiplier(width: str | float) -> float:
    """The channel multiplier of a named width ("lite", "full") or a positive number."""
    if isinstance(width, str):
        if width in WIDTHS:
            return WIDTHS[width]
        try:
            width = float(width)
        except ValueError:
            raise ConfigError(f"width must be one of {', '.join(WIDTHS)} or a positive number, got '{width}'") from None
    if isinstance(width, bool) or not isinstance(width, (int, float)) or not 0 < width <= 4:
        raise ConfigError(f"width must be one of {', '.join(WIDTHS)} or a number in (0, 4], got {width!r}")
    return float(width)


_TYPES = {"str": str, "bool": bool, "int": int, "float": (int, float)}


def _check_type(key: str, value: Any, annotation: str) -> None:
    if annotation == "str | float":
        ok = isinstance(value, (str, int, float)) and not isinstance(value, bool)
    else:
        expected = _TYPES[annotation]
        ok = isinstance(value, expected) and (annotation == "bool" or not isinstance(value, bool))
    if not ok:
        raise ConfigError(f"option {key} must be {annotation}, got {value!r}")
