"""What ``ninet eval`` reports: one :class:`ImageRow` per image and the :class:`EvalReport` of a run, as JSON or CSV."""

from __future__ import annotations

import csv
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ninet.errors import DataError
from ninet.eval.regions import BORDER_PX, REGIONS
from ninet.eval.sums import METRICS, finalize


@dataclass
class ImageRow:
    """One evaluated image.

    Attributes:
        name: the dataset's name of the pair; ``dataset`` and ``split`` where it comes from.
        left: path of the left image.
        height, width: pixels.
        metrics: ``{region: {metric: value}}`` of this image alone (:func:`ninet.eval.sums.finalize`).
        seconds: time of the method on this pair (network forward or SGBM), excluding data loading.
        occlusion: where the occlusion mask came from (:attr:`ninet.data.sample.StereoSample.occlusion_source`);
            ``border`` the border source (:mod:`ninet.eval.run`).
        density: raw SGBM density (share of pixels with an SGBM estimate), None for the network.
        confidence: this image's :func:`ninet.eval.confidence.summary`, None without a confidence map.
        normal_spread: ``{"pred": degrees, "gt": degrees or None}`` (:func:`ninet.eval.angles.normal_spread`).
    """

    name: str
    dataset: str
    split: str
    left: str
    height: int
    width: int
    metrics: dict[str, dict[str, Any]]
    seconds: float
    occlusion: str
    border: str
    density: float | None = None
    confidence: dict[str, Any] | None = None
    normal_spread: dict[str, float | None] | None = None

    @property
    def size(self) -> tuple[int, int]:
        return self.height, self.width

    def to_json(self) -> dict[str, Any]:
        return {
            "name": self.name, "dataset": self.dataset, "split": self.split, "left": self.left,
            "height": self.height, "width": self.width, "seconds": self.seconds, "occlusion": self.occlusion,
            "border": self.border, "sgbm_density": self.density, **self.metrics.get("all", {}), "regions": self.metrics,
            "confidence": self.confidence, "normal_spread": self.normal_spread,
        }  # fmt: skip


@dataclass
class EvalReport:
    """What :func:`ninet.eval.run.evaluate` measured.

    Attributes:
        spec: the dataset spec; ``splits``: the split each of its parts was evaluated on.
        method: ``"network"`` or ``"sgbm"``; ``checkpoint``: description of the model (None for SGBM).
        totals: ``{region: {metric: value}}`` over every evaluated image (regions with pixels only).
        rows: one :class:`ImageRow` per evaluated image, in dataset order.
        skipped: pairs left out, with the reason (no ground truth).
        normal_source: ``"network"``, ``"disparity"`` (normals of the predicted disparity, σ 0),
            ``"disparity σ S px"`` (the network's, its disparity's after a Gaussian of S px) or None
            (no normal ground truth).
        density: raw SGBM density over every evaluated image (pixel-weighted), None for the network.
        confidence: :func:`ninet.eval.confidence.summary` over every image with a confidence map, else None.
        normal_spread: ``{"pred": …, "gt": …}`` mean over the images of their normal spreads, degrees.
        breakdown: ``{method: breakdown}`` of ``ninet eval --breakdown``
            (:meth:`ninet.eval.breakdown.BreakdownRun.to_json`), None without; in the JSON when set.
    """

    spec: str
    method: str
    checkpoint: str | None
    splits: dict[str, str]
    totals: dict[str, dict[str, Any]]
    rows: list[ImageRow]
    max_disp: int | None = None
    border_px: int = BORDER_PX
    precision: str | None = None
    device: str = "cpu"
    normal_source: str | None = None
    density: float | None = None
    skipped: list[str] = field(default_factory=list)
    seconds: float = 0.0
    confidence: dict[str, Any] | None = None
    normal_spread: dict[str, float | None] | None = None
    breakdown: dict[str, Any] | None = None

    @property
    def epe(self) -> float | None:
        return self.totals.get("all", {}).get("epe")

    @property
    def occlusion_sources(self) -> dict[str, int]:
        """``{source: images}``: which occlusion source each image used."""
        return dict(Counter(row.occlusion for row in self.rows))

    @property
    def border_sources(self) -> dict[str, int]:
        return dict(Counter(row.border for row in self.rows))

    def to_json(self) -> dict[str, Any]:
        """The report as one JSON-serialisable object: the ``all`` metrics at the top level
        (``epe``, ``d1``, …), ``noc_epe``/``occ_epe``/``border_epe``, every region under ``regions``,
        one object per image under ``rows``. Missing numbers are null, never NaN."""
        region_epe = {f"{r}_epe": self.totals[r]["epe"] for r in REGIONS if r in self.totals and r != "all"}
        return {
            "spec": self.spec,
            "method": self.method,
            "checkpoint": self.checkpoint,
            "splits": self.splits,
            "images": len(self.rows),
            **self.totals.get("all", finalize({})),
            **region_epe,
            "regions": self.totals,
            "occlusion_sources": self.occlusion_sources,
            "border_sources": self.border_sources,
            "border_px": self.border_px,
            "normal_source": self.normal_source,
            "sgbm_density": self.density,
            "confidence": self.confidence,
            "normal_spread": self.normal_spread,
            "max_disp": self.max_disp,
            "precision": self.precision,
            "device": self.device,
            "seconds": self.seconds,
            "skipped": self.skipped,
            "rows": [row.to_json() for row in self.rows],
            **({"breakdown": self.breakdown} if self.breakdown is not None else {}),
        }

    def csv_columns(self) -> list[str]:
        """The CSV header: image columns, then ``metric`` for region ``all`` and ``region_metric`` for the others."""
        regions = [r for r in REGIONS if any(r in row.metrics for row in self.rows)]
        metrics = [m for m in METRICS if any(m in row.metrics.get(r, {}) for row in self.rows for r in regions)]
        head = ["dataset", "split", "name", "left", "height", "width", "seconds", "occlusion", "border", "sgbm_density"]
        return head + [m if r == "all" else f"{r}_{m}" for r in regions for m in metrics]

    def write_csv(self, path: str | Path) -> Path:
        """One row per image (:meth:`csv_columns`); empty cells where a region or metric does not apply."""
        path = Path(path)
        columns = self.csv_columns()
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            with open(path, "w", newline="") as handle:
                writer = csv.writer(handle)
                writer.writerow(columns)
                for row in self.rows:
                    cells = {
                        "dataset": row.dataset, "split": row.split, "name": row.name, "left": row.left, "height": row.height,
                        "width": row.width, "seconds": row.seconds, "occlusion": row.occlusion, "border": row.border,
                        "sgbm_density": row.density,
                    }  # fmt: skip
                    for region, values in row.metrics.items():
                        for metric, value in values.items():
                            cells[metric if region == "all" else f"{region}_{metric}"] = value
                    writer.writerow([_cell(cells.get(c)) for c in columns])
        except OSError as exc:
            raise DataError(f"{path}: cannot write the CSV ({exc.strerror or exc})") from None
        return path


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)
