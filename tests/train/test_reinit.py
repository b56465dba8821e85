"""--reinit: named parts re-drawn after the weights load, everything else as loaded (ninet.train.reinit)."""

import pytest
import torch

import ninet
from ninet.errors import ConfigError
from ninet.train.reinit import reinitialise


def test_only_the_named_part_is_redrawn():
    torch.manual_seed(0)
    model = ninet.create_model("arl-ndp", width=0.125)
    before = {k: v.clone() for k, v in model.state_dict().items()}
    drawn = reinitialise(model, ["confidence"])
    after = model.state_dict()
    changed = {k for k in before if not torch.equal(before[k], after[k])}
    weights = {k for k in before if k.startswith("confidence.") and k.endswith(".weight")}
    assert weights and weights <= changed  # every conv weight of every scale's head re-drawn
    assert all(k.startswith("confidence.") for k in changed)  # and nothing outside it
    assert drawn == sum(p.numel() for p in model.confidence.parameters())
    reinitialise(model, ["confidence.s0"])  # one scale alone
    assert torch.equal(model.state_dict()["confidence.s1.net.head.weight"], after["confidence.s1.net.head.weight"])


def test_unknown_or_absent_parts_are_one_line():
    with pytest.raises(ConfigError, match="not a part of this model; its parts: .*cost_volume"):
        reinitialise(ninet.create_model("arl-ndp", width=0.125), ["confidnce"])
    with pytest.raises(ConfigError, match="this variant has no confidence"):
        reinitialise(ninet.create_model("baseline", width=0.125), ["confidence"])
