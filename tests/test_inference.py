import numpy as np
import pytest

from ninet import io
from ninet.inference import Predictor, bundled_variant
from ninet.train import precision as precision_module


def test_auto_precision_falls_back_to_fp32_with_a_notice_without_native_bf16(monkeypatch):
    monkeypatch.setattr(precision_module, "cpu_has_bf16", lambda: False)
    predictor = Predictor(variant="baseline", device="cpu", precision="auto")
    assert predictor.precision == "fp32" and "bf16" in predictor.notice
    assert Predictor(variant="baseline", device="cpu", precision="fp32").notice is None


def test_bundled_model_is_described_by_its_metadata():
    variant, width = bundled_variant()
    assert Predictor().model.config.name == variant and Predictor().model.config.width == width


@pytest.mark.skipif(not precision_module.cpu_has_bf16(), reason="this CPU has no native bf16")
def test_bf16_fast_path_matches_fp32_on_the_flyingthings3d_fixture(fixtures):
    """The issue's bar: mean |d_bf16 − d_fp32| ≤ 0.05 px for the same checkpoint on a real frame."""
    lefts = sorted((fixtures / "flyingthings3d/frames_cleanpass/TEST").rglob("left/*.png"))
    assert lefts, "no FlyingThings3D TEST frame in the fixtures"
    left = io.read_image(lefts[0])
    right = io.read_image(str(lefts[0]).replace("/left/", "/right/"))
    fp32 = Predictor(precision="fp32").predict(left, right)
    bf16 = Predictor(precision="bf16").predict(left, right)
    diff = np.abs(bf16.disparity - fp32.disparity)
    assert diff.mean() <= 0.05, f"mean |bf16 − fp32| = {diff.mean():.4f} px"
    cosine = np.clip((bf16.normals * fp32.normals).sum(-1), -1, 1)
    assert np.degrees(np.arccos(cosine)).mean() < 0.5
