"""The fuzzed file types: their seeds, the readers that must cope with any mutant, the invariants
of a result they accept, and the format-aware mutators that apply to each seed."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from hypothesis import strategies as st

from tests.fuzz import mutators as m
from tests.fuzz import seeds


@dataclass(frozen=True)
class Target:
    """One file type: ``read(path)`` returns a result (checked by ``check``) or raises a NinetError."""

    name: str
    suffix: str
    seeds: Callable[[], list[tuple[str, bytes]]]
    read: Callable[[Path], Any]
    check: Callable[[Any], None]
    special: Callable[[bytes], list[st.SearchStrategy]] = field(default=lambda seed: [])
    truncation_fails: bool = False

    def mutants(self) -> st.SearchStrategy[m.Mutant]:
        """Any seed, mutated by a generic or a format-aware mutator."""
        by_label = dict(self.seeds())
        return st.sampled_from(sorted(by_label)).flatmap(lambda label: self.mutants_of(by_label[label]))

    def mutants_of(self, seed: bytes) -> st.SearchStrategy[m.Mutant]:
        """``seed`` mutated by a generic or a format-aware mutator."""
        return st.one_of(m.generic(seed, self.truncation_fails), *self.special(seed))


# --- readers -------------------------------------------------------------------------------------


def read_image(path: Path):
    from ninet.io import read_image

    return read_image(path)


def check_image(image: np.ndarray) -> None:
    assert image.dtype == np.uint8 and image.ndim == 3 and image.shape[2] == 3 and image.flags.c_contiguous


def image_special(seed: bytes) -> list[st.SearchStrategy]:
    if seed.startswith(b"\x89PNG"):
        return [m.rewritten(seed, "png-huge-ihdr", m.png_huge, must_fail=True)]
    if seed.startswith(b"\xff\xd8"):
        return [m.rewritten(seed, "jpeg-huge-sof", m.jpeg_huge, must_fail=True)]
    return [m.rewritten(seed, "pnm-huge-header", m.pnm_huge, must_fail=True)]


def read_kitti(path: Path):
    from ninet.io import read_kitti_disparity

    return read_kitti_disparity(path)


def check_kitti(result) -> None:
    disparity, valid = result
    assert (
        disparity.dtype == np.float32 and valid.dtype == bool and disparity.shape == valid.shape and disparity.ndim == 2
    )
    assert np.isfinite(disparity).all() and (disparity >= 0).all() and (disparity < 256).all()
    assert (valid == (disparity > 0)).all()


def read_pfm_both(path: Path):
    """``read_pfm`` and ``read_disparity`` must agree: both accept (consistent results) or both refuse."""
    from ninet.errors import NinetError
    from ninet.io import read_disparity, read_pfm

    try:
        array = read_pfm(path)
    except NinetError as exc:
        try:
            read_disparity(path)
        except NinetError:
            raise exc from None
        raise AssertionError(f"read_disparity accepted what read_pfm refused: {exc}") from None
    return array, read_disparity(path)


def check_pfm(result) -> None:
    array, (disparity, valid) = result
    assert array.dtype == np.float32 and (array.ndim == 2 or array.shape[2] == 3) and array.flags.c_contiguous
    first = array if array.ndim == 2 else array[:, :, 0]
    assert (valid == np.isfinite(first)).all() and (disparity[~valid] == 0).all()
    assert disparity[valid].tobytes() == first[valid].tobytes()


def pfm_special(seed: bytes) -> list[st.SearchStrategy]:
    return [
        m.rewritten(seed, "pfm-huge-size", m.pfm_huge, must_fail=True),
        m.rewritten(seed, "pfm-scale-sign", m.pfm_scale_sign, must_pass=True),
        m.rewritten(seed, "pfm-nan-inf", m.pfm_specials, must_pass=True),
    ]


def agreeing(specific: Callable[[Path], Any]) -> Callable[[Path], Any]:
    """``specific(path)`` and ``read_calib(path)`` (which recognises the format) must agree."""

    def read(path: Path):
        from ninet.errors import NinetError
        from ninet.io import read_calib

        outcomes = []
        for reader in (specific, read_calib):
            try:
                outcomes.append(reader(path))
            except NinetError as exc:
                outcomes.append(exc)
        errors = [o for o in outcomes if isinstance(o, Exception)]
        assert len(errors) in (0, 2), f"one calibration reader accepted, the other said: {errors[0]}"
        if errors:
            raise errors[0]
        return outcomes[0]

    return read


def check_middlebury(calib) -> None:
    assert np.isfinite(calib.cam0).all() and np.isfinite(calib.cam1).all() and calib.width > 0 and calib.height > 0
    assert np.isfinite([calib.doffs, calib.baseline]).all()


def check_kitti_calib(calib) -> None:
    assert calib.P2.shape == calib.P3.shape == (3, 4) and np.isfinite(calib.baseline) and calib.focal > 0


def calib_special(seed: bytes) -> list[st.SearchStrategy]:
    return [
        m.rewritten(seed, "calib-huge-numbers", m.text_numbers_replaced(m.HUGE_NUMBER_WORDS)),
        m.rewritten(seed, "calib-nan-inf", m.text_numbers_replaced(m.SPECIAL_WORDS)),
    ]


_MODELS: dict[str, Any] = {}


def read_checkpoint(path: Path):
    """What ``ninet info`` and every loader do: metadata, tensors, then the weights into the model.

    ``load_checkpoint`` builds the model the metadata describes; a config seen before reuses that
    model through ``load_weights`` (the same strict loading, without rebuilding the network each time).
    """
    import json

    from ninet.checkpoint import load_checkpoint, load_weights, read_metadata, read_tensors

    meta, tensors = read_metadata(path), read_tensors(path)
    key = json.dumps(meta["config"], sort_keys=True, default=str)
    if key in _MODELS:
        load_weights(_MODELS[key], path)
    else:
        _MODELS[key], _ = load_checkpoint(path)
    return meta, tensors, _MODELS[key]


def check_checkpoint(result) -> None:
    meta, tensors, model = result
    assert isinstance(meta["config"], dict) and set(tensors) == set(model.state_dict())


def checkpoint_special(seed: bytes) -> list[st.SearchStrategy]:
    return [
        m.rewritten(seed, "safetensors-huge", m.safetensors_huge, must_fail=True),
        m.safetensors_header_flips(seed),
        m.rewritten(seed, "safetensors-nan-inf", m.safetensors_specials, must_pass=True),
    ]


def read_variant(path: Path):
    from ninet.registry import read_variant

    return read_variant(path)


def check_variant(config) -> None:
    from ninet.config import NINetConfig

    assert isinstance(config, NINetConfig) and config.max_disp % 8 == 0


def variant_special(seed: bytes) -> list[st.SearchStrategy]:
    return [
        m.rewritten(seed, "toml-huge-size", m.toml_huge, must_fail=True),
        m.rewritten(seed, "toml-nan-inf", m.text_numbers_replaced(("nan", "inf", "-inf", "+nan"))),
        m.rewritten(seed, "toml-deep-nesting", m.toml_deep, must_fail=True),
    ]


def read_npy_normals(path: Path):
    from ninet.io.prediction import read_normals

    return read_normals(path)


def check_npy_normals(normals: np.ndarray) -> None:
    assert normals.dtype == np.float32 and normals.ndim == 3 and normals.shape[2] == 3 and normals.flags.c_contiguous


def _middlebury(path: Path):
    from ninet.io import read_middlebury_calib

    return read_middlebury_calib(path)


def _kitti_calib(path: Path):
    from ninet.io import read_kitti_calib

    return read_kitti_calib(path)


TARGETS = {
    t.name: t
    for t in [
        Target("image", ".png", seeds.image_seeds, read_image, check_image, image_special),
        Target(
            "kitti-disparity-png",
            ".png",
            seeds.kitti_png_seeds,
            read_kitti,
            check_kitti,
            lambda seed: [m.rewritten(seed, "png-huge-ihdr", m.png_huge, must_fail=True)],
        ),
        Target("pfm", ".pfm", seeds.pfm_seeds, read_pfm_both, check_pfm, pfm_special, truncation_fails=True),
        Target(
            "middlebury-calib",
            ".txt",
            seeds.middlebury_calib_seeds,
            agreeing(_middlebury),
            check_middlebury,
            calib_special,
        ),
        Target(
            "kitti-calib", ".txt", seeds.kitti_calib_seeds, agreeing(_kitti_calib), check_kitti_calib, calib_special
        ),
        Target(
            "checkpoint",
            ".safetensors",
            seeds.checkpoint_seeds,
            read_checkpoint,
            check_checkpoint,
            checkpoint_special,
            truncation_fails=True,
        ),
        Target("variant-toml", ".toml", seeds.variant_seeds, read_variant, check_variant, variant_special),
        Target(
            "npy-normals",
            ".npy",
            seeds.npy_seeds,
            read_npy_normals,
            check_npy_normals,
            lambda seed: [m.rewritten(seed, "npy-huge-shape", m.npy_huge, must_fail=True)],
            truncation_fails=True,
        ),
    ]
}
