"""Test-time adaptation (``ninet infer --adapt N``): N self-supervised steps on a pair before predicting it.

Every pair starts from the loaded weights. The model takes ``steps`` Adam steps on the pair itself, with
the loss λ_ph L_ph + λ_sm L_sm of :mod:`ninet.train.self_supervised` (photometric reconstruction over
the prediction's visible pixels, edge-aware smoothness), computed on a centre crop of at most
:data:`MAX_CROP` so that cost and memory stay bounded whatever the image size. BatchNorm keeps its
statistics (eval mode, gradients on: a batch of one would corrupt them). The adapted model then predicts
the whole pair as usual, and the weights go back to the loaded ones.
"""

from __future__ import annotations

import copy
import statistics
import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ninet.errors import ConfigError
from ninet.io.prediction import Prediction
from ninet.predict.network import NetworkPredictor
from ninet.train.self_supervised import self_supervised_terms

#: the largest (H, W) the adaptation steps see: a centre crop of a larger pair
MAX_CROP = (384, 768)


@dataclass
class AdaptLog:
    """What the adaptation did, pair by pair: seconds per step and the self-supervised loss before and after."""

    step_seconds: list[float] = field(default_factory=list)
    first_loss: list[float] = field(default_factory=list)
    last_loss: list[float] = field(default_factory=list)

    def median_step_seconds(self) -> float | None:
        return statistics.median(self.step_seconds) if self.step_seconds else None


class AdaptingPredictor:
    """A :class:`~ninet.predict.network.NetworkPredictor` that adapts to each pair before predicting it.

    Args:
        predictor: the network predictor (its model, device and precision are used).
        steps: self-supervised steps per pair (≥ 1).
        lr: Adam's learning rate.
        photometric, smoothness: λ_ph and λ_sm.

    Raises:
        ConfigError: ``steps`` < 1, a learning rate ≤ 0, or a predictor that is not the network backend.
    """

    def __init__(self, predictor: NetworkPredictor, steps: int, lr: float = 5e-5, photometric: float = 1.0,
                 smoothness: float = 0.1):  # fmt: skip
        if not isinstance(predictor, NetworkPredictor):
            raise ConfigError("--adapt needs the network backend (a ninet checkpoint), not ONNX or SGBM")
        if steps < 1 or not lr > 0:
            raise ConfigError(f"--adapt {steps} at lr {lr}: needs at least 1 step and a learning rate > 0")
        self.predictor = predictor
        self.steps, self.lr = steps, lr
        self.photometric, self.smoothness = photometric, smoothness
        self.log = AdaptLog()

    def __getattr__(self, name: str):  # source, device, precision, notice, plan, … of the wrapped predictor
        return getattr(self.predictor, name)

    def predict(self, left: np.ndarray, right: np.ndarray) -> Prediction:
        """Adapt on the pair, predict it with the adapted weights, restore the loaded weights."""
        model = self.predictor.model
        loaded = copy.deepcopy(model.state_dict())
        try:
            self._adapt(left, right)
            return self.predictor.predict(left, right)
        finally:
            model.load_state_dict(loaded)
            model.eval()

    def loss(self, left: torch.Tensor, right: torch.Tensor) -> torch.Tensor:
        """λ_ph L_ph + λ_sm L_sm of the model's full-resolution disparity on (1, 3, H, W) images in [0, 1]."""
        d = self.predictor.model(left, right).disparity.float()
        return sum(self_supervised_terms(left, right, d, self.photometric, self.smoothness).values())

    def _adapt(self, left: np.ndarray, right: np.ndarray) -> None:
        from ninet.runtime import autocast

        p = self.predictor
        l, r = (_centre_crop(p._to_tensor(image)) for image in (left, right))
        model = p.model.eval()
        optimiser = torch.optim.Adam([w for w in model.parameters() if w.requires_grad], lr=self.lr)
        losses = []
        for _ in range(self.steps):
            p.synchronize()
            start = time.perf_counter()
            with torch.enable_grad(), autocast(p.precision, p.device):
                loss = self.loss(l, r)
            optimiser.zero_grad(set_to_none=True)
            loss.backward()
            optimiser.step()
            p.synchronize()
            self.log.step_seconds.append(time.perf_counter() - start)
            losses.append(float(loss.detach()))
        self.log.first_loss.append(losses[0])
        self.log.last_loss.append(losses[-1])


def _centre_crop(image: torch.Tensor) -> torch.Tensor:
    """The centre of a (1, 3, H, W) image, at most :data:`MAX_CROP`."""
    h, w = image.shape[-2:]
    ch, cw = min(h, MAX_CROP[0]), min(w, MAX_CROP[1])
    top, left = (h - ch) // 2, (w - cw) // 2
    return image[..., top : top + ch, left : left + cw]
