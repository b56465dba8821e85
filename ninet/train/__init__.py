"""Training and fine-tuning: the paper's losses and schedule, resumable runs, torchrun multi-GPU."""

from ninet.train.config import TrainConfig
from ninet.train.trainer import Trainer, train

__all__ = ["TrainConfig", "Trainer", "train"]
