"""ninet adapt: a checkpoint trained further on proxy pairs with synthetic ones mixed in."""

import json

import pytest

import ninet
from ninet_cli.adapt import parse_mix
from ninet_cli.main import main
from ninet.errors import ConfigError
from tests.cli.test_train_input import refused
from tests.data.test_proxies import _folder_pairs


@pytest.fixture
def tiny_checkpoint(tmp_path):
    return ninet.save_checkpoint(tmp_path / "tiny.safetensors", ninet.create_model("ndp", width=0.125, max_disp=32))


def test_parse_mix_takes_the_share_after_the_last_at():
    assert parse_mix("synth@0.3") == ("synth", 0.3)
    assert parse_mix("synth:500@320x640@seed=7@0.25") == ("synth:500@320x640@seed=7", 0.25)
    for bad, fragment in (("synth", "SPEC@FRACTION"), ("synth@320x640", "SPEC@FRACTION"), ("synth@1.5", "strictly between")):
        with pytest.raises(ConfigError, match=fragment):
            parse_mix(bad)


def test_adapt_trains_on_proxies_with_synthetic_pairs_mixed_in(tmp_path, capsys, tiny_checkpoint):
    pairs = _folder_pairs(tmp_path / "pairs")
    assert main(["proxies", pairs, "-o", str(tmp_path / "proxies"), "--max-disp", "32"]) == 0
    out = tmp_path / "runs"
    args = ["adapt", "--from", str(tiny_checkpoint), "--data", f"proxy:{tmp_path / 'proxies'}", "--mix", "synth:4@64x128@0.5",
            "--steps", "2", "--crop", "64x128", "--precision", "fp32", "--device", "cpu", "--val-every", "0",
            "--val", "synth:2@64x128@val", "--loss", "smoothness=0.2", "--augment", "vertical_shift=1",
            "--set", "correlation_norm=domain", "--set", "local_cost_radius=1", "--set", "window_match=true", "--lr-scale", "window_match=20", "--freeze-bn", "--ema", "0.9", "--teacher-forcing", "0.5", "--teacher-noise", "2", "--warmup", "3", "--val-count", "1", "--out", str(out), "--name", "a"]  # fmt: skip
    assert main(args) == 0, capsys.readouterr().err
    saved = json.loads((out / "a" / "config.json").read_text())["train"]
    assert saved["mix"] == "synth:4@64x128" and saved["mix_fraction"] == 0.5
    assert saved["loss"] == {"photometric": 1.0, "smoothness": 0.2} and saved["init_checkpoint"] == str(tiny_checkpoint)
    assert saved["model"]["name"] == "ndp" and saved["model"]["max_disp"] == 32
    assert saved["model"]["correlation_norm"] == "domain" and saved["augment"] == {"vertical_shift": 1}
    assert saved["model"]["local_cost_radius"] == 1  # grown from the checkpoint (its new inputs at zero)
    assert saved["model"]["window_match"] is True and saved["lr_scale"] == {"window_match": 20.0}
    assert saved["freeze_bn"] is True and saved["warmup"] == 3 and saved["ema"] == 0.9
    assert saved["teacher_forcing"] == 0.5 and saved["teacher_noise"] == 2.0
    lr = {r["step"]: r["lr"] for r in map(json.loads, (out / "a" / "metrics.jsonl").read_text().splitlines()) if "lr" in r}
    # by hand: 2 steps put the 0.5 milestone (× 0.4) at step index 1; the warm-up scales index t by (t + 1) / 3
    assert lr[max(lr)] == pytest.approx({1: 2e-4 / 3, 2: 2e-4 * 0.4 * 2 / 3}[max(lr)])
    assert saved["milestones"] == [0.5, 0.75, 0.9]  # adapt's fine-tuning schedule, not the paper's early drops
    rows = [json.loads(line) for line in (out / "a" / "metrics.jsonl").read_text().splitlines()]
    assert "photometric" in rows[0] and "smoothness" in rows[0]
    val = [r for r in rows if r.get("split") == "val"]  # --val-count 1: one of the two 64×128 val pairs is scored
    assert saved["val_count"] == 1 and val and all(0 < r["pixels"] <= 64 * 128 for r in val)
    assert (out / "a" / "best.safetensors").is_file()


@pytest.mark.parametrize(
    "args, fragments",
    [
        ([], ["needs --from CKPT and --data SPEC"]),
        (["--from", "/no/such.safetensors", "--data", "synth:2@64x128"], ["/no/such.safetensors"]),
        (["--from", "{ckpt}", "--data", "synth:2@64x128", "--mix", "synth"], ["--mix 'synth'", "SPEC@FRACTION"]),
        (["--from", "{ckpt}", "--data", "synth:2@64x128", "--loss", "photometrik=1"], ["not a loss weight"]),
    ],
)
def test_bad_adapt_input_is_one_line(tmp_path, capsys, tiny_checkpoint, args, fragments):
    args = [a.replace("{ckpt}", str(tiny_checkpoint)) for a in args]
    refused(capsys, ["adapt", *args, "--out", str(tmp_path / "runs"), "--name", "a"], *fragments)
    assert not (tmp_path / "runs").exists()
