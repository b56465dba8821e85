"""Settings of the synthetic scene generator (:mod:`ninet.data.synth.scene`)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from ninet.errors import ConfigError
from ninet.overrides import describe, parse_field


@dataclass(frozen=True)
class SynthConfig:
    """Scene generator settings. Lengths in pixels, disparities in pixels at ``height``×``width``.

    Attributes:
        height, width: image size.
        max_disp: every disparity (both views) lies in [0, max_disp].
        scene_disp: (min, max) share of ``max_disp`` that one scene's largest disparity reaches,
            log-uniform: real pairs mostly hold small disparities (KITTI's are mostly under 5 % of the
            width), so most scenes are shallow and some span the whole range.
        objects: (min, max) number of objects, inclusive.
        thin_fraction: share of thin objects (strips and rings ``thin_width`` wide).
        thin_width: (min, max) width of thin objects.
        object_size: (min, max) object radius, log-uniform.
        max_slope: bound on |a| and |b| of object planes (disparity px per px); < 0.8, so 1 − a > 0.2.
        foreground_prob: chance of one large object near ``max_disp``.
        background_disp: (min, max) of the background's smallest disparity, drawn as
            min + (max − min)·u², u uniform (biased towards far backgrounds).
        background_slope: max |a| and max |b| of the background plane.
        photo_fraction: share of surfaces textured by photos, when photos are given.
        textures: a folder of photos (read once per process), or None for procedural only.
        photo_zoom: (min, max) view pixels per photo pixel.
        low_texture_prob, repetitive_prob: shares of nearly uniform and of repetitive procedural textures.
        ambient: (min, max) ambient share of the Lambertian shading of each surface.
        gain_jitter: per-view, per-channel relative gain difference (0 disables).
        bias_jitter: per-view, per-channel offset, grey levels (0 disables).
        gamma_jitter: per-view, per-channel gamma − 1 (0 disables).
        noise_std: (min, max) std of the Gaussian pixel noise, grey levels; (0, 0) disables.
        blur_prob: chance of a slight Gaussian blur of both views (sigma jittered per view).
        blur_sigma: (min, max) blur sigma, pixels.
    """

    height: int = 320
    width: int = 640
    max_disp: float = 192
    scene_disp: tuple[float, float] = (0.125, 1.0)
    objects: tuple[int, int] = (4, 14)
    thin_fraction: float = 0.2
    thin_width: tuple[float, float] = (1.0, 4.0)
    object_size: tuple[float, float] = (12.0, 150.0)
    max_slope: float = 0.5
    foreground_prob: float = 0.6
    background_disp: tuple[float, float] = (0.0, 32.0)
    background_slope: tuple[float, float] = (0.04, 0.15)
    photo_fraction: float = 0.6
    textures: str | None = None
    photo_zoom: tuple[float, float] = (0.5, 2.0)
    low_texture_prob: float = 0.12
    repetitive_prob: float = 0.2
    ambient: tuple[float, float] = (0.45, 0.85)
    gain_jitter: float = 0.05
    bias_jitter: float = 4.0
    gamma_jitter: float = 0.05
    noise_std: tuple[float, float] = (0.0, 3.0)
    blur_prob: float = 0.3
    blur_sigma: tuple[float, float] = (0.3, 0.8)

    def __post_init__(self):
        if self.height < 8 or self.width < 8:
            raise ConfigError(f"SynthConfig: image size must be at least 8×8, got {self.height}×{self.width}")
        if not 0 <= self.max_slope < 0.8:
            raise ConfigError(f"SynthConfig.max_slope must be in [0, 0.8) so that 1 − a > 0.2, got {self.max_slope}")
        ranges = ("objects", "thin_width", "object_size", "background_disp", "photo_zoom", "ambient", "noise_std")
        if not 0 < self.scene_disp[0] <= self.scene_disp[1] <= 1:
            raise ConfigError(f"SynthConfig.scene_disp must satisfy 0 < min ≤ max ≤ 1, got {self.scene_disp}")
        for name in (*ranges, "blur_sigma"):
            lo, hi = getattr(self, name)
            if lo > hi or lo < 0:
                raise ConfigError(f"SynthConfig.{name} must be a range (min ≤ max, min ≥ 0), got {(lo, hi)}")
        probabilities = ("thin_fraction", "foreground_prob", "photo_fraction", "blur_prob", "low_texture_prob")
        for name in (*probabilities, "repetitive_prob"):
            if not 0 <= getattr(self, name) <= 1:
                raise ConfigError(f"SynthConfig.{name} must be a probability in [0, 1], got {getattr(self, name)}")
        if self.object_size[0] <= 0 or self.photo_zoom[0] <= 0:
            raise ConfigError("SynthConfig.object_size and photo_zoom must be positive")
        if self.background_disp[1] >= self.max_disp / 2:
            raise ConfigError(f"SynthConfig.background_disp must stay below max_disp / 2, got {self.background_disp}")

    @classmethod
    def for_size(cls, height: int, width: int, max_disp: float | None = None, **overrides) -> "SynthConfig":
        """Settings for a ``height``×``width`` scene: the 320×640 defaults with lengths scaled to the width.

        ``max_disp`` defaults to min(192, width / 3): beyond that a scene is mostly occluded (192 at 640 wide).
        """
        scale = width / cls.width
        max_disp = float(max_disp if max_disp is not None else min(192.0, width / 3))
        lo, hi = cls.object_size
        values = {
            "object_size": (max(4.0, lo * scale), max(8.0, hi * scale)),
            "background_disp": (0.0, min(cls.background_disp[1], max_disp / 6)),
            **overrides,
        }
        return cls(height=height, width=width, max_disp=max_disp, **values)

    @classmethod
    def parse_overrides(cls, options: dict[str, str]) -> dict[str, Any]:
        """Generator fields from text (a synth spec's ``@objects=10:30@photo_fraction=0.9``): ranges as ``min:max``.

        ``height``, ``width`` and ``max_disp`` are not among them (the spec's ``HxW`` sets the size).

        Raises:
            ConfigError: an unknown field, or text that is not a number (or a ``min:max`` range for a range field).
        """
        fields = {f.name: f for f in dataclasses.fields(cls) if f.name not in ("height", "width", "max_disp", "textures")}
        out: dict[str, Any] = {}
        for key, text in options.items():
            if key not in fields:
                raise ConfigError(f"unknown option '{key}' (synth takes HxW, seed, textures, val and the generator settings {', '.join(fields)})")
            default = getattr(cls, key)
            try:
                out[key] = parse_field(default, text)
            except (TypeError, ValueError):
                raise ConfigError(f"synth option '{key}={text}': expected {describe(default)}") from None
        return out
