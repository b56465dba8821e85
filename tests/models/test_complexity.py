import torch
from torch.utils.flop_counter import FlopCounterMode

import ninet
from ninet.models.complexity import forward_gflops, summarize


def test_scaled_flop_count_equals_direct_count():
    config = ninet.get_config("arl-ndp", max_disp=64)
    model = ninet.create_model("arl-ndp", max_disp=64).eval()
    counter = FlopCounterMode(display=False)
    with counter, torch.no_grad():
        model(torch.rand(1, 3, 128, 192), torch.rand(1, 3, 128, 192))
    assert forward_gflops(config, 128, 192) == counter.get_total_flops() / 1e9
    assert forward_gflops(config, 100, 150) == forward_gflops(config, 128, 192)  # padded to 64


def test_conv_flops_by_hand():
    # the 7×7 stem alone: 2 · (H/2 · W/2) · 64 · 3 · 49 FLOPs at full width
    conv = ninet.create_model("baseline", width="full").cost_volume.encoder.conv1[0]
    counter = FlopCounterMode(display=False)
    with counter:
        conv(torch.zeros(1, 3, 64, 64))
    assert counter.get_total_flops() == 2 * 32 * 32 * 64 * 3 * 49


def test_summary_fields():
    row = summarize(ninet.get_config("ldp"))
    assert row["propagation"] == "local" and row["normal_branch"] and not row["attention"]
    assert isinstance(row["params"], int) and row["gflops"] > 0
