"""Evaluation: the §13 metrics per region over a dataset, and the training-time metrics, on one kernel.

- :mod:`~ninet.eval.sums`: the kernel (counts, error sums, bad-τ and D1 per mask), :func:`finalize`;
- :mod:`~ninet.eval.regions`: the regions of an image (``all``, ``noc``/``occ``, ``border``, KITTI ``fg``/``bg``);
- :mod:`~ninet.eval.angles`: normal errors; :mod:`~ninet.eval.accumulate`: sums over images and batches;
- :mod:`~ninet.eval.report`: :class:`EvalReport` (JSON, CSV); :mod:`~ninet.eval.run`: :func:`evaluate`.
"""

from ninet.eval.accumulate import MetricAccumulator, RegionAccumulator, summarize
from ninet.eval.regions import REGIONS
from ninet.eval.report import EvalReport, ImageRow
from ninet.eval.run import evaluate
from ninet.eval.sums import METRICS, disparity_errors, finalize, image_sums

__all__ = [
    "METRICS",
    "REGIONS",
    "EvalReport",
    "ImageRow",
    "MetricAccumulator",
    "RegionAccumulator",
    "disparity_errors",
    "evaluate",
    "finalize",
    "image_sums",
    "summarize",
]
