"""NaN containment for one training step: refuse a bad batch before the forward pass, undo a bad step after it.

A step is *bad* when its batch holds non-finite values (images; disparity or normals where they
are marked valid), or when its loss or any gradient is non-finite. A bad step never reaches the
weights, the optimiser state or the BatchNorm statistics: the trainer skips the optimiser step,
restores the buffers it snapshotted, logs the step with its reason to ``metrics.jsonl``, and
stops the run ("diverged", exit code 3) after ``max_bad_steps`` bad steps in a row.
"""

from __future__ import annotations

import torch

from ninet.data.sample import StereoBatch


def batch_problem(batch: StereoBatch) -> str | None:
    """Why ``batch`` cannot be trained on (non-finite inputs or ground truth), or None.

    Values outside the ``valid`` / ``normal_valid`` masks are not looked at: losses never read them.
    """
    if not (torch.isfinite(batch.left).all() and torch.isfinite(batch.right).all()):
        return "non-finite image values"
    if not torch.isfinite(batch.disparity[batch.valid]).all():
        return "non-finite ground-truth disparity"
    if not torch.isfinite(batch.normals.permute(0, 2, 3, 1)[batch.normal_valid[:, 0]]).all():
        return "non-finite ground-truth normals"
    return None


def gradients_finite(model: torch.nn.Module) -> bool:
    """True when every gradient of ``model`` is finite (one fused check, no per-tensor host sync)."""
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    if not grads:
        return True
    return bool(torch.stack([torch.isfinite(g).all() for g in grads]).all())


class BufferSnapshot:
    """The buffers (BatchNorm running statistics …) of a module before a step, to undo a bad one."""

    def __init__(self, model: torch.nn.Module):
        self.saved = [(b, b.detach().clone()) for b in model.buffers()]

    def restore(self) -> None:
        with torch.no_grad():
            for buffer, saved in self.saved:
                buffer.copy_(saved)
