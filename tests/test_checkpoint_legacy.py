"""Checkpoints written before a config field existed keep the behaviour they were trained with (issue 16)."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from safetensors.torch import save_file

import ninet
from ninet.checkpoint import METADATA_KEY, load_checkpoint, read_config, read_metadata
from ninet.config import LEGACY_DEFAULTS, NINetConfig
from ninet.models.attention import ErrorAttention
from ninet.models.deform_conv import DeformConv2d

#: the model bundled until 2026-12-16 (v3, synthetic scenes only; the same git blob the package held),
#: written before issue 16's config fields existed
BUNDLED = Path(__file__).parent / "reference" / "bundled_v3.safetensors"
#: its outputs on the pair below, recorded with the code before issue 16's changes
REFERENCE = Path(__file__).parent / "reference" / "bundled_outputs.npz"
#: the fields issue 16 added: no checkpoint written before it has them
NEW_FIELDS = ("attention_map", "deformable_hourglass", "affinity_per_neighbour", "propagation_clamp")


def _pair() -> tuple[torch.Tensor, torch.Tensor]:
    generator = torch.Generator().manual_seed(0)
    return torch.rand(1, 3, 64, 128, generator=generator), torch.rand(1, 3, 64, 128, generator=generator)


def test_the_bundled_header_predates_the_new_fields_and_resolves_to_the_old_behaviour():
    stored = read_metadata(BUNDLED)["config"]
    assert not set(NEW_FIELDS) & set(stored)
    config = read_config(BUNDLED)
    assert (config.attention_map, config.deformable_hourglass) == ("channel", True)
    propagation = (config.affinity_normalisation, config.affinity_per_neighbour, config.propagation_clamp)
    assert propagation == ("paper", False, False)
    assert config.normal_gt_normalised_kernel and config.normal_gain == 1.0


def test_the_bundled_checkpoint_gives_the_recorded_outputs(monkeypatch):
    """On the reference PyTorch ops the reference was recorded with (the fused C++ kernels agree with
    them up to rounding only, see ninet.models.kernels). Bit-identical on the recording machine's
    instruction set (AVX-512); oneDNN picks other kernels elsewhere (an AVX2 EPYC differs by up to
    3e-4 px in d0 of 34 px), so the bound is rounding: a changed behaviour moves pixels by whole px."""
    monkeypatch.setenv("NINET_KERNELS", "0")
    model, _ = load_checkpoint(BUNDLED)  # strict: a missing or unexpected key raises
    with torch.no_grad():
        out = model(*_pair())
    reference = np.load(REFERENCE)
    got = {f"d{s}": d for s, d in enumerate(out.disparities)}
    got |= {f"n{s}": n for s, n in enumerate(out.normal_pyramid)}
    got |= {f"c{s}": c for s, c in enumerate(out.confidence_pyramid)}
    assert set(got) == set(reference.files)
    for key, value in got.items():
        np.testing.assert_allclose(value.numpy(), reference[key], rtol=1e-5, atol=2e-3, err_msg=key)
    monkeypatch.setenv("NINET_KERNELS", "1")  # the fused kernels: the same up to rounding
    with torch.no_grad():
        fused = model(*_pair())
    np.testing.assert_allclose(fused.disparity.numpy(), reference["d0"], rtol=1e-4, atol=1e-3)


def test_new_models_get_the_new_defaults():
    config = ninet.create_model("arl-ndp").config
    assert (config.attention_map, config.deformable_hourglass) == ("spatial", True)
    propagation = (config.affinity_normalisation, config.affinity_per_neighbour, config.propagation_clamp)
    assert propagation == ("nlspn", True, True)
    assert not config.normal_gt_normalised_kernel and config.normal_gain == 32.0
    assert not ninet.create_model("baseline").config.deformable_hourglass


def test_a_stored_config_fills_only_absent_fields_with_legacy_values():
    assert NINetConfig.from_stored({}) == NINetConfig(**LEGACY_DEFAULTS)
    explicit = {"attention_map": "spatial", "affinity_normalisation": "nlspn", "normal_gt_normalised_kernel": False}
    config = NINetConfig.from_stored(explicit)
    assert (config.attention_map, config.affinity_normalisation, config.normal_gain) == ("spatial", "nlspn", 32.0)
    assert config.deformable_hourglass and not config.propagation_clamp  # absent: legacy
    assert NINetConfig.from_stored(NINetConfig().to_dict()) == NINetConfig()  # a new header is read as written


@pytest.mark.parametrize("variant", ["baseline", "ra"])
def test_an_old_checkpoint_of_a_variant_without_arl_keeps_its_deformable_hourglass(tmp_path, variant):
    """An old header (no new fields) of a variant that is now plain: its weights are those of the
    deformable hourglass and the per-channel attention, and they load strictly."""
    config = ninet.get_config(variant, width=0.125, max_disp=64)
    old_header = {k: v for k, v in config.to_dict().items() if k not in NEW_FIELDS}
    old_header |= {"affinity_normalisation": "paper", "normal_gt_normalised_kernel": True}  # as every old file stored them
    legacy = NINetConfig.from_stored(old_header)
    model = ninet.create_model(legacy)
    meta = {"format_version": 1, "variant": variant, "config": old_header, "metrics": {}}
    path = tmp_path / "old.safetensors"
    tensors = {k: v.contiguous() for k, v in model.state_dict().items()}
    save_file(tensors, str(path), metadata={METADATA_KEY: json.dumps(meta)})
    loaded, _ = load_checkpoint(path)
    assert loaded.config == legacy
    assert any(isinstance(m, DeformConv2d) for m in loaded.residual.modules())
    for module in loaded.modules():
        if isinstance(module, ErrorAttention):
            assert module.net[-1].out_channels > 1  # one map per channel
    fresh = ninet.create_model(variant, width=0.125, max_disp=64)
    assert not any(isinstance(m, DeformConv2d) for m in fresh.residual.modules())
